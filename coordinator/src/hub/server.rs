//! The coordinator's side of the protocol: a [`Hub`] of builds on one Zenoh
//! session. Each build declares its queryables (claim, done, renew, release,
//! input) and watches its workers' liveliness tokens; every query and token
//! change lands in one channel, so one event loop owns every build's
//! [`Dispatcher`] and no lock guards their state. A committer thread per build
//! checks, writes and records outputs in batches. The Zenoh glue is
//! [`crate::hub::transport`], one build's state [`crate::hub::build_run`],
//! the rules [`crate::hub::handlers`].
//!
//! `coordinator submit` serves one build on a hub ([`crate::hub::one_build`]); the long-lived
//! `coordinator serve` keeps many on one, sharing its workers between them:
//! a hello goes to the build with the fewest slots for its priority, and a
//! worker that holds nothing moves to a build that needs it more.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_protocol::build_id::BuildId;
use leap_protocol::keys::Request;
use leap_protocol::messages::{
    Checkpoint, CheckpointReply, Claim, ClaimReply, Done, DoneReply, Fetch, FetchReply, Hello,
    HelloReply, Leave, LeaveReply, Renew, RenewReply,
};
use tokio::sync::mpsc;
use zenoh::query::{Query, Queryable};

use crate::hub::build_run::{BuildOutcome, BuildPlan, BuildRun};
use crate::hub::commit::{CommitRequest, Committed, commit_loop};
use crate::hub::dispatch::Policy;
use crate::hub::events::BuildEvent;
use crate::hub::handlers::{self, Candidate, HelloRoute, share};
use crate::hub::job_table::JobTable;
use crate::hub::roster::Roster;
use crate::hub::transitions::TransitionStatus;
use crate::hub::transport::{self, Incoming, Registration};
use crate::hub::views::BuildCounters;

/// How to serve.
#[derive(Clone, Debug)]
pub struct HubOptions {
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
    /// training step; `--tls FOLDER` under TLS).
    pub local_args: Vec<String>,
    /// Plain, or mutual TLS with the roster it enforces.
    pub security: leap_protocol::security::Security,
}

impl HubOptions {
    /// Every endpoint it listens on or connects to, for messages.
    pub fn endpoints(&self) -> String {
        self.listen
            .iter()
            .chain(&self.connect)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One step of the hub's loop: a worker's message, a committer's result, or
/// time passing (leases expire, progress redraws).
pub struct HubEvent(Step);

enum Step {
    Incoming(Incoming),
    Committed(BuildId, Committed),
    Tick,
}

impl HubEvent {
    /// Whether it is the periodic tick (when a host does its own periodic work).
    pub fn is_tick(&self) -> bool {
        matches!(self.0, Step::Tick)
    }
}

/// Builds on one session.
pub struct Hub {
    builds: BTreeMap<BuildId, BuildRun<Query>>,
    /// Each served build's queryables and token watch (kept while it runs).
    registrations: BTreeMap<BuildId, Registration>,
    /// Builds that ended, still answering their workers for a while.
    retired: BTreeMap<BuildId, (Instant, Registration)>,
    incoming_tx: mpsc::UnboundedSender<Incoming>,
    incoming_rx: mpsc::UnboundedReceiver<Incoming>,
    committed_tx: mpsc::UnboundedSender<(BuildId, Committed)>,
    committed_rx: mpsc::UnboundedReceiver<(BuildId, Committed)>,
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
        let hello = transport::declare_hello(session, incoming_tx.clone()).await?;
        let epoch = (std::process::id() ^ (Instant::now().elapsed().as_nanos() as u32))
            .wrapping_mul(2_654_435_761)
            ^ std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
        Ok(Hub {
            builds: BTreeMap::new(),
            registrations: BTreeMap::new(),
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
        let (commit_tx, commit_rx) = std_mpsc::channel::<CommitRequest>();
        let committer = {
            let (dir, build, results) =
                (dir.to_path_buf(), build.clone(), self.committed_tx.clone());
            std::thread::Builder::new()
                .name("leap-committer".into())
                .spawn(move || commit_loop(&build, &dir, table, &commit_rx, &results))
                .context("cannot start the committer thread")?
        };
        let registration = transport::register(session, &build, &self.incoming_tx).await?;
        self.next_seq += 1;
        let run = BuildRun::new(
            plan,
            self.next_seq,
            (self.policy, self.epoch),
            progress,
            dir.to_path_buf(),
            (commit_tx, committer),
        );
        let open = run.open();
        self.registrations.insert(build.clone(), registration);
        self.builds.insert(build, run);
        Ok(open)
    }

    /// Takes what happened to each build since the last call, for a
    /// service's logs (failed attempts, workers joining, leaving and moving,
    /// jobs failing for good).
    pub fn drain_events(&mut self) -> Vec<(BuildId, BuildEvent)> {
        let mut out = Vec::new();
        for (id, b) in &mut self.builds {
            out.extend(b.drain_events().map(|e| (id.clone(), e)));
        }
        out
    }

    /// Builds being served, by id.
    pub fn builds(&self) -> impl Iterator<Item = &BuildId> {
        self.builds.keys()
    }

    /// Builds that are over (every job done or failed and committed, a fatal
    /// commit error, or cancelled): [`Hub::take`] them.
    pub fn ended(&self) -> Vec<BuildId> {
        self.builds
            .iter()
            .filter(|(_, b)| b.ended())
            .map(|(id, _)| id.clone())
            .collect()
    }

    /// Marks a build cancelled: it ends at the next [`Hub::ended`].
    pub fn cancel(&mut self, build: &str) -> bool {
        match self.builds.get_mut(build) {
            Some(b) => {
                b.cancel();
                true
            }
            None => false,
        }
    }

    /// A build's counters.
    pub fn counters(&self, build: &str) -> Option<BuildCounters> {
        Some(self.builds.get(build)?.counters())
    }

    /// Each transition's status in a build being served (for its drawing).
    pub fn transitions(&self, build: &str) -> Option<Vec<TransitionStatus>> {
        Some(self.builds.get(build)?.transitions())
    }

    /// The number of attempts a worker of `build` holds.
    pub fn held(&self, build: &str, worker: u64) -> usize {
        self.builds.get(build).map_or(0, |b| b.held(worker))
    }

    /// Stops serving a build: its remaining claims are told the build is over,
    /// its committer is joined, and its outcome returned.
    pub fn take(&mut self, build: &str) -> Option<BuildOutcome> {
        let (id, b) = self.builds.remove_entry(build)?;
        let (held, outcome) = b.finish();
        let reply = self.over_reply();
        for query in held {
            let reply = reply.clone();
            tokio::spawn(async move { transport::reply(&query, &reply).await });
        }
        self.roster.build_ended(build);
        if let Some(registration) = self.registrations.remove(&id) {
            self.retired.insert(id, (Instant::now(), registration));
        }
        Some(outcome)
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
                    b.tick(now);
                }
                self.retired.retain(|_, (at, _)| at.elapsed() < RETIRED_FOR);
            }
        }
        for b in self.builds.values_mut() {
            for (query, reply) in b.serve_waiters() {
                transport::reply(&query, &reply).await;
            }
        }
    }

    async fn on_incoming(&mut self, incoming: Incoming) {
        match incoming {
            Incoming::Hello(q) => self.on_hello(q).await,
            Incoming::Gone { build, worker } => {
                let Some(b) = self.builds.get_mut(&build) else {
                    return;
                };
                b.on_gone(worker);
                self.roster.gone(&build, worker);
            }
            Incoming::Request { build, kind, query } => {
                if !self.builds.contains_key(&build) {
                    return self.on_retired(kind, query).await;
                }
                if kind == Request::Claim && self.should_move(&build, &query) {
                    return transport::reply(&query, &ClaimReply::Moved).await;
                }
                let over = self.over_reply();
                let Some(b) = self.builds.get_mut(&build) else {
                    return;
                };
                match kind {
                    Request::Claim => {
                        let Some(claim) = transport::decode::<Claim>(&query, "claim").await else {
                            return;
                        };
                        if let Some((query, reply)) = b.on_claim(&claim, query, over) {
                            transport::reply(&query, &reply).await;
                        }
                    }
                    Request::Done => {
                        let Some(done) = transport::decode::<Done>(&query, "done").await else {
                            return;
                        };
                        let (reply, credited) = b.on_done(done);
                        transport::reply(&query, &reply).await;
                        for (worker, units) in credited {
                            self.roster.credit(&build, worker, units, now_ms());
                        }
                    }
                    Request::Renew | Request::Release => {
                        let release = kind == Request::Release;
                        let Some(renew) = transport::decode::<Renew>(&query, kind.name()).await
                        else {
                            return;
                        };
                        transport::reply(&query, &b.on_renew(&renew, release)).await;
                    }
                    Request::Input => {
                        let Some(fetch) = transport::decode::<Fetch>(&query, "input").await else {
                            return;
                        };
                        transport::reply(&query, &b.on_input(&fetch)).await;
                    }
                    Request::Checkpoint => {
                        let Some(checkpoint) =
                            transport::decode::<Checkpoint>(&query, "checkpoint").await
                        else {
                            return;
                        };
                        transport::reply(&query, &b.on_checkpoint(&checkpoint)).await;
                    }
                    Request::Leave => {
                        let Some(leave) = transport::decode::<Leave>(&query, "leave").await else {
                            return;
                        };
                        transport::reply(&query, &b.on_leave(&leave)).await;
                    }
                }
            }
        }
    }

    /// A worker of an ended build: its claims hear that it is over, its
    /// results are dropped, its leases are unknown (so it says hello again).
    async fn on_retired(&self, kind: Request, q: Query) {
        match kind {
            Request::Claim => transport::reply(&q, &self.over_reply()).await,
            Request::Done => {
                if let Some(d) = transport::decode::<Done>(&q, "done").await {
                    let reply = DoneReply {
                        accepted: Vec::new(),
                        dropped: d
                            .results
                            .iter()
                            .map(|r| (r.attempt, "the build is over".to_string()))
                            .collect(),
                    };
                    transport::reply(&q, &reply).await;
                }
            }
            Request::Renew | Request::Release => {
                let reply = RenewReply {
                    lost: Vec::new(),
                    known: false,
                };
                transport::reply(&q, &reply).await;
            }
            Request::Input => {
                transport::reply(&q, &FetchReply::Missing("the build is over".into())).await;
            }
            Request::Checkpoint => {
                let reply = CheckpointReply::Refused("the build is over".into());
                transport::reply(&q, &reply).await;
            }
            Request::Leave => transport::reply(&q, &LeaveReply { known: false }).await,
        }
    }

    /// Whether a claiming worker that holds nothing should serve another
    /// build: one with ready jobs whose share of slots (per priority) would
    /// still be below this build's after the move.
    fn should_move(&mut self, build: &BuildId, q: &Query) -> bool {
        if self.builds.len() < 2 {
            return false;
        }
        let Ok(claim) = transport::peek::<Claim>(q) else {
            return false;
        };
        let Some(b) = self.builds.get(build) else {
            return false;
        };
        // Only a worker that holds nothing moves.
        let Some(slots) = b.idle_worker_slots(claim.worker) else {
            return false;
        };
        let here = b.share();
        let now = Instant::now();
        let better = self.builds.iter_mut().any(|(id, other)| {
            id != build && other.wants_workers(now) && worth_moving(slots, here, other.share())
        });
        if better {
            if let Some(b) = self.builds.get_mut(build) {
                let name = b.move_out(claim.worker, now);
                tracing::info!(worker = %name, from = %build, "worker moved to a build that needs it more");
            }
            self.roster.moved(build, claim.worker);
        }
        better
    }

    async fn on_hello(&mut self, q: Query) {
        let Some(hello) = transport::decode::<Hello>(&q, "hello").await else {
            return;
        };
        let now = Instant::now();
        let candidates: Vec<Candidate<'_>> = self
            .builds
            .iter_mut()
            .map(|(id, b)| b.candidate(id, now))
            .collect();
        let build = match handlers::route(&hello, &candidates) {
            HelloRoute::Join(build) => build,
            HelloRoute::Wait => return,
            HelloRoute::Refuse(why) => {
                tracing::warn!(worker = %hello.name, host = %hello.host, "refused: {why}");
                return transport::reply(&q, &HelloReply::Refused(why)).await;
            }
        };
        let lease_ms = self.policy.lease.as_millis() as u64;
        let Some((build, b)) = self
            .builds
            .iter_mut()
            .find(|(id, _)| **id == build.as_str())
        else {
            return;
        };
        let welcome = b.welcome(&hello, lease_ms);
        tracing::info!(worker = %hello.name, host = %hello.host, pid = hello.pid, slots = hello.slots, build = %build, "worker joined");
        let id = welcome.worker;
        self.roster
            .welcome(&hello.name, &hello.host, hello.slots, (build, id), now_ms());
        transport::reply(&q, &HelloReply::Welcome(welcome)).await;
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
