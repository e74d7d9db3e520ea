//! The coordinator's side of the protocol: a [`Hub`] of builds on one Zenoh
//! session. Each build declares its queryables (claim, done, renew, release,
//! input) and watches its workers' liveliness tokens; every query and token
//! change lands in one channel, so one event loop owns every build's
//! [`Dispatcher`] and no lock guards their state. A committer thread per build
//! checks, writes and records outputs in batches.
//!
//! `coordinator submit` serves one build on a hub ([`serve`]); the long-lived
//! `coordinator serve` keeps many on one, sharing its workers between them:
//! a hello goes to the build with the fewest slots for its priority, and a
//! worker that holds nothing moves to a build that needs it more.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_common::jobs::{Job, JobId, JobKind};
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::keys::{self, Request};
use leap_protocol::messages::{
    Asset, Assignment, Claim, ClaimReply, Done, DoneReply, Fetch, FetchReply, Hello, HelloReply,
    JobReport, Renew, RenewReply, Welcome, capability,
};
use leap_protocol::rpc;
use leap_protocol::session::{self, Role};
use tokio::sync::mpsc;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;

use crate::hub::commit::{CommitRequest, Committed, commit_loop};
use crate::hub::dispatch::{Dispatcher, JobFailure, Policy};
use crate::hub::handlers::{self, Candidate, ClaimNow, HelloRoute, share};
use crate::hub::job_table::JobTable;
use crate::hub::local_workers::LocalWorkers;
use crate::hub::progress::Progress;
use crate::hub::roster::Roster;
use crate::hub::transitions::{self, TransitionStatus};

/// What the server serves.
pub struct BuildPlan {
    /// The build's id in keys ([`keys::build_id`], or a service's `<task>-v<N>`).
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
    /// What a worker must offer to serve it ([`capability`]).
    pub capability: &'static str,
    /// Progress units (demos) per job.
    pub units: Vec<u64>,
    /// What progress counts (`demos`).
    pub unit: &'static str,
    /// Share of a service's workers against other builds (1 = normal).
    pub priority: u32,
    /// Files of the dataset folder a train job reads: (path, SHA-256). They are
    /// fetchable by this build's workers and listed as every train job's inputs.
    pub train_inputs: Vec<(String, String)>,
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
    /// Further flags of local workers (`--train --train-dir DIR` for the
    /// training step).
    pub local_args: Vec<String>,
}

/// How the build went.
pub struct Served {
    /// The build's jobs (what `reports` and `failures` refer to).
    pub jobs: Vec<Job>,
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
    /// Why outputs could not be committed (a full disk), if that stopped it.
    pub fatal: Option<String>,
}

/// Runs one build's jobs on whoever connects, until each is committed or failed.
pub fn serve(
    plan: BuildPlan,
    options: &ServeOptions,
    dir: &Path,
    table: impl JobTable,
) -> anyhow::Result<Served> {
    let runtime = runtime()?;
    runtime.block_on(async {
        let session = session::open(Role::Coordinator, &options.listen, &options.connect)
            .await
            .context("cannot open the coordinator's Zenoh session")?;
        let result = serve_one(&session, plan, options, dir, Box::new(table)).await;
        let _ = session.close().await;
        result
    })
}

/// The tokio runtime a coordinator runs on (Zenoh needs a multi-thread one).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    leap_protocol::rpc::runtime().context("cannot start the async runtime")
}

async fn serve_one(
    session: &zenoh::Session,
    plan: BuildPlan,
    options: &ServeOptions,
    dir: &Path,
    table: Box<dyn JobTable>,
) -> anyhow::Result<Served> {
    let build = plan.build.clone();
    let capability = plan.capability;
    let mut hub = Hub::open(session, options.policy, false).await?;
    let open = hub.add(session, plan, dir, table, true).await?;
    if open == 0 {
        return hub.take(&build).context("the build vanished");
    }
    let mut local = LocalWorkers::start(options, Some(&build))?;
    let endpoints = options
        .listen
        .iter()
        .chain(&options.connect)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    // One line a script (or a test) can wait for: the build is being served.
    eprintln!(
        "serving build {build}: {open} jobs to run, {} local workers, endpoints {endpoints}",
        options.local_workers,
    );
    if options.local_workers == 0 {
        let flags = if capability == capability::TRAIN {
            " --train"
        } else {
            ""
        };
        tracing::warn!(
            "waiting for workers: start `worker --connect ENDPOINT{flags}` on any machine ({endpoints})"
        );
    }
    let mut served = None;
    let mut finished_at: Option<Instant> = None;
    loop {
        let event = hub.next_event().await;
        let tick = event.is_tick();
        hub.handle(event).await;
        if tick {
            local.supervise(served.is_some())?;
        }
        if served.is_none() && hub.ended().contains(&build) {
            served = hub.take(&build);
        }
        if served.is_some() {
            let at = *finished_at.get_or_insert_with(Instant::now);
            // Local workers learn it from their next claim and exit; give them a moment.
            if local.all_exited() || at.elapsed() > Duration::from_secs(3) {
                break;
            }
        }
    }
    local.stop();
    served.context("the build vanished")
}

/// A claim held open until jobs are ready or its wait is over.
struct Waiter {
    query: Query,
    worker: u64,
    max: usize,
    until: Instant,
}

/// What reaches the hub's loop.
enum Incoming {
    Hello(Query),
    Request {
        build: String,
        kind: Request,
        query: Query,
    },
    /// A worker's liveliness token vanished.
    Gone {
        build: String,
        worker: u64,
    },
}

/// One step of the hub's loop: a worker's message, a committer's result, or
/// time passing (leases expire, progress redraws).
pub struct HubEvent(Step);

enum Step {
    Incoming(Incoming),
    Committed(String, Committed),
    Tick,
}

impl HubEvent {
    /// Whether it is the periodic tick (when a host does its own periodic work).
    pub fn is_tick(&self) -> bool {
        matches!(self.0, Step::Tick)
    }
}

/// The Zenoh declarations of one build; dropping them undeclares them.
struct Registration {
    _queryables: Vec<Queryable<()>>,
    _tokens: zenoh::pubsub::Subscriber<()>,
}

/// One build being served.
struct BuildRun {
    plan: BuildPlan,
    seq: u64,
    dispatcher: Dispatcher,
    waiters: Vec<Waiter>,
    /// Files of committed jobs: id -> [(path, SHA-256)]; what inputs may be fetched.
    outputs: HashMap<JobId, Vec<(String, String)>>,
    /// Their paths.
    output_paths: HashSet<String>,
    reports: Vec<Option<JobReport>>,
    failures: Vec<(Job, JobFailure)>,
    in_commit: usize,
    jobs_run: u64,
    workers_seen: u64,
    progress: Progress,
    dir: PathBuf,
    first_assignment: Option<Instant>,
    last_commit: Option<Instant>,
    commit_tx: Option<std_mpsc::Sender<CommitRequest>>,
    committer: Option<std::thread::JoinHandle<()>>,
    registration: Registration,
    /// Demos committed, with when (the rate `status` shows).
    recent: VecDeque<(Instant, u64)>,
    units_done: u64,
    fatal: Option<String>,
    cancelled: bool,
    /// What happened, for a service's logs: (kind, message), oldest first.
    events: Vec<(String, String)>,
}

/// Counters of a build being served.
#[derive(Clone, Debug, Default)]
pub struct BuildCounters {
    /// Jobs in all.
    pub jobs: u64,
    /// Jobs committed (this run or before).
    pub jobs_done: u64,
    /// Jobs committed by this run.
    pub jobs_run: u64,
    /// Demos in all.
    pub units: u64,
    /// Demos committed.
    pub units_done: u64,
    /// Demos per second over the last 30 s.
    pub rate: f64,
    /// Workers serving it now.
    pub workers: u32,
    /// Jobs failed for good.
    pub failures: Vec<(Job, JobFailure)>,
}

/// Builds on one session.
pub struct Hub {
    builds: BTreeMap<String, BuildRun>,
    /// Builds that ended, still answering their workers for a while.
    retired: BTreeMap<String, (Instant, Registration)>,
    incoming_tx: mpsc::UnboundedSender<Incoming>,
    incoming_rx: mpsc::UnboundedReceiver<Incoming>,
    committed_tx: mpsc::UnboundedSender<(String, Committed)>,
    committed_rx: mpsc::UnboundedReceiver<(String, Committed)>,
    _hello: Queryable<()>,
    policy: Policy,
    epoch: u32,
    /// A service: finished builds send their workers on (`Moved`), not home.
    long_lived: bool,
    next_seq: u64,
    tick: tokio::time::Interval,
    /// Every worker seen, across builds.
    pub roster: Roster,
}

/// How long an ended build keeps answering its workers.
const RETIRED_FOR: Duration = Duration::from_secs(120);

impl Hub {
    /// A hub on `session`, answering hellos.
    pub async fn open(
        session: &zenoh::Session,
        policy: Policy,
        long_lived: bool,
    ) -> anyhow::Result<Hub> {
        let (incoming_tx, incoming_rx) = mpsc::unbounded_channel();
        let (committed_tx, committed_rx) = mpsc::unbounded_channel();
        let tx = incoming_tx.clone();
        let hello = session
            .declare_queryable(keys::HELLO)
            .callback(move |q| {
                let _ = tx.send(Incoming::Hello(q));
            })
            .await
            .map_err(|e| anyhow::anyhow!("cannot declare {}: {e}", keys::HELLO))?;
        let epoch = (std::process::id() ^ (Instant::now().elapsed().as_nanos() as u32))
            .wrapping_mul(2_654_435_761)
            ^ std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
        Ok(Hub {
            builds: BTreeMap::new(),
            retired: BTreeMap::new(),
            incoming_tx,
            incoming_rx,
            committed_tx,
            committed_rx,
            _hello: hello,
            policy,
            epoch,
            long_lived,
            next_seq: 0,
            tick: tokio::time::interval(Duration::from_millis(50)),
            roster: Roster::default(),
        })
    }

    /// Starts serving a build whose outputs go to `dir` and are recorded in
    /// `table`; `progress` draws its bar. Returns the jobs left to run.
    pub async fn add(
        &mut self,
        session: &zenoh::Session,
        plan: BuildPlan,
        dir: &Path,
        table: Box<dyn JobTable>,
        progress: bool,
    ) -> anyhow::Result<usize> {
        let build = plan.build.clone();
        if self.builds.contains_key(&build) {
            bail!("build {build} is already being served");
        }
        self.retired.remove(&build);
        let done: Vec<bool> = plan.done.iter().map(Option::is_some).collect();
        let dispatcher = Dispatcher::new(plan.jobs.clone(), &done, self.policy, self.epoch);
        let mut outputs = HashMap::new();
        for (j, r) in plan.jobs.iter().zip(&plan.done) {
            if let Some(r) = r {
                outputs.insert(j.id.clone(), r.written(&j.output));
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
        let progress = if progress {
            Progress::new(pending(true), pending(false), plan.unit)
        } else {
            Progress::hidden(pending(true), pending(false), plan.unit)
        };
        let units_done = plan
            .units
            .iter()
            .zip(&done)
            .filter(|(_, d)| **d)
            .map(|(u, _)| *u)
            .sum();
        let (commit_tx, commit_rx) = std_mpsc::channel::<CommitRequest>();
        let committer = {
            let (dir, build, results) =
                (dir.to_path_buf(), build.clone(), self.committed_tx.clone());
            std::thread::Builder::new()
                .name("leap-committer".into())
                .spawn(move || commit_loop(&build, &dir, table, &commit_rx, &results))
                .context("cannot start the committer thread")?
        };
        let registration = self.register(session, &build).await?;
        let open = dispatcher.open();
        self.next_seq += 1;
        let run = BuildRun {
            output_paths: outputs
                .values()
                .flatten()
                .chain(&plan.train_inputs)
                .map(|(p, _)| p.clone())
                .collect(),
            reports: plan.done.clone(),
            plan,
            seq: self.next_seq,
            dispatcher,
            waiters: Vec::new(),
            outputs,
            failures: Vec::new(),
            in_commit: 0,
            jobs_run: 0,
            workers_seen: 0,
            progress,
            dir: dir.to_path_buf(),
            first_assignment: None,
            last_commit: None,
            commit_tx: Some(commit_tx),
            committer: Some(committer),
            registration,
            recent: VecDeque::new(),
            units_done,
            fatal: None,
            cancelled: false,
            events: Vec::new(),
        };
        self.builds.insert(build, run);
        Ok(open)
    }

    async fn register(
        &self,
        session: &zenoh::Session,
        build: &str,
    ) -> anyhow::Result<Registration> {
        let mut queryables = Vec::new();
        for kind in Request::ALL {
            let key = keys::build_key(build, kind);
            let (tx, b) = (self.incoming_tx.clone(), build.to_string());
            let q = session
                .declare_queryable(key.clone())
                .callback(move |query| {
                    let _ = tx.send(Incoming::Request {
                        build: b.clone(),
                        kind,
                        query,
                    });
                })
                .await
                .map_err(|e| anyhow::anyhow!("cannot declare {key}: {e}"))?;
            queryables.push(q);
        }
        let (tx, b) = (self.incoming_tx.clone(), build.to_string());
        let tokens = session
            .liveliness()
            .declare_subscriber(keys::worker_tokens(build))
            .callback(move |sample| {
                if sample.kind() == SampleKind::Delete
                    && let Some(worker) = keys::worker_of_token(sample.key_expr().as_str())
                {
                    let _ = tx.send(Incoming::Gone {
                        build: b.clone(),
                        worker,
                    });
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("cannot watch worker tokens: {e}"))?;
        Ok(Registration {
            _queryables: queryables,
            _tokens: tokens,
        })
    }

    /// Takes what happened to each build since the last call: (build, kind,
    /// message), for a service's logs (failed attempts, workers joining,
    /// leaving and moving, jobs failing for good).
    pub fn drain_events(&mut self) -> Vec<(String, String, String)> {
        let mut out = Vec::new();
        for (id, b) in &mut self.builds {
            out.extend(
                b.events
                    .drain(..)
                    .map(|(kind, message)| (id.clone(), kind, message)),
            );
        }
        out
    }

    /// Builds being served, by id.
    pub fn builds(&self) -> impl Iterator<Item = &str> {
        self.builds.keys().map(String::as_str)
    }

    /// Builds that are over (every job done or failed and committed, a fatal
    /// commit error, or cancelled): [`Hub::take`] them.
    pub fn ended(&self) -> Vec<String> {
        self.builds
            .iter()
            .filter(|(_, b)| {
                b.cancelled || b.fatal.is_some() || (b.dispatcher.finished() && b.in_commit == 0)
            })
            .map(|(id, _)| id.clone())
            .collect()
    }

    /// Marks a build cancelled: it ends at the next [`Hub::ended`].
    pub fn cancel(&mut self, build: &str) -> bool {
        match self.builds.get_mut(build) {
            Some(b) => {
                b.cancelled = true;
                true
            }
            None => false,
        }
    }

    /// A build's counters.
    pub fn counters(&self, build: &str) -> Option<BuildCounters> {
        let b = self.builds.get(build)?;
        let now = Instant::now();
        let window = Duration::from_secs(30);
        let recent: u64 = b
            .recent
            .iter()
            .filter(|(t, _)| now.duration_since(*t) <= window)
            .map(|(_, u)| *u)
            .sum();
        let span = b
            .recent
            .iter()
            .find(|(t, _)| now.duration_since(*t) <= window)
            .map_or(0.0, |(t, _)| now.duration_since(*t).as_secs_f64().max(1.0));
        Some(BuildCounters {
            jobs: b.plan.jobs.len() as u64,
            jobs_done: b.reports.iter().filter(|r| r.is_some()).count() as u64,
            jobs_run: b.jobs_run,
            units: b.plan.units.iter().sum(),
            units_done: b.units_done,
            rate: if span > 0.0 {
                recent as f64 / span
            } else {
                0.0
            },
            workers: b.dispatcher.workers() as u32,
            failures: b.failures.clone(),
        })
    }

    /// Each transition's status in a build being served (for its drawing).
    pub fn transitions(&self, build: &str) -> Option<Vec<TransitionStatus>> {
        let b = self.builds.get(build)?;
        let failed: HashSet<&JobId> = b.failures.iter().map(|(j, _)| &j.id).collect();
        Some(transitions::statuses(&b.plan.jobs, |i| {
            if failed.contains(&b.plan.jobs[i].id) {
                TransitionStatus::Failed
            } else if b.reports[i].is_some() {
                TransitionStatus::Done
            } else if b.dispatcher.holder(i).is_some() {
                TransitionStatus::Running
            } else {
                TransitionStatus::Pending
            }
        }))
    }

    /// The number of attempts a worker of `build` holds.
    pub fn held(&self, build: &str, worker: u64) -> usize {
        self.builds
            .get(build)
            .and_then(|b| b.dispatcher.worker(worker))
            .map_or(0, |w| w.held.len())
    }

    /// Stops serving a build: its remaining claims are told the build is over,
    /// its committer is joined, and its outcome returned.
    pub fn take(&mut self, build: &str) -> Option<Served> {
        let mut b = self.builds.remove(build)?;
        let reply = self.over_reply();
        for w in std::mem::take(&mut b.waiters) {
            let bytes = codec::encode(&reply);
            tokio::spawn(async move { rpc::answer(&w.query, bytes).await });
        }
        drop(b.commit_tx.take());
        if let Some(c) = b.committer.take() {
            let _ = c.join();
        }
        b.progress.finish();
        self.roster.build_ended(build);
        self.retired
            .insert(build.to_string(), (Instant::now(), b.registration));
        Some(Served {
            jobs: b.plan.jobs,
            reports: b.reports,
            failures: b.failures,
            jobs_run: b.jobs_run,
            workers_seen: b.workers_seen,
            busy: match (b.first_assignment, b.last_commit) {
                (Some(a), Some(z)) => z.saturating_duration_since(a),
                _ => Duration::ZERO,
            },
            fatal: b.fatal,
        })
    }

    /// What a worker of an ended build hears when it claims.
    fn over_reply(&self) -> ClaimReply {
        if self.long_lived {
            ClaimReply::Moved
        } else {
            ClaimReply::Finished
        }
    }

    /// Waits for the next thing to handle.
    pub async fn next_event(&mut self) -> HubEvent {
        HubEvent(tokio::select! {
            Some(i) = self.incoming_rx.recv() => Step::Incoming(i),
            Some((build, c)) = self.committed_rx.recv() => Step::Committed(build, c),
            _ = self.tick.tick() => Step::Tick,
        })
    }

    /// Handles one event, then answers the claims that can be answered.
    pub async fn handle(&mut self, event: HubEvent) {
        match event.0 {
            Step::Incoming(i) => self.on_incoming(i).await,
            Step::Committed(build, c) => {
                self.on_committed(&build, c);
                while let Ok((build, more)) = self.committed_rx.try_recv() {
                    self.on_committed(&build, more);
                }
            }
            Step::Tick => {
                let now = Instant::now();
                for b in self.builds.values_mut() {
                    let failed = b.dispatcher.expire(now);
                    b.record_failures(failed);
                    b.progress
                        .set_workers(b.dispatcher.workers(), b.failures.len());
                }
                self.retired.retain(|_, (at, _)| at.elapsed() < RETIRED_FOR);
            }
        }
        for b in self.builds.values_mut() {
            b.serve_waiters().await;
        }
    }

    async fn on_incoming(&mut self, incoming: Incoming) {
        match incoming {
            Incoming::Hello(q) => self.on_hello(q).await,
            Incoming::Gone { build, worker } => {
                let Some(b) = self.builds.get_mut(&build) else {
                    return;
                };
                let name = b.dispatcher.worker(worker).map(|i| i.name.clone());
                if let Some(name) = &name {
                    b.events.push((
                        "worker".into(),
                        format!("worker {name} gone (its liveliness token vanished)"),
                    ));
                }
                if let Some(name) = name {
                    if b.dispatcher.finished() {
                        tracing::debug!(worker = %name, "worker left");
                    } else {
                        tracing::warn!(worker = %name, build = %build, "worker gone (its liveliness token vanished)");
                    }
                }
                let failed =
                    b.dispatcher
                        .remove_worker(worker, "died while running it", Instant::now());
                b.record_failures(failed);
                self.roster.gone(&build, worker);
            }
            Incoming::Request { build, kind, query } => {
                if !self.builds.contains_key(&build) {
                    return self.on_retired(kind, query).await;
                }
                if kind == Request::Claim && self.should_move(&build, &query) {
                    return rpc::answer(&query, codec::encode(&ClaimReply::Moved)).await;
                }
                let over = self.over_reply();
                let Some(b) = self.builds.get_mut(&build) else {
                    return;
                };
                match kind {
                    Request::Claim => b.on_claim(query, over).await,
                    Request::Done => {
                        let credited = b.on_done(query).await;
                        for (worker, units) in credited {
                            self.roster.credit(&build, worker, units, now_ms());
                        }
                    }
                    Request::Renew => b.on_renew(query, false).await,
                    Request::Release => b.on_renew(query, true).await,
                    Request::Input => b.on_input(query).await,
                }
            }
        }
    }

    /// A worker of an ended build: its claims hear that it is over, its
    /// results are dropped, its leases are unknown (so it says hello again).
    async fn on_retired(&self, kind: Request, q: Query) {
        let bytes = match kind {
            Request::Claim => codec::encode(&self.over_reply()),
            Request::Done => match decode::<Done>(&q, "done") {
                Ok(d) => codec::encode(&DoneReply {
                    accepted: Vec::new(),
                    dropped: d
                        .results
                        .iter()
                        .map(|r| (r.attempt, "the build is over".to_string()))
                        .collect(),
                }),
                Err(reply) => reply,
            },
            Request::Renew | Request::Release => codec::encode(&RenewReply {
                lost: Vec::new(),
                known: false,
            }),
            Request::Input => codec::encode(&FetchReply::Missing("the build is over".into())),
        };
        rpc::answer(&q, bytes).await;
    }

    /// Whether a claiming worker that holds nothing should serve another
    /// build: one with ready jobs whose share of slots (per priority) would
    /// still be below this build's after the move.
    fn should_move(&mut self, build: &str, q: &Query) -> bool {
        if self.builds.len() < 2 {
            return false;
        }
        let Ok(claim) = peek::<Claim>(q) else {
            return false;
        };
        let Some(b) = self.builds.get(build) else {
            return false;
        };
        let Some(info) = b.dispatcher.worker(claim.worker) else {
            return false;
        };
        if !info.held.is_empty() {
            return false;
        }
        let slots = u64::from(info.slots.max(1));
        let here = (b.dispatcher.slots(), b.plan.priority);
        let now = Instant::now();
        let better = self.builds.iter_mut().any(|(id, other)| {
            id != build
                && !other.cancelled
                && other.dispatcher.has_ready(now)
                && worth_moving(slots, here, (other.dispatcher.slots(), other.plan.priority))
        });
        if better {
            let now = Instant::now();
            if let Some(b) = self.builds.get_mut(build) {
                let name = b.dispatcher.worker(claim.worker).map(|w| w.name.clone());
                b.dispatcher.remove_worker(claim.worker, "moved", now);
                b.events.push((
                    "worker".into(),
                    format!(
                        "worker {} moved to a build that needs it more",
                        name.as_deref().unwrap_or("?")
                    ),
                ));
                tracing::info!(worker = ?name, from = %build, "worker moved to a build that needs it more");
            }
            self.roster.moved(build, claim.worker);
        }
        better
    }

    async fn on_hello(&mut self, q: Query) {
        let hello = match decode::<Hello>(&q, "hello") {
            Ok(h) => h,
            Err(reply) => return rpc::answer(&q, reply).await,
        };
        let now = Instant::now();
        let candidates: Vec<Candidate<'_>> = self
            .builds
            .iter_mut()
            .map(|(id, b)| Candidate {
                id,
                seq: b.seq,
                over: b.cancelled || b.dispatcher.finished(),
                needs: b.plan.capability,
                ready: b.dispatcher.has_ready(now),
                slots: b.dispatcher.slots(),
                priority: b.plan.priority,
            })
            .collect();
        let build = match handlers::route(&hello, &candidates) {
            HelloRoute::Join(build) => build,
            HelloRoute::Wait => return,
            HelloRoute::Refuse(why) => {
                tracing::warn!(worker = %hello.name, host = %hello.host, "refused: {why}");
                return rpc::answer(&q, codec::encode(&HelloReply::Refused(why))).await;
            }
        };
        let lease_ms = self.policy.lease.as_millis() as u64;
        let Some(b) = self.builds.get_mut(&build) else {
            return;
        };
        let id = b
            .dispatcher
            .add_worker(&hello.name, &hello.host, hello.slots);
        b.workers_seen += 1;
        b.events.push((
            "worker".into(),
            format!(
                "worker {} on {} joined ({} slots)",
                hello.name, hello.host, hello.slots
            ),
        ));
        tracing::info!(worker = %hello.name, host = %hello.host, pid = hello.pid, slots = hello.slots, build = %build, "worker joined");
        b.progress
            .set_workers(b.dispatcher.workers(), b.failures.len());
        let welcome = HelloReply::Welcome(Welcome {
            build: build.clone(),
            worker: id,
            job_name: b.plan.job_name.clone(),
            job_text: b.plan.job_text.clone(),
            assets: b.plan.assets.clone(),
            lease_ms,
        });
        self.roster.welcome(
            &hello.name,
            &hello.host,
            hello.slots,
            (build.as_str(), id),
            now_ms(),
        );
        rpc::answer(&q, codec::encode(&welcome)).await;
    }

    fn on_committed(&mut self, build: &str, c: Committed) {
        if let Some(b) = self.builds.get_mut(build) {
            b.on_committed(c);
        }
    }
}

/// Whether a worker of `slots` should leave a build of (slots, priority)
/// `here` for one `there`: only if `there` would still have no larger share
/// than `here` after the move, so workers never bounce between two builds.
fn worth_moving(slots: u64, here: (u64, u32), there: (u64, u32)) -> bool {
    share(there.0 + slots, there.1) <= share(here.0.saturating_sub(slots), here.1)
}

/// Milliseconds since the Unix epoch.
fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

impl BuildRun {
    fn record_failures(&mut self, failed: Vec<JobFailure>) {
        for f in failed {
            let job = self.plan.jobs[f.job].clone();
            tracing::error!(build = %self.plan.build, job = %job.id, output = %job.output, tries = f.tries, "job failed for good: {}", f.error);
            self.events.push((
                "job-failed".into(),
                format!(
                    "job {} ({}) failed for good after {} tries: {}",
                    job.id, job.output, f.tries, f.error
                ),
            ));
            self.failures.push((job, f));
        }
        self.progress
            .set_workers(self.dispatcher.workers(), self.failures.len());
    }

    fn on_committed(&mut self, c: Committed) {
        match c {
            Committed::Done { index, report } => {
                self.in_commit -= 1;
                self.jobs_run += 1;
                let now = Instant::now();
                self.last_commit = Some(now);
                let job = &self.plan.jobs[index];
                let files = report.written(&job.output);
                self.output_paths
                    .extend(files.iter().map(|(p, _)| p.clone()));
                self.outputs.insert(job.id.clone(), files);
                tracing::debug!(job = %job.id, output = %job.output, "committed");
                if matches!(job.kind, JobKind::StateConfigs { .. }) {
                    self.progress.seed_done();
                } else {
                    self.progress.add(self.plan.units[index]);
                }
                self.units_done += self.plan.units[index];
                self.recent.push_back((now, self.plan.units[index]));
                while self
                    .recent
                    .front()
                    .is_some_and(|(t, _)| now.duration_since(*t) > Duration::from_secs(60))
                {
                    self.recent.pop_front();
                }
                self.reports[index] = Some(*report);
                self.dispatcher.committed(index);
            }
            Committed::Rejected { attempt, why } => {
                self.in_commit -= 1;
                if let Some(i) = self.dispatcher.job_of(attempt) {
                    let job = &self.plan.jobs[i];
                    tracing::warn!(job = %job.id, "output refused, the job runs again: {why}");
                    self.events.push((
                        "attempt-failed".into(),
                        format!("job {} ({}): output refused: {why}", job.id, job.output),
                    ));
                }
                let failed = self.dispatcher.fail(attempt, &why, Instant::now());
                self.record_failures(failed);
            }
            Committed::Fatal(e) => {
                tracing::error!(build = %self.plan.build, "cannot commit outputs: {e}");
                self.fatal = Some(format!("cannot commit outputs: {e}"));
            }
        }
    }

    async fn on_claim(&mut self, q: Query, over: ClaimReply) {
        let claim = match decode::<Claim>(&q, "claim") {
            Ok(c) => c,
            Err(reply) => return rpc::answer(&q, reply).await,
        };
        let ended = self.dispatcher.finished() || self.cancelled || self.fatal.is_some();
        match handlers::claim(
            &self.dispatcher,
            &claim,
            ended.then_some(over),
            Instant::now(),
        ) {
            ClaimNow::Reply(reply) => rpc::answer(&q, codec::encode(&reply)).await,
            ClaimNow::Hold { max, until } => self.waiters.push(Waiter {
                query: q,
                worker: claim.worker,
                max,
                until,
            }),
        }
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
            let (outputs, train_inputs) = (&self.outputs, &self.plan.train_inputs);
            let inputs = |a: &Assignment| {
                let mut inputs: Vec<(String, String)> = a
                    .job
                    .inputs
                    .iter()
                    .filter_map(|id| outputs.get(id))
                    .flatten()
                    .cloned()
                    .collect();
                if matches!(a.job.kind, JobKind::Train { .. }) {
                    inputs.extend(train_inputs.iter().cloned());
                }
                inputs
            };
            match handlers::serve_held(
                &mut self.dispatcher,
                (w.worker, w.max, w.until),
                now,
                inputs,
            ) {
                Some(reply) => {
                    if matches!(reply, ClaimReply::Jobs(_)) {
                        self.first_assignment.get_or_insert(now);
                    }
                    replies.push((w.query, codec::encode(&reply)));
                }
                None => kept.push(w),
            }
        }
        self.waiters = kept;
        for (q, bytes) in replies {
            rpc::answer(&q, bytes).await;
        }
    }

    /// Takes results for commit; returns (worker, demos) of each accepted one.
    async fn on_done(&mut self, q: Query) -> Vec<(u64, u64)> {
        let done = match decode::<Done>(&q, "done") {
            Ok(d) => d,
            Err(reply) => {
                rpc::answer(&q, reply).await;
                return Vec::new();
            }
        };
        let worker = self.dispatcher.worker(done.worker).map_or_else(
            || format!("unknown worker {}", done.worker),
            |w| w.name.clone(),
        );
        let outcome = handlers::done(&mut self.dispatcher, &self.plan.units, done, Instant::now());
        for (job, why) in handlers::dropped_jobs(&self.dispatcher, &self.plan.jobs, &outcome.reply)
        {
            tracing::warn!(worker = %worker, job = %job.id, "result dropped: {why}");
        }
        for (index, attempt, output) in outcome.to_commit {
            self.in_commit += 1;
            let job = self.plan.jobs[index].clone();
            let request = CommitRequest {
                index,
                attempt,
                job,
                output,
            };
            let sent = self
                .commit_tx
                .as_ref()
                .context("the committer is stopped")
                .and_then(|c| c.send(request).context("the committer is gone"));
            if sent.is_err() {
                self.in_commit -= 1;
            }
        }
        for (i, error) in outcome.errors {
            let job = &self.plan.jobs[i];
            tracing::warn!(worker = %worker, job = %job.id, "job failed on the worker: {error}");
            self.events.push((
                "attempt-failed".into(),
                format!(
                    "job {} ({}) failed on {worker}: {error}",
                    job.id, job.output
                ),
            ));
        }
        self.record_failures(outcome.failed);
        let (reply, credited) = (outcome.reply, outcome.credited);
        rpc::answer(&q, codec::encode(&reply)).await;
        credited
    }

    async fn on_renew(&mut self, q: Query, release: bool) {
        let key = if release { "release" } else { "renew" };
        let renew = match decode::<Renew>(&q, key) {
            Ok(r) => r,
            Err(reply) => return rpc::answer(&q, reply).await,
        };
        let reply = handlers::renew(&mut self.dispatcher, &renew, release, Instant::now());
        rpc::answer(&q, codec::encode(&reply)).await;
    }

    async fn on_input(&mut self, q: Query) {
        let fetch = match decode::<Fetch>(&q, "input") {
            Ok(f) => f,
            Err(reply) => return rpc::answer(&q, reply).await,
        };
        let reply = handlers::input(&self.output_paths, &self.dir, &fetch);
        rpc::answer(&q, codec::encode(&reply)).await;
    }
}

/// Decodes a request without answering it (to look before routing).
fn peek<T: serde::de::DeserializeOwned>(q: &Query) -> Result<T, DecodeError> {
    let bytes = q
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    codec::decode::<T>(&bytes)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Where hellos go when each picks the build of least share (oldest on a tie).
    fn arrive(workers: usize, priorities: &[u32]) -> Vec<u64> {
        let mut slots = vec![0u64; priorities.len()];
        for _ in 0..workers {
            let best = (0..priorities.len())
                .min_by(|&a, &b| {
                    share(slots[a], priorities[a])
                        .total_cmp(&share(slots[b], priorities[b]))
                        .then(a.cmp(&b))
                })
                .expect("a build");
            slots[best] += 1;
        }
        slots
    }

    #[test]
    fn workers_are_shared_by_priority() {
        assert_eq!(arrive(4, &[1, 1]), [2, 2]);
        assert_eq!(arrive(3, &[2, 1]), [2, 1]);
        assert_eq!(arrive(6, &[1, 2]), [2, 4]);
    }

    #[test]
    fn an_idle_worker_moves_only_where_it_is_needed_more() {
        // Both workers on the first build, a second arrives: one moves, not two.
        assert!(worth_moving(1, (2, 1), (0, 1)));
        assert!(!worth_moving(1, (1, 1), (1, 1)));
        // A lone worker stays: moving would only swap which build waits.
        assert!(!worth_moving(1, (1, 1), (0, 1)));
        // Priority 3 against 1 with four workers: the high one keeps three.
        assert!(worth_moving(1, (4, 3), (0, 1)));
        assert!(!worth_moving(1, (3, 3), (1, 1)));
    }
}
