//! Who runs what: the state of every job of a build and of every worker, with
//! no I/O, so every rule here is unit-tested.
//!
//! A job is blocked until its inputs are committed, then ready. A claim hands
//! ready jobs out as attempts, each under a lease its worker renews. An attempt
//! ends in one of three ways: its result is accepted (then committed, or failed
//! if the output does not check out), it fails (an error, its worker died, its
//! lease expired), or it is released unstarted. A failed attempt re-queues the
//! job after a backoff, until `max_attempts` tries have failed; then the job
//! fails for good with the last error. A result that does not quote the
//! job's current attempt is dropped: exactly one attempt is committed per job.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap, HashMap, HashSet, VecDeque};
use std::time::{Duration, Instant};

use leap_common::jobs::{Job, JobId};
use leap_protocol::messages::Assignment;

/// A worker the coordinator knows.
#[derive(Clone, Debug)]
pub struct WorkerInfo {
    /// Its name.
    pub name: String,
    /// Its host.
    pub host: String,
    /// Its slots.
    pub slots: u32,
    /// Attempts it holds.
    pub held: HashSet<u64>,
}

#[derive(Clone, Debug, PartialEq)]
enum State {
    Blocked,
    Ready,
    /// Waiting out a backoff before it is ready again.
    Delayed(Instant),
    Leased {
        attempt: u64,
        worker: u64,
        deadline: Instant,
    },
    /// Its result was accepted; the output is being checked and written.
    Committing {
        attempt: u64,
    },
    Done,
    Failed,
}

/// How a job ended for good without an output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JobFailure {
    /// The job's index.
    pub job: usize,
    /// Tries made.
    pub tries: u32,
    /// The last error.
    pub error: String,
}

/// Settings of the dispatch.
#[derive(Clone, Copy, Debug)]
pub struct Policy {
    /// How long an attempt is held without a renewal.
    pub lease: Duration,
    /// Tries before a job fails.
    pub max_attempts: u32,
    /// Backoff after the first failed try; it doubles with each further one.
    pub backoff: Duration,
}

/// The dispatch state of one build.
pub struct Dispatcher {
    jobs: Vec<Job>,
    state: Vec<State>,
    tries: Vec<u32>,
    last_error: Vec<Option<String>>,
    waiting_on: Vec<usize>,
    dependents: Vec<Vec<usize>>,
    ready: VecDeque<usize>,
    /// Jobs waiting out a backoff, earliest first.
    delayed: BinaryHeap<Reverse<(Instant, usize)>>,
    /// Attempts under a lease now (what expiry looks at).
    leased: HashMap<u64, usize>,
    attempts: HashMap<u64, usize>,
    next_attempt: u64,
    next_worker: u64,
    epoch: u64,
    workers: BTreeMap<u64, WorkerInfo>,
    policy: Policy,
    open: usize,
}

/// Why a result was not accepted.
pub type Dropped = String;

impl Dispatcher {
    /// The jobs of a build; `done[i]` marks jobs already committed (a resume).
    /// `epoch` goes into the high bits of attempt and worker ids, so ids of an
    /// earlier run of the coordinator never match this one's.
    pub fn new(jobs: Vec<Job>, done: &[bool], policy: Policy, epoch: u32) -> Dispatcher {
        let index: HashMap<&JobId, usize> =
            jobs.iter().enumerate().map(|(i, j)| (&j.id, i)).collect();
        let n = jobs.len();
        let mut waiting_on = vec![0; n];
        let mut dependents = vec![Vec::new(); n];
        for (i, j) in jobs.iter().enumerate() {
            for input in &j.inputs {
                if let Some(&k) = index.get(input)
                    && !done[k]
                {
                    waiting_on[i] += 1;
                    dependents[k].push(i);
                }
            }
        }
        let mut state = Vec::with_capacity(n);
        let mut ready = VecDeque::new();
        for i in 0..n {
            state.push(if done[i] {
                State::Done
            } else if waiting_on[i] == 0 {
                ready.push_back(i);
                State::Ready
            } else {
                State::Blocked
            });
        }
        let open = done.iter().filter(|d| !**d).count();
        let epoch = u64::from(epoch) << 32;
        Dispatcher {
            jobs,
            state,
            tries: vec![0; n],
            last_error: vec![None; n],
            waiting_on,
            dependents,
            ready,
            delayed: BinaryHeap::new(),
            leased: HashMap::new(),
            attempts: HashMap::new(),
            next_attempt: epoch,
            next_worker: epoch,
            epoch,
            workers: BTreeMap::new(),
            policy,
            open,
        }
    }

    /// The jobs.
    pub fn jobs(&self) -> &[Job] {
        &self.jobs
    }

    /// Whether every job is done or failed.
    pub fn finished(&self) -> bool {
        self.open == 0
    }

    /// Jobs not yet done or failed.
    pub fn open(&self) -> usize {
        self.open
    }

    /// Registers a worker; its id.
    pub fn add_worker(&mut self, name: &str, host: &str, slots: u32) -> u64 {
        self.next_worker += 1;
        let id = self.next_worker;
        self.workers.insert(
            id,
            WorkerInfo {
                name: name.into(),
                host: host.into(),
                slots,
                held: HashSet::new(),
            },
        );
        id
    }

    /// A known worker.
    pub fn worker(&self, id: u64) -> Option<&WorkerInfo> {
        self.workers.get(&id)
    }

    /// Workers connected now.
    pub fn workers(&self) -> usize {
        self.workers.len()
    }

    /// Slots of the workers connected now (a service shares workers by them).
    pub fn slots(&self) -> u64 {
        self.workers.values().map(|w| u64::from(w.slots)).sum()
    }

    /// Whether an id could be this run's (ids of an earlier run have another epoch).
    pub fn is_this_run(&self, id: u64) -> bool {
        id & !0xffff_ffff == self.epoch
    }

    /// Up to `max` ready jobs for `worker`, leased until `now + lease`.
    pub fn claim(&mut self, worker: u64, max: usize, now: Instant) -> Vec<Assignment> {
        let mut out = Vec::new();
        if !self.workers.contains_key(&worker) {
            return out;
        }
        self.promote(now);
        while out.len() < max {
            let Some(i) = self.ready.pop_front() else {
                break;
            };
            if self.state[i] != State::Ready {
                continue;
            }
            self.next_attempt += 1;
            let attempt = self.next_attempt;
            self.tries[i] += 1;
            self.state[i] = State::Leased {
                attempt,
                worker,
                deadline: now + self.policy.lease,
            };
            self.attempts.insert(attempt, i);
            self.leased.insert(attempt, i);
            if let Some(w) = self.workers.get_mut(&worker) {
                w.held.insert(attempt);
            }
            out.push(Assignment {
                attempt,
                try_number: self.tries[i],
                job: self.jobs[i].clone(),
                inputs: Vec::new(),
            });
        }
        out
    }

    /// Extends `worker`'s leases; the attempts it no longer holds.
    pub fn renew(&mut self, worker: u64, attempts: &[u64], now: Instant) -> Vec<u64> {
        let mut lost = Vec::new();
        for &a in attempts {
            match self.attempts.get(&a).map(|&i| (i, &mut self.state[i])) {
                Some((
                    _,
                    State::Leased {
                        worker: w,
                        deadline,
                        ..
                    },
                )) if *w == worker => *deadline = now + self.policy.lease,
                Some((_, State::Committing { .. })) => {}
                _ => lost.push(a),
            }
        }
        lost
    }

    /// Takes attempt `attempt`'s result for commit: the job's index, or why not.
    pub fn accept(&mut self, attempt: u64) -> Result<usize, Dropped> {
        let Some(&i) = self.attempts.get(&attempt) else {
            return Err(
                "an attempt this coordinator did not hand out (it restarted since?)".into(),
            );
        };
        match self.state[i] {
            State::Leased {
                attempt: a, worker, ..
            } if a == attempt => {
                self.state[i] = State::Committing { attempt };
                self.leased.remove(&attempt);
                if let Some(w) = self.workers.get_mut(&worker) {
                    w.held.remove(&attempt);
                }
                Ok(i)
            }
            State::Done | State::Committing { .. } => {
                Err("a duplicate: the job is already done".into())
            }
            _ => Err("late: the lease expired and the job went back to the queue".into()),
        }
    }

    /// The job's output is durable.
    pub fn committed(&mut self, i: usize) {
        if matches!(self.state[i], State::Done | State::Failed) {
            return;
        }
        self.state[i] = State::Done;
        self.open -= 1;
        for k in std::mem::take(&mut self.dependents[i]) {
            self.waiting_on[k] -= 1;
            if self.waiting_on[k] == 0 && self.state[k] == State::Blocked {
                self.state[k] = State::Ready;
                self.ready.push_back(k);
            }
        }
    }

    /// Attempt `attempt` failed with `error` (or its output did not check out).
    /// Returns the jobs that failed for good: this one if that was its last
    /// try, and the jobs waiting on it.
    pub fn fail(&mut self, attempt: u64, error: &str, now: Instant) -> Vec<JobFailure> {
        let Some(&i) = self.attempts.get(&attempt) else {
            return Vec::new();
        };
        let current = match self.state[i] {
            State::Leased {
                attempt: a, worker, ..
            } if a == attempt => {
                self.leased.remove(&attempt);
                if let Some(w) = self.workers.get_mut(&worker) {
                    w.held.remove(&attempt);
                }
                true
            }
            State::Committing { attempt: a } => a == attempt,
            _ => false,
        };
        if current {
            self.retry_or_fail(i, error, now)
        } else {
            Vec::new()
        }
    }

    fn retry_or_fail(&mut self, i: usize, error: &str, now: Instant) -> Vec<JobFailure> {
        self.last_error[i] = Some(error.to_string());
        if self.tries[i] >= self.policy.max_attempts {
            self.state[i] = State::Failed;
            self.open -= 1;
            let mut failed = vec![JobFailure {
                job: i,
                tries: self.tries[i],
                error: error.to_string(),
            }];
            // Jobs that read its output cannot run either.
            let mut stack = std::mem::take(&mut self.dependents[i]);
            while let Some(k) = stack.pop() {
                if self.state[k] == State::Blocked {
                    self.state[k] = State::Failed;
                    self.open -= 1;
                    failed.push(JobFailure {
                        job: k,
                        tries: 0,
                        error: format!("not run: its input job {} failed", self.jobs[i].id),
                    });
                    stack.extend(std::mem::take(&mut self.dependents[k]));
                }
            }
            return failed;
        }
        let backoff = self.policy.backoff * 2u32.saturating_pow(self.tries[i].saturating_sub(1));
        self.state[i] = State::Delayed(now + backoff);
        self.delayed.push(Reverse((now + backoff, i)));
        Vec::new()
    }

    /// Hands unstarted attempts back: no try is counted.
    pub fn release(&mut self, worker: u64, attempts: &[u64]) {
        for &a in attempts {
            if let Some(&i) = self.attempts.get(&a)
                && matches!(self.state[i], State::Leased { attempt, worker: w, .. } if attempt == a && w == worker)
            {
                self.tries[i] -= 1;
                self.state[i] = State::Ready;
                self.leased.remove(&a);
                self.ready.push_front(i);
            }
        }
        if let Some(w) = self.workers.get_mut(&worker) {
            for a in attempts {
                w.held.remove(a);
            }
        }
    }

    /// The worker is gone (its liveliness token vanished, or it said goodbye):
    /// every attempt it held fails. Returns the jobs that failed for good.
    pub fn remove_worker(&mut self, worker: u64, why: &str, now: Instant) -> Vec<JobFailure> {
        let Some(info) = self.workers.remove(&worker) else {
            return Vec::new();
        };
        let mut failed = Vec::new();
        let mut held: Vec<u64> = info.held.into_iter().collect();
        held.sort_unstable();
        for a in held {
            if let Some(&i) = self.attempts.get(&a)
                && matches!(self.state[i], State::Leased { attempt, .. } if attempt == a)
            {
                self.leased.remove(&a);
                let error = format!("worker {} ({}) {why}", info.name, info.host);
                failed.extend(self.retry_or_fail(i, &error, now));
            }
        }
        failed
    }

    /// Fails attempts whose lease ran out; the jobs that failed for good.
    pub fn expire(&mut self, now: Instant) -> Vec<JobFailure> {
        let mut expired = Vec::new();
        for (&a, &i) in &self.leased {
            if let State::Leased {
                attempt,
                worker,
                deadline,
            } = self.state[i]
                && attempt == a
                && deadline <= now
            {
                expired.push((i, attempt, worker));
            }
        }
        expired.sort_unstable();
        let mut failed = Vec::new();
        for (i, attempt, worker) in expired {
            self.leased.remove(&attempt);
            let name = self
                .workers
                .get_mut(&worker)
                .map(|w| {
                    w.held.remove(&attempt);
                    w.name.clone()
                })
                .unwrap_or_else(|| format!("{worker}"));
            tracing::warn!(job = %self.jobs[i].id, worker = %name, "lease expired; the job goes back to the queue");
            let error = format!("the lease expired on worker {name}");
            failed.extend(self.retry_or_fail(i, &error, now));
        }
        self.promote(now);
        failed
    }

    /// Delayed jobs whose backoff is over become ready.
    fn promote(&mut self, now: Instant) {
        while let Some(Reverse((at, i))) = self.delayed.peek().copied() {
            if at > now {
                break;
            }
            self.delayed.pop();
            if self.state[i] == State::Delayed(at) {
                self.state[i] = State::Ready;
                self.ready.push_back(i);
            }
        }
    }

    /// Whether some job is ready now (after promoting due ones).
    pub fn has_ready(&mut self, now: Instant) -> bool {
        self.promote(now);
        !self.ready.is_empty()
    }

    /// The worker holding job `i` now, if any (for logs).
    pub fn holder(&self, i: usize) -> Option<&WorkerInfo> {
        match self.state[i] {
            State::Leased { worker, .. } => self.workers.get(&worker),
            _ => None,
        }
    }

    /// The job an attempt belongs to.
    pub fn job_of(&self, attempt: u64) -> Option<usize> {
        self.attempts.get(&attempt).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_common::jobs::JobKind;

    fn jobs() -> Vec<Job> {
        let stage1 = Job::new(
            "b",
            JobKind::StateConfigs { seed: 0 },
            vec![],
            "s".into(),
            "",
        );
        let demos = |first| {
            Job::new(
                "b",
                JobKind::Demos {
                    seed: 0,
                    first,
                    count: 1,
                    file_index: first,
                    first_episode: u64::from(first),
                },
                vec![stage1.id.clone()],
                format!("d{first}"),
                "",
            )
        };
        vec![stage1.clone(), demos(0), demos(1)]
    }

    fn policy() -> Policy {
        Policy {
            lease: Duration::from_secs(10),
            max_attempts: 3,
            backoff: Duration::from_millis(100),
        }
    }

    #[test]
    fn stage_two_waits_for_its_seed_then_runs() {
        let now = Instant::now();
        let mut d = Dispatcher::new(jobs(), &[false; 3], policy(), 1);
        let w = d.add_worker("w", "h", 4);
        let first = d.claim(w, 4, now);
        assert_eq!(first.len(), 1, "only stage 1 is ready");
        let i = d.accept(first[0].attempt).expect("current");
        d.committed(i);
        assert_eq!(d.claim(w, 4, now).len(), 2);
        assert!(!d.finished());
    }

    #[test]
    fn late_and_duplicate_results_are_dropped() {
        let now = Instant::now();
        let mut d = Dispatcher::new(jobs(), &[false; 3], policy(), 1);
        let (a, b) = (d.add_worker("a", "h", 1), d.add_worker("b", "h", 1));
        let first = d.claim(a, 1, now)[0].attempt;
        // a stops past its lease: the job goes to b after the backoff.
        assert!(d.expire(now + Duration::from_secs(11)).is_empty());
        let later = now + Duration::from_secs(12);
        let second = d.claim(b, 1, later);
        assert_eq!(second[0].try_number, 2);
        assert!(d.accept(first).expect_err("late").starts_with("late"));
        let i = d.accept(second[0].attempt).expect("current");
        d.committed(i);
        assert!(
            d.accept(second[0].attempt)
                .expect_err("dup")
                .contains("duplicate")
        );
        assert_eq!(d.renew(a, &[first], later), vec![first]);
    }

    #[test]
    fn a_job_fails_after_its_last_attempt_and_releases_do_not_count() {
        let mut now = Instant::now();
        let mut d = Dispatcher::new(jobs()[..1].to_vec(), &[false], policy(), 1);
        let w = d.add_worker("w", "h", 1);
        let a = d.claim(w, 1, now)[0].attempt;
        d.release(w, &[a]);
        let mut failure: Option<JobFailure> = None;
        for k in 0..3 {
            now += Duration::from_secs(1);
            let given = d.claim(w, 1, now);
            assert_eq!(given[0].try_number, k + 1, "a release is not a try");
            failure = d.fail(given[0].attempt, "boom", now).pop();
        }
        let f = failure.expect("failed for good");
        assert_eq!((f.tries, f.error.as_str()), (3, "boom"));
        assert!(d.finished());
    }

    #[test]
    fn a_failed_stage_one_fails_its_seeds_demos() {
        let mut now = Instant::now();
        let mut d = Dispatcher::new(jobs(), &[false; 3], policy(), 1);
        let w = d.add_worker("w", "h", 1);
        let mut failed = Vec::new();
        for _ in 0..3 {
            now += Duration::from_secs(1);
            let a = d.claim(w, 1, now)[0].attempt;
            failed = d.fail(a, "boom", now);
        }
        assert_eq!(failed.len(), 3);
        assert!(failed[1].error.starts_with("not run: its input job"));
        assert!(d.finished(), "nothing waits for ever");
    }

    #[test]
    fn a_dead_worker_gives_its_jobs_back_and_old_ids_are_foreign() {
        let now = Instant::now();
        let mut d = Dispatcher::new(jobs(), &[true, false, false], policy(), 7);
        let w = d.add_worker("w", "h", 2);
        assert!(d.is_this_run(w));
        assert!(!d.is_this_run((6u64 << 32) | 1));
        let held = d.claim(w, 2, now);
        assert_eq!(held.len(), 2);
        assert!(d.remove_worker(w, "died", now).is_empty());
        let v = d.add_worker("v", "h", 2);
        assert!(d.claim(v, 2, now + Duration::from_secs(1)).len() == 2);
        assert!(d.accept(held[0].attempt).is_err());
    }

    /// Two seeds: a stage-1 job and a demo job each.
    fn two_seeds() -> Vec<Job> {
        let mut out = Vec::new();
        for seed in [0, 1] {
            let stage1 = Job::new(
                "b",
                JobKind::StateConfigs { seed },
                vec![],
                format!("s{seed}"),
                "",
            );
            let demos = Job::new(
                "b",
                JobKind::Demos {
                    seed,
                    first: 0,
                    count: 1,
                    file_index: seed as u32,
                    first_episode: seed,
                },
                vec![stage1.id.clone()],
                format!("d{seed}"),
                "",
            );
            out.extend([stage1, demos]);
        }
        out
    }

    #[test]
    fn a_seeds_demos_start_while_another_seed_walks() {
        let now = Instant::now();
        let mut d = Dispatcher::new(two_seeds(), &[false; 4], policy(), 1);
        let w = d.add_worker("w", "h", 1);
        let (first, second) = (d.claim(w, 1, now), d.claim(w, 1, now));
        assert_eq!(first[0].job.output, "s0");
        assert_eq!(second[0].job.output, "s1");
        let i = d.accept(first[0].attempt).expect("current");
        d.committed(i);
        // Seed 1 still walks; seed 0's demos are ready already.
        let next = d.claim(w, 4, now);
        assert_eq!(next.len(), 1);
        assert_eq!(next[0].job.output, "d0");
    }

    #[test]
    fn a_failed_try_waits_out_a_doubling_backoff() {
        let now = Instant::now();
        let mut d = Dispatcher::new(jobs()[..1].to_vec(), &[false], policy(), 1);
        let w = d.add_worker("w", "h", 1);
        let a = d.claim(w, 1, now)[0].attempt;
        d.fail(a, "boom", now);
        let ms = Duration::from_millis;
        assert!(
            d.claim(w, 1, now + ms(99)).is_empty(),
            "100 ms after the first"
        );
        let b = d.claim(w, 1, now + ms(100));
        assert_eq!(b[0].try_number, 2);
        let then = now + ms(100);
        d.fail(b[0].attempt, "boom", then);
        assert!(
            d.claim(w, 1, then + ms(199)).is_empty(),
            "200 ms after the second"
        );
        assert_eq!(d.claim(w, 1, then + ms(200))[0].try_number, 3);
    }

    #[test]
    fn renewals_keep_a_long_job_past_its_first_lease() {
        let now = Instant::now();
        let mut d = Dispatcher::new(jobs()[..1].to_vec(), &[false], policy(), 1);
        let w = d.add_worker("w", "h", 1);
        let a = d.claim(w, 1, now)[0].attempt;
        // Renewed every few seconds, it outlives its 10 s lease many times over.
        let mut at = now;
        for _ in 0..10 {
            at += Duration::from_secs(4);
            assert!(d.renew(w, &[a], at).is_empty(), "still held");
            assert!(d.expire(at).is_empty());
        }
        assert!(d.accept(a).is_ok(), "its result is taken after 40 s");
        // Without renewals the same lease runs out.
        let mut d = Dispatcher::new(jobs()[..1].to_vec(), &[false], policy(), 1);
        let w = d.add_worker("w", "h", 1);
        let a = d.claim(w, 1, now)[0].attempt;
        d.expire(now + Duration::from_secs(11));
        assert!(d.accept(a).is_err());
    }
}
