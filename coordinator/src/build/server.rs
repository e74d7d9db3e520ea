//! The coordinator's side of the protocol: a Zenoh peer that answers workers
//! (hello, claim, done, renew, release, input), watches their liveliness
//! tokens, and commits their outputs. One event loop owns the [`Dispatcher`],
//! so no lock guards the build's state; a committer thread checks, writes and
//! journals outputs in batches.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_common::jobs::{Job, JobId, JobKind};
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::keys;
use leap_protocol::messages::{
    Asset, Claim, ClaimReply, Done, DoneReply, Fetch, FetchReply, Hello, HelloReply, JobOutput,
    JobReport, Renew, RenewReply, Welcome, capability,
};
use leap_protocol::session::{self, Role};
use tokio::sync::mpsc;
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use crate::build::dispatch::{Dispatcher, JobFailure, Policy};
use crate::build::journal::Journal;
use crate::build::local_workers::LocalWorkers;
use crate::build::progress::Progress;

/// What the server serves.
pub struct BuildPlan {
    /// The build's short id ([`keys::build_id`]).
    pub build: String,
    /// The job file's name, for workers' messages.
    pub job_name: String,
    /// The effective job file text.
    pub job_text: String,
    /// The scene's assets.
    pub assets: Vec<Asset>,
    /// Every job of the build.
    pub jobs: Vec<Job>,
    /// Reports of jobs already committed (a resume), by job index.
    pub done: Vec<Option<JobReport>>,
    /// Whether workers must render cameras.
    pub needs_cameras: bool,
    /// Progress units (demos) per job.
    pub units: Vec<u64>,
    /// What progress counts (`demos`).
    pub unit: &'static str,
}

/// How to serve.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// Endpoints to listen on (the embedded default: one free loopback port).
    pub listen: Vec<String>,
    /// Endpoints to connect to (a `zenohd` router).
    pub connect: Vec<String>,
    /// Leases, attempts, backoff.
    pub policy: Policy,
    /// Local worker processes to start and keep running.
    pub local_workers: usize,
    /// Slots of each local worker.
    pub local_slots: usize,
    /// The `worker` executable.
    pub worker_bin: PathBuf,
}

/// How the build went.
pub struct Served {
    /// Reports of every committed job, by job index (`None`: not committed).
    pub reports: Vec<Option<JobReport>>,
    /// Jobs that failed for good.
    pub failures: Vec<(Job, JobFailure)>,
    /// Attempts committed by this run (jobs run, not reused).
    pub jobs_run: u64,
    /// Workers that said hello.
    pub workers_seen: u64,
    /// From the first job handed out to the last one committed.
    pub busy: Duration,
}

/// Runs the build's jobs on whoever connects, until each is committed or failed.
pub fn serve(
    plan: BuildPlan,
    options: &ServeOptions,
    dir: &Path,
    journal: Journal,
) -> anyhow::Result<Served> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(Server::run(plan, options, dir, journal))
}

/// A result on its way to durable storage.
struct CommitRequest {
    index: usize,
    attempt: u64,
    job: Job,
    output: JobOutput,
}

enum Committed {
    Done {
        index: usize,
        report: Box<JobReport>,
    },
    Rejected {
        attempt: u64,
        why: String,
    },
    Fatal(String),
}

/// A claim held open until jobs are ready or its wait is over.
struct Waiter {
    query: Query,
    worker: u64,
    max: usize,
    until: Instant,
}

struct Server {
    plan: BuildPlan,
    dispatcher: Dispatcher,
    waiters: Vec<Waiter>,
    /// Outputs of committed jobs: id -> (path, SHA-256); what inputs may be fetched.
    outputs: HashMap<JobId, (String, String)>,
    /// Their paths.
    output_paths: HashSet<String>,
    reports: Vec<Option<JobReport>>,
    failures: Vec<(Job, JobFailure)>,
    in_commit: usize,
    jobs_run: u64,
    workers_seen: u64,
    progress: Progress,
    dir: PathBuf,
    lease_ms: u64,
    first_assignment: Option<Instant>,
    last_commit: Option<Instant>,
}

impl Server {
    async fn run(
        plan: BuildPlan,
        options: &ServeOptions,
        dir: &Path,
        journal: Journal,
    ) -> anyhow::Result<Served> {
        let done: Vec<bool> = plan.done.iter().map(Option::is_some).collect();
        let epoch = (std::process::id() ^ (Instant::now().elapsed().as_nanos() as u32))
            .wrapping_mul(2_654_435_761)
            ^ std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
        let dispatcher = Dispatcher::new(plan.jobs.clone(), &done, options.policy, epoch);
        let mut outputs = HashMap::new();
        for (j, r) in plan.jobs.iter().zip(&plan.done) {
            if let Some(r) = r
                && let Some((sha, _)) = r.expected_output()
            {
                outputs.insert(j.id.clone(), (j.output.clone(), sha.to_string()));
            }
        }
        let pending = |stage1: bool| {
            plan.jobs
                .iter()
                .zip(&plan.units)
                .zip(&done)
                .filter(|((j, _), d)| {
                    !**d && matches!(j.kind, JobKind::StateConfigs { .. }) == stage1
                })
                .map(|((_, u), _)| if stage1 { 1 } else { *u })
                .sum::<u64>()
        };
        let progress = Progress::new(pending(true), pending(false), plan.unit);
        let output_paths = outputs.values().map(|(p, _)| p.clone()).collect();
        let mut server = Server {
            output_paths,
            reports: plan.done.clone(),
            plan,
            dispatcher,
            waiters: Vec::new(),
            outputs,
            failures: Vec::new(),
            in_commit: 0,
            jobs_run: 0,
            workers_seen: 0,
            progress,
            dir: dir.to_path_buf(),
            lease_ms: options.policy.lease.as_millis() as u64,
            first_assignment: None,
            last_commit: None,
        };
        if server.dispatcher.finished() {
            return Ok(server.into_served());
        }
        let session = session::open(Role::Coordinator, &options.listen, &options.connect)
            .await
            .context("cannot open the coordinator's Zenoh session")?;
        let result = server.event_loop(&session, options, journal).await;
        server.progress.finish();
        let _ = session.close().await;
        result.map(|()| server.into_served())
    }

    fn into_served(self) -> Served {
        Served {
            reports: self.reports,
            failures: self.failures,
            jobs_run: self.jobs_run,
            workers_seen: self.workers_seen,
            busy: match (self.first_assignment, self.last_commit) {
                (Some(a), Some(b)) => b.saturating_duration_since(a),
                _ => Duration::ZERO,
            },
        }
    }

    async fn event_loop(
        &mut self,
        session: &zenoh::Session,
        options: &ServeOptions,
        journal: Journal,
    ) -> anyhow::Result<()> {
        let build = self.plan.build.clone();
        let queryable = |key: String| async move {
            session
                .declare_queryable(key.clone())
                .await
                .map_err(|e| anyhow::anyhow!("cannot declare {key}: {e}"))
        };
        let hello = queryable(keys::HELLO.to_string()).await?;
        let claim = queryable(keys::build_key(&build, "claim")).await?;
        let done = queryable(keys::build_key(&build, "done")).await?;
        let renew = queryable(keys::build_key(&build, "renew")).await?;
        let release = queryable(keys::build_key(&build, "release")).await?;
        let input = queryable(keys::build_key(&build, "input")).await?;
        let liveliness = session
            .liveliness()
            .declare_subscriber(keys::worker_tokens(&build))
            .await
            .map_err(|e| anyhow::anyhow!("cannot watch worker tokens: {e}"))?;

        let (commit_tx, commit_rx) = std_mpsc::channel::<CommitRequest>();
        let (committed_tx, mut committed_rx) = mpsc::unbounded_channel::<Committed>();
        let committer = {
            let dir = self.dir.clone();
            std::thread::Builder::new()
                .name("leap-committer".into())
                .spawn(move || commit_loop(&dir, journal, &commit_rx, &committed_tx))
                .context("cannot start the committer thread")?
        };
        let mut local = LocalWorkers::start(options, &build)?;
        let endpoints = options
            .listen
            .iter()
            .chain(&options.connect)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ");
        // One line a script (or a test) can wait for: the build is being served.
        eprintln!(
            "serving build {build}: {} jobs to run, {} local workers, endpoints {endpoints}",
            self.dispatcher.open(),
            options.local_workers,
        );
        if options.local_workers == 0 {
            tracing::warn!(
                "waiting for workers: start `worker --connect ENDPOINT` on any machine ({endpoints})"
            );
        }
        let mut tick = tokio::time::interval(Duration::from_millis(50));
        let mut finished_at: Option<Instant> = None;
        loop {
            tokio::select! {
                Ok(q) = hello.recv_async() => self.on_hello(q).await,
                Ok(q) = claim.recv_async() => self.on_claim(q).await,
                Ok(q) = done.recv_async() => self.on_done(q, &commit_tx).await,
                Ok(q) = renew.recv_async() => self.on_renew(q, false).await,
                Ok(q) = release.recv_async() => self.on_renew(q, true).await,
                Ok(q) = input.recv_async() => self.on_input(q).await,
                Ok(sample) = liveliness.recv_async() => {
                    if sample.kind() == SampleKind::Delete
                        && let Some(w) = keys::worker_of_token(sample.key_expr().as_str())
                    {
                        let name = self.dispatcher.worker(w).map(|i| i.name.clone());
                        if let Some(name) = name {
                            if self.dispatcher.finished() {
                                tracing::debug!(worker = %name, "worker left");
                            } else {
                                tracing::warn!(worker = %name, "worker gone (its liveliness token vanished)");
                            }
                        }
                        let failed = self.dispatcher.remove_worker(w, "died while running it", Instant::now());
                        self.record_failures(failed);
                    }
                }
                Some(c) = committed_rx.recv() => {
                    self.on_committed(c)?;
                    while let Ok(more) = committed_rx.try_recv() {
                        self.on_committed(more)?;
                    }
                }
                _ = tick.tick() => {
                    let now = Instant::now();
                    let failed = self.dispatcher.expire(now);
                    self.record_failures(failed);
                    local.supervise(self.dispatcher.finished())?;
                    self.progress.set_workers(self.dispatcher.workers(), self.failures.len());
                }
            }
            self.serve_waiters().await;
            if self.dispatcher.finished() && self.in_commit == 0 {
                let at = *finished_at.get_or_insert_with(Instant::now);
                self.finish_waiters().await;
                // Local workers learn it from their next claim and exit; give them a moment.
                if local.all_exited() || at.elapsed() > Duration::from_secs(3) {
                    break;
                }
            }
        }
        local.stop();
        drop(commit_tx);
        let _ = committer.join();
        Ok(())
    }

    fn record_failures(&mut self, failed: Vec<JobFailure>) {
        for f in failed {
            let job = self.plan.jobs[f.job].clone();
            tracing::error!(job = %job.id, output = %job.output, tries = f.tries, "job failed for good: {}", f.error);
            self.failures.push((job, f));
        }
        self.progress
            .set_workers(self.dispatcher.workers(), self.failures.len());
    }

    fn on_committed(&mut self, c: Committed) -> anyhow::Result<()> {
        match c {
            Committed::Done { index, report } => {
                self.in_commit -= 1;
                self.jobs_run += 1;
                self.last_commit = Some(Instant::now());
                let job = &self.plan.jobs[index];
                if let Some((sha, _)) = report.expected_output() {
                    self.outputs
                        .insert(job.id.clone(), (job.output.clone(), sha.to_string()));
                    self.output_paths.insert(job.output.clone());
                }
                tracing::debug!(job = %job.id, output = %job.output, "committed");
                if matches!(job.kind, JobKind::StateConfigs { .. }) {
                    self.progress.seed_done();
                } else {
                    self.progress.add(self.plan.units[index]);
                }
                self.reports[index] = Some(*report);
                self.dispatcher.committed(index);
            }
            Committed::Rejected { attempt, why } => {
                self.in_commit -= 1;
                if let Some(i) = self.dispatcher.job_of(attempt) {
                    tracing::warn!(job = %self.plan.jobs[i].id, "output refused, the job runs again: {why}");
                }
                let failed = self.dispatcher.fail(attempt, &why, Instant::now());
                self.record_failures(failed);
            }
            Committed::Fatal(e) => bail!("cannot commit outputs: {e}"),
        }
        Ok(())
    }

    async fn on_hello(&mut self, q: Query) {
        let hello = match decode::<Hello>(&q, "hello") {
            Ok(h) => h,
            Err(reply) => return respond(&q, reply).await,
        };
        let refuse = |why: String| {
            tracing::warn!(worker = %hello.name, host = %hello.host, "refused: {why}");
            codec::encode(&HelloReply::Refused(why))
        };
        if let Some(b) = &hello.build
            && *b != self.plan.build
        {
            let why = format!(
                "the worker serves build {b}, this coordinator runs build {}",
                self.plan.build
            );
            return respond(&q, refuse(why)).await;
        }
        if self.plan.needs_cameras && !hello.capabilities.iter().any(|c| c == capability::CAMERAS) {
            let why = "the build records camera views; the worker cannot render them".to_string();
            return respond(&q, refuse(why)).await;
        }
        if hello.leap_version != leap_protocol::LEAP_VERSION {
            tracing::warn!(worker = %hello.name, "runs leap {} (this coordinator {}); same protocol, so it may serve", hello.leap_version, leap_protocol::LEAP_VERSION);
        }
        let id = self
            .dispatcher
            .add_worker(&hello.name, &hello.host, hello.slots);
        self.workers_seen += 1;
        tracing::info!(worker = %hello.name, host = %hello.host, pid = hello.pid, slots = hello.slots, "worker joined");
        self.progress
            .set_workers(self.dispatcher.workers(), self.failures.len());
        let welcome = HelloReply::Welcome(Welcome {
            build: self.plan.build.clone(),
            worker: id,
            job_name: self.plan.job_name.clone(),
            job_text: self.plan.job_text.clone(),
            assets: self.plan.assets.clone(),
            lease_ms: self.lease_ms,
        });
        respond(&q, codec::encode(&welcome)).await;
    }

    async fn on_claim(&mut self, q: Query) {
        let claim = match decode::<Claim>(&q, "claim") {
            Ok(c) => c,
            Err(reply) => return respond(&q, reply).await,
        };
        if self.dispatcher.worker(claim.worker).is_none() {
            return respond(&q, codec::encode(&ClaimReply::Unknown)).await;
        }
        if self.dispatcher.finished() {
            return respond(&q, codec::encode(&ClaimReply::Finished)).await;
        }
        let wait = Duration::from_millis(claim.wait_ms.min(5_000));
        self.waiters.push(Waiter {
            query: q,
            worker: claim.worker,
            max: claim.max.clamp(1, 1024) as usize,
            until: Instant::now() + wait,
        });
    }

    /// Answers held claims that can get jobs now, or whose wait is over.
    async fn serve_waiters(&mut self) {
        if self.waiters.is_empty() {
            return;
        }
        let now = Instant::now();
        let mut replies = Vec::new();
        let mut kept = Vec::new();
        for w in std::mem::take(&mut self.waiters) {
            let jobs = if self.dispatcher.has_ready(now) {
                self.dispatcher.claim(w.worker, w.max, now)
            } else {
                Vec::new()
            };
            if !jobs.is_empty() {
                self.first_assignment.get_or_insert(now);
                let jobs = jobs
                    .into_iter()
                    .map(|mut a| {
                        a.inputs = a
                            .job
                            .inputs
                            .iter()
                            .filter_map(|id| self.outputs.get(id).cloned())
                            .collect();
                        a
                    })
                    .collect();
                replies.push((w.query, codec::encode(&ClaimReply::Jobs(jobs))));
            } else if w.until <= now || self.dispatcher.worker(w.worker).is_none() {
                replies.push((w.query, codec::encode(&ClaimReply::Nothing)));
            } else {
                kept.push(w);
            }
        }
        self.waiters = kept;
        for (q, bytes) in replies {
            respond(&q, bytes).await;
        }
    }

    async fn finish_waiters(&mut self) {
        for w in std::mem::take(&mut self.waiters) {
            respond(&w.query, codec::encode(&ClaimReply::Finished)).await;
        }
    }

    async fn on_done(&mut self, q: Query, commit: &std_mpsc::Sender<CommitRequest>) {
        let done = match decode::<Done>(&q, "done") {
            Ok(d) => d,
            Err(reply) => return respond(&q, reply).await,
        };
        let worker = self.dispatcher.worker(done.worker).map_or_else(
            || format!("unknown worker {}", done.worker),
            |w| w.name.clone(),
        );
        let mut reply = DoneReply {
            accepted: Vec::new(),
            dropped: Vec::new(),
        };
        let now = Instant::now();
        for r in done.results {
            match r.outcome {
                Ok(output) => match self.dispatcher.accept(r.attempt) {
                    Ok(index) => {
                        self.in_commit += 1;
                        reply.accepted.push(r.attempt);
                        let job = self.plan.jobs[index].clone();
                        if commit
                            .send(CommitRequest {
                                index,
                                attempt: r.attempt,
                                job,
                                output,
                            })
                            .is_err()
                        {
                            self.in_commit -= 1;
                        }
                    }
                    Err(why) => {
                        if let Some(i) = self.dispatcher.job_of(r.attempt) {
                            tracing::warn!(worker = %worker, job = %self.plan.jobs[i].id, "result dropped: {why}");
                        }
                        reply.dropped.push((r.attempt, why));
                    }
                },
                Err(error) => {
                    if let Some(i) = self.dispatcher.job_of(r.attempt) {
                        tracing::warn!(worker = %worker, job = %self.plan.jobs[i].id, "job failed on the worker: {error}");
                    }
                    let failed = self.dispatcher.fail(r.attempt, &error, now);
                    self.record_failures(failed);
                }
            }
        }
        respond(&q, codec::encode(&reply)).await;
    }

    async fn on_renew(&mut self, q: Query, release: bool) {
        let key = if release { "release" } else { "renew" };
        let renew = match decode::<Renew>(&q, key) {
            Ok(r) => r,
            Err(reply) => return respond(&q, reply).await,
        };
        let known = self.dispatcher.worker(renew.worker).is_some();
        let lost = if release {
            self.dispatcher.release(renew.worker, &renew.attempts);
            Vec::new()
        } else {
            self.dispatcher
                .renew(renew.worker, &renew.attempts, Instant::now())
        };
        respond(&q, codec::encode(&RenewReply { lost, known })).await;
    }

    async fn on_input(&mut self, q: Query) {
        let fetch = match decode::<Fetch>(&q, "input") {
            Ok(f) => f,
            Err(reply) => return respond(&q, reply).await,
        };
        // Only committed outputs are inputs; nothing else of the folder is served.
        let reply = if self.output_paths.contains(&fetch.path) {
            match std::fs::read(self.dir.join(&fetch.path)) {
                Ok(bytes) => FetchReply::Bytes(bytes),
                Err(e) => FetchReply::Missing(format!("cannot read it: {e}")),
            }
        } else {
            FetchReply::Missing("not a committed output of this build".into())
        };
        respond(&q, codec::encode(&reply)).await;
    }
}

/// Decodes a request, or builds the refusal to send back (logged).
fn decode<T: serde::de::DeserializeOwned>(q: &Query, what: &str) -> Result<T, Vec<u8>> {
    let bytes = q
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    codec::decode::<T>(&bytes).map_err(|e| {
        let why = match &e {
            DecodeError::Version { theirs, ours } => format!(
                "the worker speaks leap protocol {theirs}, this coordinator {ours}; run the same leap version on both"
            ),
            other => format!("a malformed {what} message ({other}); ignored"),
        };
        tracing::warn!(key = %q.key_expr(), "{why}");
        codec::refusal(&why)
    })
}

async fn respond(q: &Query, bytes: Vec<u8>) {
    if let Err(e) = q.reply(q.key_expr().clone(), bytes).await {
        tracing::debug!("cannot answer on {}: {e}", q.key_expr());
    }
}

/// Checks, writes and journals outputs, a batch at a time, off the event loop.
fn commit_loop(
    dir: &Path,
    mut journal: Journal,
    requests: &std_mpsc::Receiver<CommitRequest>,
    results: &mpsc::UnboundedSender<Committed>,
) {
    while let Ok(first) = requests.recv() {
        let mut batch = vec![first];
        while batch.len() < 512 {
            match requests.try_recv() {
                Ok(r) => batch.push(r),
                Err(_) => break,
            }
        }
        let mut records = Vec::new();
        let mut done = Vec::new();
        for r in batch {
            if let Err(why) = check(&r) {
                let _ = results.send(Committed::Rejected {
                    attempt: r.attempt,
                    why,
                });
                continue;
            }
            // A write that fails (a full disk) stops the build: nothing is recorded
            // for it, so a later run starts it again.
            if !r.output.bytes.is_empty() || r.output.report.expected_output().is_some() {
                let path = dir.join(&r.job.output);
                if let Err(e) = leap_dataset::atomic::write(&path, &r.output.bytes) {
                    let _ = results.send(Committed::Fatal(format!(
                        "cannot write {}: {e}",
                        path.display()
                    )));
                    return;
                }
            }
            records.push((r.job.id.clone(), r.output.report.clone()));
            done.push((r.index, r.output.report));
        }
        if let Err(e) = journal.append(&records) {
            let _ = results.send(Committed::Fatal(format!("{e:#}")));
            return;
        }
        for (index, report) in done {
            let _ = results.send(Committed::Done {
                index,
                report: Box::new(report),
            });
        }
    }
}

/// An output is committed only if its bytes are what its report says they are.
fn check(r: &CommitRequest) -> Result<(), String> {
    let report = &r.output.report;
    if report.job != r.job.id {
        return Err(format!("the report names job {}", report.job));
    }
    match (&r.job.kind, report.expected_output()) {
        (JobKind::Noop { .. }, None) if r.output.bytes.is_empty() => return Ok(()),
        (JobKind::Noop { .. }, _) => return Err("a no-op job sent an output".into()),
        (_, None) => return Err("the report lists no output".into()),
        (_, Some((sha, size))) => {
            if let Some(size) = size
                && size != r.output.bytes.len() as u64
            {
                return Err(format!(
                    "the output has {} bytes, its report says {size} (truncated?)",
                    r.output.bytes.len()
                ));
            }
            if leap_dataset::shard::sha256_hex(&r.output.bytes) != sha {
                return Err("the output's SHA-256 differs from its report's".into());
            }
        }
    }
    Ok(())
}
