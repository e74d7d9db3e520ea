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
use leap_protocol::messages::{
    Assignment, Checkpoint, CheckpointReply, Claim, ClaimReply, Done, DoneReply, Fetch, FetchReply,
    JobReport, Leave, LeaveReply, Renew, RenewReply,
};
use zenoh::query::Query;

use crate::hub::checkpoints;
use crate::hub::commit::{CommitRequest, Committed};
use crate::hub::dispatch::{Dispatcher, JobFailure};
use crate::hub::events::BuildEvent;
use crate::hub::handlers::{self, ClaimNow};
use crate::hub::progress::Progress;
use crate::hub::server::BuildPlan;
use crate::hub::transport::Registration;

/// A claim held open until jobs are ready or its wait is over.
pub struct Waiter {
    /// The claim, answered when its wait ends.
    pub query: Query,
    worker: u64,
    max: usize,
    until: Instant,
}

/// One build being served.
pub struct BuildRun {
    pub(super) plan: BuildPlan,
    /// Its place in submission order.
    pub(super) seq: u64,
    pub(super) dispatcher: Dispatcher,
    pub(super) waiters: Vec<Waiter>,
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
    pub(super) registration: Registration,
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

impl BuildRun {
    /// A build to serve: `plan` with its committer and its registration.
    pub fn new(
        plan: BuildPlan,
        seq: u64,
        dispatcher: Dispatcher,
        progress: Progress,
        dir: PathBuf,
        committer: (std_mpsc::Sender<CommitRequest>, std::thread::JoinHandle<()>),
        registration: Registration,
    ) -> BuildRun {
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
            registration,
            recent: VecDeque::new(),
            units_done,
            fatal: None,
            cancelled: false,
            events: Vec::new(),
            leaving: HashSet::new(),
        }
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
        query: Query,
        over: ClaimReply,
    ) -> Option<(Query, ClaimReply)> {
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
    pub fn serve_waiters(&mut self) -> Vec<(Query, ClaimReply)> {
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
