//! One build being served: its dispatcher, the claims it holds open, what it
//! committed, its progress and events. Every method takes a decoded message
//! and returns the reply (or the queries whose wait is over): the transport
//! ([`crate::hub::transport`]) decodes and answers, the rules are
//! [`crate::hub::handlers`].

use std::collections::{HashMap, HashSet, VecDeque};
use std::path::PathBuf;
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use leap_common::jobs::{Job, JobId, JobKind};
use leap_protocol::build_id::BuildId;
use leap_protocol::messages::{
    Asset, Assignment, Checkpoint, CheckpointReply, Claim, ClaimReply, Done, DoneReply, Fetch,
    FetchReply, Hello, JobReport, Leave, LeaveReply, Renew, RenewReply, Welcome,
};

use crate::hub::checkpoints;
use crate::hub::commit::{CommitRequest, Committed};
use crate::hub::dispatch::{Dispatcher, JobFailure, Policy};
use crate::hub::events::BuildEvent;
use crate::hub::handlers::{self, Candidate, ClaimNow};
use crate::hub::progress::Progress;

/// A claim held open until jobs are ready or its wait is over; `R` is how
/// it is answered (the hub's: a Zenoh query).
pub struct Waiter<R> {
    /// The claim, answered when its wait ends.
    pub query: R,
    worker: u64,
    max: usize,
    until: Instant,
}

/// What a hub serves: one build's jobs and what its workers need to know.
pub struct BuildPlan {
    /// The build's id in keys.
    pub build: BuildId,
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
    /// What a worker must offer to serve it ([`leap_protocol::messages::capability`]).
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

/// How the build went.
pub struct BuildOutcome {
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

/// One build being served; `R` answers its held claims (the hub's: a Zenoh
/// query; tests: anything).
pub struct BuildRun<R> {
    pub(super) plan: BuildPlan,
    /// Its place in submission order.
    pub(super) seq: u64,
    pub(super) dispatcher: Dispatcher,
    pub(super) waiters: Vec<Waiter<R>>,
    /// Files of committed jobs: id -> [(path, SHA-256)]; what inputs may be fetched.
    outputs: HashMap<JobId, Vec<(String, String)>>,
    /// Their paths, and those of the checkpoints: what a worker may fetch.
    output_paths: HashSet<String>,
    /// The last checkpoint of each train job not committed yet: listed as the
    /// job's inputs, so its next attempt resumes from it on any worker.
    checkpoints: HashMap<JobId, checkpoints::Stored>,
    pub(super) reports: Vec<Option<JobReport>>,
    pub(super) failures: Vec<(Job, JobFailure)>,
    /// Outputs sent to the committer and not back yet.
    pub(super) in_commit: usize,
    pub(super) jobs_run: u64,
    pub(super) workers_seen: u64,
    pub(super) progress: Progress,
    dir: PathBuf,
    pub(super) first_assignment: Option<Instant>,
    pub(super) last_commit: Option<Instant>,
    pub(super) commit_tx: Option<std_mpsc::Sender<CommitRequest>>,
    pub(super) committer: Option<std::thread::JoinHandle<()>>,
    /// Demos committed, with when (the rate `status` shows).
    pub(super) recent: VecDeque<(Instant, u64)>,
    pub(super) units_done: u64,
    pub(super) fatal: Option<String>,
    pub(super) cancelled: bool,
    /// What happened, for a service's logs, oldest first.
    pub(super) events: Vec<BuildEvent>,
    /// Workers that said they are leaving ([`BuildRun::on_leave`]).
    leaving: HashSet<u64>,
}

impl<R> BuildRun<R> {
    /// A build to serve: `plan` with its committer, dispatched under
    /// `(policy, epoch)`; `show_progress` draws its bar.
    pub fn new(
        plan: BuildPlan,
        seq: u64,
        (policy, epoch): (Policy, u32),
        show_progress: bool,
        dir: PathBuf,
        committer: (std_mpsc::Sender<CommitRequest>, std::thread::JoinHandle<()>),
    ) -> BuildRun<R> {
        let done: Vec<bool> = plan.done.iter().map(Option::is_some).collect();
        let dispatcher = Dispatcher::new(plan.jobs.clone(), &done, policy, epoch);
        // What is left: state configurations (one each), then units.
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
        let progress = if show_progress {
            Progress::new(pending(true), pending(false), plan.unit)
        } else {
            Progress::hidden(pending(true), pending(false), plan.unit)
        };
        let mut outputs = HashMap::new();
        for (j, r) in plan.jobs.iter().zip(&plan.done) {
            if let Some(r) = r {
                outputs.insert(j.id.clone(), r.written(&j.output));
            }
        }
        // Checkpoints a run before this one stored (a restarted coordinator).
        let checkpoints: HashMap<JobId, checkpoints::Stored> = plan
            .jobs
            .iter()
            .zip(&plan.done)
            .filter(|(j, d)| d.is_none() && matches!(j.kind, JobKind::Train { .. }))
            .filter_map(|(j, _)| Some((j.id.clone(), checkpoints::stored(&dir, &j.id)?)))
            .collect();
        let units_done = plan
            .units
            .iter()
            .zip(&plan.done)
            .filter(|(_, d)| d.is_some())
            .map(|(u, _)| *u)
            .sum();
        BuildRun {
            output_paths: outputs
                .values()
                .flatten()
                .chain(&plan.train_inputs)
                .chain(checkpoints.values().flatten())
                .map(|(p, _)| p.clone())
                .collect(),
            checkpoints,
            reports: plan.done.clone(),
            plan,
            seq,
            dispatcher,
            waiters: Vec::new(),
            outputs,
            failures: Vec::new(),
            in_commit: 0,
            jobs_run: 0,
            workers_seen: 0,
            progress,
            dir,
            first_assignment: None,
            last_commit: None,
            commit_tx: Some(committer.0),
            committer: Some(committer.1),
            recent: VecDeque::new(),
            units_done,
            fatal: None,
            cancelled: false,
            events: Vec::new(),
            leaving: HashSet::new(),
        }
    }

    /// Jobs left to run.
    pub fn open(&self) -> usize {
        self.dispatcher.open()
    }

    /// Ends the run: the claims it still holds (each to be told the build is
    /// over) and what it gave, once its committer has written everything sent.
    pub fn finish(mut self) -> (Vec<R>, BuildOutcome) {
        let held = std::mem::take(&mut self.waiters)
            .into_iter()
            .map(|w| w.query)
            .collect();
        drop(self.commit_tx.take());
        if let Some(c) = self.committer.take() {
            let _ = c.join();
        }
        self.progress.finish();
        let outcome = BuildOutcome {
            jobs: self.plan.jobs,
            reports: self.reports,
            failures: self.failures,
            jobs_run: self.jobs_run,
            workers_seen: self.workers_seen,
            busy: match (self.first_assignment, self.last_commit) {
                (Some(a), Some(z)) => z.saturating_duration_since(a),
                _ => Duration::ZERO,
            },
            fatal: self.fatal,
        };
        (held, outcome)
    }

    /// A `hello` routed here joins: its id and its welcome.
    pub fn welcome(&mut self, hello: &Hello, lease_ms: u64) -> Welcome {
        let id = self
            .dispatcher
            .add_worker(&hello.name, &hello.host, hello.slots);
        self.workers_seen += 1;
        self.events.push(BuildEvent::WorkerJoined {
            name: hello.name.clone(),
            host: hello.host.clone(),
            slots: hello.slots,
        });
        self.progress
            .set_workers(self.dispatcher.workers(), self.failures.len());
        Welcome {
            build: self.plan.build.clone(),
            worker: id,
            job_name: self.plan.job_name.clone(),
            job_text: self.plan.job_text.clone(),
            assets: self.plan.assets.clone(),
            lease_ms,
        }
    }

    /// How the build looks to a `hello` being routed ([`handlers::route`]).
    pub fn candidate<'a>(&'a mut self, id: &'a str, now: Instant) -> Candidate<'a> {
        Candidate {
            id,
            seq: self.seq,
            over: self.cancelled || self.dispatcher.finished(),
            needs: self.plan.capability,
            ready: self.dispatcher.has_ready(now),
            slots: self.dispatcher.slots(),
            priority: self.plan.priority,
        }
    }

    /// Its workers' slots and its priority: its share against other builds.
    pub fn share(&self) -> (u64, u32) {
        (self.dispatcher.slots(), self.plan.priority)
    }

    /// Whether it could use another worker now: not cancelled, jobs ready.
    pub fn wants_workers(&mut self, now: Instant) -> bool {
        !self.cancelled && self.dispatcher.has_ready(now)
    }

    /// The slots of `worker` if it holds nothing (so may move to another build).
    pub fn idle_worker_slots(&self, worker: u64) -> Option<u64> {
        let info = self.dispatcher.worker(worker)?;
        info.held.is_empty().then(|| u64::from(info.slots.max(1)))
    }

    /// The attempts `worker` holds.
    pub fn held(&self, worker: u64) -> usize {
        self.dispatcher.worker(worker).map_or(0, |w| w.held.len())
    }

    /// Takes an idle `worker` off to serve another build; its name.
    pub fn move_out(&mut self, worker: u64, now: Instant) -> String {
        let name = self
            .dispatcher
            .worker(worker)
            .map_or_else(|| "?".to_string(), |w| w.name.clone());
        self.dispatcher.remove_worker(worker, "moved", now);
        self.events
            .push(BuildEvent::WorkerMoved { name: name.clone() });
        name
    }

    /// Time passed: leases that ran out are retried or fail for good.
    pub fn tick(&mut self, now: Instant) {
        let failed = self.dispatcher.expire(now);
        self.record_failures(failed);
    }

    /// Marks it cancelled: it is [`BuildRun::ended`] from now on.
    pub fn cancel(&mut self) {
        self.cancelled = true;
    }

    /// What happened since the last call, oldest first.
    pub fn drain_events(&mut self) -> impl Iterator<Item = BuildEvent> + '_ {
        self.events.drain(..)
    }

    /// Over: every job done or failed and committed, a fatal commit error, or cancelled.
    pub fn ended(&self) -> bool {
        self.cancelled
            || self.fatal.is_some()
            || (self.dispatcher.finished() && self.in_commit == 0)
    }

    pub(super) fn record_failures(&mut self, failed: Vec<JobFailure>) {
        for f in failed {
            let job = self.plan.jobs[f.job].clone();
            tracing::error!(build = %self.plan.build, job = %job.id, output = %job.output, tries = f.tries, "job failed for good: {}", f.error);
            self.events.push(BuildEvent::JobFailed {
                job: job.id.clone(),
                output: job.output.clone(),
                tries: f.tries,
                error: f.error.clone(),
            });
            self.failures.push((job, f));
        }
        self.progress
            .set_workers(self.dispatcher.workers(), self.failures.len());
    }

    /// `leave`: a worker stopping on a signal, said at the default level so
    /// that a leaving worker reads as leaving (a `scancel`), not as a crash.
    pub fn on_leave(&mut self, leave: &Leave) -> LeaveReply {
        let Some(name) = self.dispatcher.worker(leave.worker).map(|i| i.name.clone()) else {
            return LeaveReply { known: false };
        };
        self.leaving.insert(leave.worker);
        let event = BuildEvent::WorkerLeaving {
            name: name.clone(),
            holding: leave.holding,
            handing_back: leave.handing_back,
        };
        tracing::warn!(worker = %name, build = %self.plan.build, "{}", event.message());
        self.events.push(event);
        LeaveReply { known: true }
    }

    /// A worker's token vanished: what it held runs again elsewhere.
    pub fn on_gone(&mut self, worker: u64) {
        let name = self.dispatcher.worker(worker).map(|i| i.name.clone());
        if let Some(name) = name {
            if self.leaving.remove(&worker) {
                tracing::warn!(worker = %name, build = %self.plan.build, "worker left");
                self.events.push(BuildEvent::WorkerLeft { name });
            } else {
                self.events
                    .push(BuildEvent::WorkerGone { name: name.clone() });
                if self.dispatcher.finished() {
                    tracing::debug!(worker = %name, "worker left");
                } else {
                    tracing::warn!(worker = %name, build = %self.plan.build, "worker gone (its liveliness token vanished)");
                }
            }
        }
        let failed = self
            .dispatcher
            .remove_worker(worker, "died while running it", Instant::now());
        self.record_failures(failed);
    }

    /// The committer's result for one output.
    pub fn on_committed(&mut self, c: Committed) {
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
                if let Some(stale) = self.checkpoints.remove(&job.id) {
                    unlist(&mut self.output_paths, stale);
                    checkpoints::remove(&self.dir, &job.id);
                }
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
                    self.events.push(BuildEvent::AttemptFailed {
                        job: job.id.clone(),
                        output: job.output.clone(),
                        why: format!("output refused: {why}"),
                    });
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

    /// `claim`: answered now, or held (`query` kept) until jobs are ready.
    /// `over` is what a claim of an ended build hears.
    pub fn on_claim(
        &mut self,
        claim: &Claim,
        query: R,
        over: ClaimReply,
    ) -> Option<(R, ClaimReply)> {
        let ended = self.dispatcher.finished() || self.cancelled || self.fatal.is_some();
        match handlers::claim(
            &self.dispatcher,
            claim,
            ended.then_some(over),
            Instant::now(),
        ) {
            ClaimNow::Reply(reply) => Some((query, reply)),
            ClaimNow::Hold { max, until } => {
                self.waiters.push(Waiter {
                    query,
                    worker: claim.worker,
                    max,
                    until,
                });
                None
            }
        }
    }

    /// Held claims that can get jobs now, or whose wait is over, with their replies.
    pub fn serve_waiters(&mut self) -> Vec<(R, ClaimReply)> {
        if self.waiters.is_empty() {
            return Vec::new();
        }
        let now = Instant::now();
        let mut replies = Vec::new();
        let mut kept = Vec::new();
        for w in std::mem::take(&mut self.waiters) {
            let (outputs, train_inputs, checkpoints) =
                (&self.outputs, &self.plan.train_inputs, &self.checkpoints);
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
                    inputs.extend(checkpoints.get(&a.job.id).into_iter().flatten().cloned());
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
                    replies.push((w.query, reply));
                }
                None => kept.push(w),
            }
        }
        self.waiters = kept;
        replies
    }

    /// `done`: outputs go to the committer. Returns the reply and (worker,
    /// demos) of each accepted result.
    pub fn on_done(&mut self, done: Done) -> (DoneReply, Vec<(u64, u64)>) {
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
            self.events.push(BuildEvent::AttemptFailed {
                job: job.id.clone(),
                output: job.output.clone(),
                why: format!("failed on {worker}: {error}"),
            });
        }
        self.record_failures(outcome.failed);
        (outcome.reply, outcome.credited)
    }

    /// `renew`, or `release` when `release`.
    pub fn on_renew(&mut self, renew: &Renew, release: bool) -> RenewReply {
        handlers::renew(&mut self.dispatcher, renew, release, Instant::now())
    }

    /// `checkpoint`: a running train job's checkpoint, kept if its worker
    /// holds the attempt. Written here, on the hub's loop: one every
    /// `train.every` steps of one job, a few MB.
    pub fn on_checkpoint(&mut self, checkpoint: &Checkpoint) -> CheckpointReply {
        let index = match handlers::checkpoint_job(&self.dispatcher, checkpoint) {
            Ok(i) => i,
            Err(why) => return CheckpointReply::Refused(why),
        };
        let job = self.plan.jobs[index].id.clone();
        match checkpoints::store(&self.dir, &job, &checkpoint.files) {
            Ok((stored, step)) => {
                tracing::info!(job = %job, step, "checkpoint kept: the job resumes from it anywhere");
                if let Some(old) = self.checkpoints.insert(job, stored.clone()) {
                    unlist(&mut self.output_paths, old);
                }
                self.output_paths.extend(stored.into_iter().map(|(p, _)| p));
                CheckpointReply::Stored
            }
            Err(e) => {
                tracing::warn!(job = %job, "checkpoint not kept: {e:#}");
                CheckpointReply::Refused(format!("{e:#}"))
            }
        }
    }

    /// `input`: a committed output's bytes.
    pub fn on_input(&self, fetch: &Fetch) -> FetchReply {
        handlers::input(&self.output_paths, &self.dir, fetch)
    }
}

/// A replaced or committed checkpoint's files are no longer served.
fn unlist(output_paths: &mut HashSet<String>, stored: checkpoints::Stored) {
    for (path, _) in stored {
        output_paths.remove(&path);
    }
}

#[cfg(test)]
mod tests {
    use leap_protocol::messages::capability;

    use super::*;
    use crate::hub::dispatch::Policy;

    /// A build of `n` no-op jobs whose held claims are answered by a number,
    /// and the committer's end of its channel.
    fn run(
        n: usize,
    ) -> (
        BuildRun<u32>,
        std_mpsc::Receiver<CommitRequest>,
        tempfile::TempDir,
    ) {
        let jobs: Vec<Job> = (0..n as u64)
            .map(|i| Job::new("b", JobKind::Noop { index: i }, vec![], format!("n{i}"), ""))
            .collect();
        let policy = Policy {
            lease: Duration::from_secs(10),
            max_attempts: 3,
            // Retries are ready at once: no test waits out a backoff.
            backoff: Duration::ZERO,
        };
        let plan = BuildPlan {
            build: BuildId::named("b"),
            job_name: "test".into(),
            job_text: String::new(),
            assets: Vec::new(),
            done: vec![None; n],
            capability: capability::SIM,
            units: vec![1; n],
            unit: "demos",
            priority: 1,
            train_inputs: Vec::new(),
            jobs,
        };
        let dir = tempfile::tempdir().expect("a folder");
        let (tx, rx) = std_mpsc::channel();
        // The test reads the committer's channel itself: this one only ends.
        let committer = std::thread::Builder::new()
            .name("test-committer".into())
            .spawn(|| {})
            .expect("a thread");
        let run = BuildRun::new(
            plan,
            1,
            (policy, 1),
            false,
            dir.path().to_path_buf(),
            (tx, committer),
        );
        (run, rx, dir)
    }

    fn claim(worker: u64, max: u32, wait_ms: u64) -> Claim {
        Claim {
            worker,
            max,
            wait_ms,
        }
    }

    /// A claim is held, then answered through its own handle with as many
    /// jobs as it asked for; a second one finds the rest.
    #[test]
    fn held_claims_are_answered_through_their_handle_with_ready_jobs() {
        let (mut run, _rx, _dir) = run(3);
        let w = run.dispatcher.add_worker("w", "host", 2);
        assert!(
            run.on_claim(&claim(w, 2, 1000), 7, ClaimReply::Finished)
                .is_none()
        );
        let replies = run.serve_waiters();
        assert_eq!(replies.len(), 1);
        let (handle, reply) = &replies[0];
        assert_eq!(*handle, 7);
        let ClaimReply::Jobs(jobs) = reply else {
            panic!("jobs, not {reply:?}")
        };
        assert_eq!(jobs.len(), 2);
        assert!(run.first_assignment.is_some() && run.waiters.is_empty());
        assert!(
            run.on_claim(&claim(w, 2, 1000), 8, ClaimReply::Finished)
                .is_none()
        );
        match &run.serve_waiters()[..] {
            [(8, ClaimReply::Jobs(rest))] => assert_eq!(rest.len(), 1),
            other => panic!("the last job, not {other:?}"),
        }
    }

    /// Nothing ready: the claim stays held until its wait is over, then
    /// hears `Nothing`; an unknown worker hears `Unknown` at once, and a
    /// claim of an ended build the reply it was given for that.
    #[test]
    fn claims_without_jobs_wait_and_ended_builds_answer_at_once() {
        let (mut run, _rx, _dir) = run(1);
        let (a, b) = (
            run.dispatcher.add_worker("a", "host", 1),
            run.dispatcher.add_worker("b", "host", 1),
        );
        assert!(
            run.on_claim(&claim(a, 1, 1000), 1, ClaimReply::Finished)
                .is_none()
        );
        assert!(matches!(
            &run.serve_waiters()[..],
            [(1, ClaimReply::Jobs(_))]
        ));
        assert!(
            run.on_claim(&claim(b, 1, 60_000), 2, ClaimReply::Finished)
                .is_none()
        );
        assert!(run.serve_waiters().is_empty(), "held while its wait lasts");
        assert_eq!(run.waiters.len(), 1);
        assert!(
            run.on_claim(&claim(b, 1, 0), 3, ClaimReply::Finished)
                .is_none()
        );
        let over = run.serve_waiters();
        assert!(
            over.iter()
                .any(|(h, r)| *h == 3 && *r == ClaimReply::Nothing),
            "{over:?}"
        );
        assert_eq!(
            run.on_claim(&claim(99, 1, 1000), 4, ClaimReply::Finished),
            Some((4, ClaimReply::Unknown))
        );
        run.cancelled = true;
        assert!(run.ended());
        assert_eq!(
            run.on_claim(&claim(b, 1, 1000), 5, ClaimReply::Moved),
            Some((5, ClaimReply::Moved))
        );
    }

    /// A worker's token gone: its attempt runs again for another worker,
    /// and the events say so.
    #[test]
    fn a_gone_worker_hands_its_jobs_on() {
        let (mut run, _rx, _dir) = run(1);
        let (a, b) = (
            run.dispatcher.add_worker("a", "host", 1),
            run.dispatcher.add_worker("b", "host", 1),
        );
        run.on_claim(&claim(a, 1, 1000), 1, ClaimReply::Finished);
        assert!(matches!(
            &run.serve_waiters()[..],
            [(1, ClaimReply::Jobs(_))]
        ));
        run.on_gone(a);
        assert!(
            run.events
                .iter()
                .any(|e| matches!(e, BuildEvent::WorkerGone { name } if name == "a"))
        );
        run.on_claim(&claim(b, 1, 1000), 2, ClaimReply::Finished);
        match &run.serve_waiters()[..] {
            [(2, ClaimReply::Jobs(jobs))] => assert_eq!(jobs[0].try_number, 2),
            other => panic!("the job again, not {other:?}"),
        }
    }

    /// A hello is welcomed with the plan; an idle worker moves out and one
    /// holding jobs does not; the end hands back the claims still held and
    /// the committed reports.
    #[test]
    fn workers_join_move_and_the_end_returns_held_claims() {
        let (mut run, _rx, _dir) = run(1);
        let hello = Hello {
            leap_version: "test".into(),
            name: "w".into(),
            host: "h".into(),
            pid: 1,
            slots: 2,
            capabilities: vec![capability::SIM.into()],
            build: None,
        };
        let welcome = run.welcome(&hello, 5000);
        assert_eq!(
            (welcome.job_name.as_str(), welcome.lease_ms),
            ("test", 5000)
        );
        assert_eq!(run.share(), (2, 1));
        let now = Instant::now();
        assert!(run.wants_workers(now));
        assert_eq!(run.candidate("b", now).slots, 2);
        assert_eq!(run.idle_worker_slots(welcome.worker), Some(2));

        // Holding a job, it stays.
        assert!(
            run.on_claim(&claim(welcome.worker, 1, 0), 1, ClaimReply::Finished)
                .is_none()
        );
        assert!(matches!(&run.serve_waiters()[..], [(1, ClaimReply::Jobs(j))] if j.len() == 1));
        assert_eq!(run.held(welcome.worker), 1);
        assert_eq!(run.idle_worker_slots(welcome.worker), None);

        // Nothing is left for the second: its claim waits.
        let other = run.welcome(
            &Hello {
                name: "v".into(),
                ..hello
            },
            5000,
        );
        assert!(
            run.on_claim(&claim(other.worker, 1, 60_000), 8, ClaimReply::Finished)
                .is_none()
        );
        assert!(run.serve_waiters().is_empty());
        assert!(!run.wants_workers(Instant::now()));
        assert_eq!(run.move_out(other.worker, Instant::now()), "v");
        let events: Vec<BuildEvent> = run.drain_events().collect();
        assert!(matches!(events.last(), Some(BuildEvent::WorkerMoved { name }) if name == "v"));

        run.cancel();
        assert!(run.ended());
        let (held, outcome) = run.finish();
        assert_eq!(held, [8], "the claim left waiting is handed back");
        assert_eq!((outcome.jobs.len(), outcome.workers_seen), (1, 2));
        assert!(outcome.reports.iter().all(Option::is_none));
    }
}
