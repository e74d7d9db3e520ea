//! The rules of the workers' requests that need no network: each takes the
//! decoded message and the build's state and returns the reply, so it is
//! tested without Zenoh. The hub's transport (`server`) decodes a query,
//! calls one of these and sends the reply back.

use std::collections::HashSet;
use std::path::Path;
use std::time::{Duration, Instant};

use leap_common::jobs::{Job, JobKind};
use leap_protocol::messages::{
    Assignment, Checkpoint, Claim, ClaimReply, Done, DoneReply, Fetch, FetchReply, Hello,
    JobOutput, Renew, RenewReply, capability,
};

use crate::hub::dispatch::{Dispatcher, JobFailure};

/// A build a worker saying hello might join.
#[derive(Clone, Debug)]
pub struct Candidate<'a> {
    /// Its id.
    pub id: &'a str,
    /// Its place in submission order.
    pub seq: u64,
    /// Finished or cancelled: it takes no one.
    pub over: bool,
    /// The capability its jobs need (`capability::*`).
    pub needs: &'a str,
    /// Whether it has jobs ready now.
    pub ready: bool,
    /// The slots of its workers.
    pub slots: u64,
    /// Its share of the workers against other builds.
    pub priority: u32,
}

/// Where a `hello` goes.
#[derive(Debug, PartialEq)]
pub enum HelloRoute {
    /// Welcome it into this build.
    Join(String),
    /// Refuse it, saying why (the worker stops and prints it).
    Refuse(String),
    /// No answer: nothing it can serve yet (a patient worker asks again).
    Wait,
}

/// `hello`: a worker of another leap version is refused (job ids hash the
/// output version: another leap could write other bytes under the same id);
/// otherwise it joins, among the builds it can serve (the one it is pinned
/// to, with the capability it needs), the one with jobs ready first, then the
/// fewest slots per priority, then the oldest. A simulation worker meeting a
/// camera build it cannot render, or a pinned worker meeting other builds, is
/// refused with why; a training step waits for a training worker in silence.
pub fn route(hello: &Hello, candidates: &[Candidate<'_>]) -> HelloRoute {
    if hello.leap_version != leap_protocol::LEAP_VERSION {
        return HelloRoute::Refuse(format!(
            "the worker runs leap {}, this coordinator {}: outputs must come from the same version; install the same leap on both",
            hello.leap_version,
            leap_protocol::LEAP_VERSION
        ));
    }
    let can = |c: &str| hello.capabilities.iter().any(|h| h == c);
    let mut reasons = Vec::new();
    let mut best: Option<(f64, u64, &str)> = None;
    for b in candidates.iter().filter(|b| !b.over) {
        if let Some(pin) = &hello.build
            && pin != b.id
        {
            reasons.push(format!(
                "the worker serves build {pin}, this coordinator runs build {}",
                b.id
            ));
            continue;
        }
        if !can(b.needs) {
            if b.needs == capability::CAMERAS && can(capability::SIM) {
                reasons.push(format!(
                    "build {} records camera views; the worker cannot render them",
                    b.id
                ));
            }
            continue;
        }
        let score = if b.ready { 0.0 } else { 1e9 } + share(b.slots, b.priority);
        if best
            .as_ref()
            .is_none_or(|(s, seq, _)| (score, b.seq) < (*s, *seq))
        {
            best = Some((score, b.seq, b.id));
        }
    }
    match best {
        Some((_, _, id)) => HelloRoute::Join(id.to_string()),
        None if reasons.is_empty() => HelloRoute::Wait,
        None => HelloRoute::Refuse(reasons.join("; ")),
    }
}

/// A build's share of the workers: its slots per unit of priority.
pub fn share(slots: u64, priority: u32) -> f64 {
    slots as f64 / f64::from(priority.max(1))
}

/// The longest a claim is held open, whatever it asks.
pub const MAX_CLAIM_WAIT: Duration = Duration::from_secs(5);

/// What to do with a `claim` when it arrives.
#[derive(Debug, PartialEq)]
pub enum ClaimNow {
    /// Answer at once.
    Reply(ClaimReply),
    /// Hold it (a long poll) until jobs are ready or `until`, for up to `max` jobs.
    Hold {
        /// Jobs it may get.
        max: usize,
        /// When it is answered `Nothing` at the latest.
        until: Instant,
    },
}

/// `claim`, on arrival: a worker the build does not know hears `Unknown`
/// (it says hello again); a build that is over (`over`: finished, cancelled
/// or stopped) answers what it says; otherwise the claim is held, for at most
/// [`MAX_CLAIM_WAIT`] and 1 to 1024 jobs whatever it asks.
pub fn claim(
    dispatcher: &Dispatcher,
    claim: &Claim,
    over: Option<ClaimReply>,
    now: Instant,
) -> ClaimNow {
    if dispatcher.worker(claim.worker).is_none() {
        return ClaimNow::Reply(ClaimReply::Unknown);
    }
    if let Some(over) = over {
        return ClaimNow::Reply(over);
    }
    ClaimNow::Hold {
        max: claim.max.clamp(1, 1024) as usize,
        until: now + Duration::from_millis(claim.wait_ms).min(MAX_CLAIM_WAIT),
    }
}

/// A held claim of `worker`: its jobs once some are ready (each with its
/// inputs' paths and SHA-256s from `inputs`), `Nothing` once its wait is over
/// or its worker is gone, else `None`: keep holding it.
pub fn serve_held(
    dispatcher: &mut Dispatcher,
    (worker, max, until): (u64, usize, Instant),
    now: Instant,
    inputs: impl Fn(&Assignment) -> Vec<(String, String)>,
) -> Option<ClaimReply> {
    let jobs = if dispatcher.has_ready(now) {
        dispatcher.claim(worker, max, now)
    } else {
        Vec::new()
    };
    if !jobs.is_empty() {
        let jobs = jobs
            .into_iter()
            .map(|mut a| {
                a.inputs = inputs(&a);
                a
            })
            .collect();
        return Some(ClaimReply::Jobs(jobs));
    }
    (until <= now || dispatcher.worker(worker).is_none()).then_some(ClaimReply::Nothing)
}

/// What a `done` message decided: the reply, and what the build must do.
#[derive(Debug)]
pub struct DoneOutcome {
    /// The worker's answer: which results were taken, which dropped and why.
    pub reply: DoneReply,
    /// Accepted results to check and commit: (job index, attempt, output).
    pub to_commit: Vec<(usize, u64, JobOutput)>,
    /// (worker, demos) of each accepted result, for the roster.
    pub credited: Vec<(u64, u64)>,
    /// Errors the worker reported: (job index, error), for the logs.
    pub errors: Vec<(usize, String)>,
    /// Jobs that failed for good with them (out of tries).
    pub failed: Vec<JobFailure>,
}

/// `done`: a worker's finished attempts. A result of the attempt the
/// dispatcher holds current is taken for commit (`units[i]`: job `i`'s demos);
/// a late, duplicate or unknown one is dropped, with why; a reported error
/// counts as a failed try (the job runs again, or fails for good).
pub fn done(dispatcher: &mut Dispatcher, units: &[u64], done: Done, now: Instant) -> DoneOutcome {
    let mut outcome = DoneOutcome {
        reply: DoneReply {
            accepted: Vec::new(),
            dropped: Vec::new(),
        },
        to_commit: Vec::new(),
        credited: Vec::new(),
        errors: Vec::new(),
        failed: Vec::new(),
    };
    for r in done.results {
        match r.outcome {
            Ok(output) => match dispatcher.accept(r.attempt) {
                Ok(index) => {
                    outcome.reply.accepted.push(r.attempt);
                    outcome.credited.push((done.worker, units[index]));
                    outcome.to_commit.push((index, r.attempt, output));
                }
                Err(why) => outcome.reply.dropped.push((r.attempt, why)),
            },
            Err(error) => {
                if let Some(i) = dispatcher.job_of(r.attempt) {
                    outcome.errors.push((i, error.clone()));
                }
                outcome
                    .failed
                    .extend(dispatcher.fail(r.attempt, &error, now));
            }
        }
    }
    outcome
}

/// The job of each dropped result, for the logs (`jobs` by index).
pub fn dropped_jobs<'a>(
    dispatcher: &Dispatcher,
    jobs: &'a [Job],
    reply: &'a DoneReply,
) -> impl Iterator<Item = (&'a Job, &'a str)> {
    reply.dropped.iter().filter_map(move |(attempt, why)| {
        dispatcher
            .job_of(*attempt)
            .map(|i| (&jobs[i], why.as_str()))
    })
}

/// `renew`: extends the leases of the attempts a worker still holds and names
/// the ones it lost (they went to another worker). `release` (a worker
/// stopping): hands them back unfinished, which costs them no try. Either way
/// the reply says whether the worker is known at all (a restarted coordinator
/// does not know it, and it says hello again).
pub fn renew(
    dispatcher: &mut Dispatcher,
    renew: &Renew,
    release: bool,
    now: Instant,
) -> RenewReply {
    let known = dispatcher.worker(renew.worker).is_some();
    let lost = if release {
        dispatcher.release(renew.worker, &renew.attempts);
        Vec::new()
    } else {
        dispatcher.renew(renew.worker, &renew.attempts, now)
    };
    RenewReply { lost, known }
}

/// `checkpoint`: the job whose checkpoint a worker sends, if the worker holds
/// that attempt now and it is a train job's; else why not.
pub fn checkpoint_job(dispatcher: &Dispatcher, checkpoint: &Checkpoint) -> Result<usize, String> {
    let Some(worker) = dispatcher.worker(checkpoint.worker) else {
        return Err("a worker this coordinator does not know".into());
    };
    if !worker.held.contains(&checkpoint.attempt) {
        return Err("an attempt the worker does not hold (its lease was lost or it ended)".into());
    }
    let Some(i) = dispatcher.job_of(checkpoint.attempt) else {
        return Err("an attempt this coordinator did not hand out".into());
    };
    if !matches!(dispatcher.jobs()[i].kind, JobKind::Train { .. }) {
        return Err("only train jobs have checkpoints".into());
    }
    Ok(i)
}

/// `input`: a committed output of this build (`committed`, paths relative to
/// `dir`), read from the dataset folder; nothing else of the folder is served.
pub fn input(committed: &HashSet<String>, dir: &Path, fetch: &Fetch) -> FetchReply {
    if !committed.contains(&fetch.path) {
        return FetchReply::Missing("not a committed output of this build".into());
    }
    match std::fs::read(dir.join(&fetch.path)) {
        Ok(bytes) => FetchReply::Bytes(bytes),
        Err(e) => FetchReply::Missing(format!("cannot read it: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use leap_common::jobs::{Job, JobKind};
    use leap_protocol::build_id::BuildId;

    use super::*;
    use crate::hub::dispatch::Policy;

    fn dispatcher(jobs: usize) -> Dispatcher {
        let jobs: Vec<Job> = (0..jobs as u64)
            .map(|i| Job::new("b", JobKind::Noop { index: i }, vec![], format!("n{i}"), ""))
            .collect();
        let policy = Policy {
            lease: Duration::from_secs(10),
            max_attempts: 3,
            backoff: Duration::from_millis(100),
        };
        Dispatcher::new(jobs.clone(), &vec![false; jobs.len()], policy, 1)
    }

    #[test]
    fn renewals_keep_leases_and_name_the_lost_ones() {
        let now = Instant::now();
        let mut d = dispatcher(2);
        let (a, b) = (d.add_worker("a", "h", 1), d.add_worker("b", "h", 1));
        let first = d.claim(a, 1, now)[0].attempt;
        // Renewed in time: kept past the first lease.
        let reply = renew(
            &mut d,
            &Renew {
                worker: a,
                attempts: vec![first],
            },
            false,
            now + Duration::from_secs(8),
        );
        assert_eq!(
            reply,
            RenewReply {
                lost: vec![],
                known: true
            }
        );
        assert!(d.expire(now + Duration::from_secs(12)).is_empty());
        assert_eq!(
            d.claim(b, 2, now + Duration::from_secs(12)).len(),
            1,
            "only the other job is free"
        );
        // Not renewed: the job goes to b, and a hears it lost it.
        let late = now + Duration::from_secs(30);
        d.expire(late);
        let taken = d.claim(b, 1, late + Duration::from_secs(1));
        assert_eq!(taken.len(), 1);
        let reply = renew(
            &mut d,
            &Renew {
                worker: a,
                attempts: vec![first],
            },
            false,
            late,
        );
        assert_eq!(reply.lost, vec![first]);
        // A worker the coordinator does not know is told so.
        let stranger = renew(
            &mut d,
            &Renew {
                worker: 99,
                attempts: vec![],
            },
            false,
            late,
        );
        assert!(!stranger.known);
    }

    #[test]
    fn a_release_hands_jobs_back_without_a_try() {
        let now = Instant::now();
        let mut d = dispatcher(1);
        let w = d.add_worker("w", "h", 1);
        let attempt = d.claim(w, 1, now)[0].attempt;
        let reply = renew(
            &mut d,
            &Renew {
                worker: w,
                attempts: vec![attempt],
            },
            true,
            now,
        );
        assert_eq!(
            reply,
            RenewReply {
                lost: vec![],
                known: true
            }
        );
        let again = d.claim(w, 1, now);
        assert_eq!(again.len(), 1, "free again at once");
        assert_eq!(again[0].try_number, 1, "a release is not a try");
    }

    #[test]
    fn a_checkpoint_is_taken_only_from_the_holder_of_a_train_attempt() {
        let now = Instant::now();
        let jobs = vec![
            Job::new(
                "b",
                JobKind::Train { steps: 10 },
                vec![],
                "model".into(),
                "",
            ),
            Job::new("b", JobKind::Noop { index: 1 }, vec![], "n1".into(), ""),
        ];
        let policy = Policy {
            lease: Duration::from_secs(10),
            max_attempts: 3,
            backoff: Duration::from_millis(100),
        };
        let mut d = Dispatcher::new(jobs, &[false, false], policy, 1);
        let (a, b) = (d.add_worker("a", "h", 1), d.add_worker("b", "h", 1));
        let train = d.claim(a, 1, now)[0].attempt;
        let noop = d.claim(b, 1, now)[0].attempt;
        let sent = |d: &Dispatcher, worker, attempt| {
            checkpoint_job(
                d,
                &Checkpoint {
                    worker,
                    attempt,
                    files: vec![],
                },
            )
        };
        assert_eq!(sent(&d, a, train), Ok(0));
        assert!(sent(&d, b, train).unwrap_err().contains("does not hold"));
        assert!(sent(&d, b, noop).unwrap_err().contains("only train jobs"));
        assert!(sent(&d, 99, train).unwrap_err().contains("does not know"));
        // Its lease expired: the attempt is no longer a's to checkpoint.
        d.expire(now + Duration::from_secs(30));
        assert!(sent(&d, a, train).unwrap_err().contains("does not hold"));
    }

    #[test]
    fn only_committed_outputs_are_inputs() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::create_dir_all(dir.path().join("states")).expect("mkdir");
        std::fs::write(dir.path().join("states/seed-0.json"), b"{}").expect("write");
        std::fs::write(dir.path().join("job.toml"), b"secret").expect("write");
        let committed: HashSet<String> = ["states/seed-0.json", "states/seed-1.json"]
            .map(String::from)
            .into();
        let fetch = |path: &str| {
            input(
                &committed,
                dir.path(),
                &Fetch {
                    worker: 1,
                    path: path.into(),
                },
            )
        };
        assert_eq!(
            fetch("states/seed-0.json"),
            FetchReply::Bytes(b"{}".to_vec())
        );
        for other in ["job.toml", "../etc/passwd", "/etc/passwd", "states"] {
            assert_eq!(
                fetch(other),
                FetchReply::Missing("not a committed output of this build".into()),
                "{other}"
            );
        }
        // Committed but gone from the folder: said, not a panic.
        assert!(
            matches!(fetch("states/seed-1.json"), FetchReply::Missing(why) if why.starts_with("cannot read it"))
        );
    }

    #[test]
    fn done_takes_current_results_drops_stale_ones_and_counts_errors() {
        use leap_protocol::messages::{JobReport, JobResult};
        let now = Instant::now();
        let mut d = dispatcher(3);
        let w = d.add_worker("w", "h", 3);
        let given = d.claim(w, 3, now);
        let (a, b, c) = (given[0].attempt, given[1].attempt, given[2].attempt);
        let output = |i: usize| {
            Ok(JobOutput::new(
                JobReport::empty(&given[i].job.id),
                Vec::new(),
            ))
        };
        let units = [10, 20, 30];
        let outcome = done(
            &mut d,
            &units,
            Done {
                worker: w,
                results: vec![
                    JobResult {
                        attempt: a,
                        outcome: output(0),
                    },
                    JobResult {
                        attempt: b,
                        outcome: Err("the simulator panicked".into()),
                    },
                    JobResult {
                        attempt: 999,
                        outcome: output(2),
                    },
                ],
            },
            now,
        );
        assert_eq!(outcome.reply.accepted, vec![a]);
        assert_eq!(outcome.reply.dropped.len(), 1);
        assert_eq!(outcome.reply.dropped[0].0, 999);
        assert_eq!(outcome.credited, vec![(w, 10)]);
        assert_eq!(outcome.to_commit.len(), 1);
        assert_eq!((outcome.to_commit[0].0, outcome.to_commit[0].1), (0, a));
        assert_eq!(
            outcome.errors,
            vec![(1, "the simulator panicked".to_string())]
        );
        assert!(
            outcome.failed.is_empty(),
            "a first error is one try of three"
        );
        // The same result again: a duplicate, dropped, nothing to commit.
        let again = done(
            &mut d,
            &units,
            Done {
                worker: w,
                results: vec![JobResult {
                    attempt: a,
                    outcome: output(0),
                }],
            },
            now,
        );
        assert!(again.reply.accepted.is_empty() && again.to_commit.is_empty());
        assert_eq!(again.reply.dropped.len(), 1);
        // The third job fails on its last try: it fails for good.
        let mut attempt = c;
        let mut last = None;
        for k in 0..3 {
            let t = now + Duration::from_secs(k + 1);
            let outcome = done(
                &mut d,
                &units,
                Done {
                    worker: w,
                    results: vec![JobResult {
                        attempt,
                        outcome: Err("boom".into()),
                    }],
                },
                t,
            );
            last = outcome.failed.into_iter().next();
            if k < 2 {
                let retry = d.claim(w, 3, t + Duration::from_secs(1));
                attempt = retry
                    .iter()
                    .find(|r| r.job.id == given[2].job.id)
                    .expect("retried")
                    .attempt;
            }
        }
        let failure = last.expect("failed for good");
        assert_eq!(
            (failure.job, failure.tries, failure.error.as_str()),
            (2, 3, "boom")
        );
    }

    #[test]
    fn a_claim_is_answered_at_once_or_held_within_bounds() {
        let now = Instant::now();
        let mut d = dispatcher(1);
        let w = d.add_worker("w", "h", 1);
        let ask = |worker, max, wait_ms| Claim {
            worker,
            max,
            wait_ms,
        };
        assert_eq!(
            claim(&d, &ask(99, 1, 0), None, now),
            ClaimNow::Reply(ClaimReply::Unknown)
        );
        assert_eq!(
            claim(&d, &ask(w, 1, 0), Some(ClaimReply::Finished), now),
            ClaimNow::Reply(ClaimReply::Finished)
        );
        assert_eq!(
            claim(&d, &ask(w, 0, 60_000), None, now),
            ClaimNow::Hold {
                max: 1,
                until: now + MAX_CLAIM_WAIT
            }
        );
        assert_eq!(
            claim(&d, &ask(w, 5_000, 200), None, now),
            ClaimNow::Hold {
                max: 1024,
                until: now + Duration::from_millis(200)
            }
        );
    }

    #[test]
    fn a_held_claim_gets_jobs_with_inputs_or_nothing_when_its_wait_is_over() {
        let now = Instant::now();
        let mut d = dispatcher(2);
        let w = d.add_worker("w", "h", 2);
        let inputs = |a: &Assignment| vec![(format!("in/{}", a.job.output), "sha".to_string())];
        let until = now + Duration::from_secs(1);
        let Some(ClaimReply::Jobs(jobs)) = serve_held(&mut d, (w, 5, until), now, inputs) else {
            panic!("two jobs are ready");
        };
        assert_eq!(jobs.len(), 2);
        assert_eq!(
            jobs[0].inputs,
            vec![(format!("in/{}", jobs[0].job.output), "sha".into())]
        );
        // Nothing ready: held while its wait lasts, then Nothing.
        assert_eq!(serve_held(&mut d, (w, 5, until), now, inputs), None);
        assert_eq!(
            serve_held(&mut d, (w, 5, until), until, inputs),
            Some(ClaimReply::Nothing)
        );
        // A worker gone meanwhile hears Nothing at once.
        d.remove_worker(w, "gone", now);
        assert_eq!(
            serve_held(&mut d, (w, 5, until), now, inputs),
            Some(ClaimReply::Nothing)
        );
    }

    fn hello(capabilities: &[&str], build: Option<&str>) -> Hello {
        Hello {
            leap_version: leap_protocol::LEAP_VERSION.into(),
            name: "w".into(),
            host: "h".into(),
            pid: 1,
            slots: 2,
            capabilities: capabilities.iter().map(|c| c.to_string()).collect(),
            build: build.map(BuildId::named),
        }
    }

    fn candidate<'a>(
        id: &'a str,
        seq: u64,
        needs: &'static str,
        ready: bool,
        slots: u64,
    ) -> Candidate<'a> {
        Candidate {
            id,
            seq,
            over: false,
            needs,
            ready,
            slots,
            priority: 1,
        }
    }

    #[test]
    fn a_hello_joins_the_build_that_needs_it_most_or_hears_why_not() {
        use capability::{CAMERAS, SIM, TRAIN};
        let sim = hello(&[SIM], None);
        let join = |id: &str| HelloRoute::Join(id.into());
        // Ready jobs first, then fewest slots per priority, then the oldest.
        let builds = [
            candidate("a", 1, SIM, false, 0),
            candidate("b", 2, SIM, true, 4),
            candidate("c", 3, SIM, true, 2),
            candidate("d", 4, SIM, true, 2),
        ];
        assert_eq!(route(&sim, &builds), join("c"));
        let mut doubled = builds.clone();
        doubled[1].priority = 4; // 4 slots at priority 4: a share of 1
        assert_eq!(route(&sim, &doubled), join("b"));
        let mut over = builds.clone();
        over[2].over = true;
        over[3].over = true;
        assert_eq!(route(&sim, &over), join("b"));
        // Pinned to a build: only that one.
        assert_eq!(route(&hello(&[SIM], Some("a")), &builds), join("a"));
        let HelloRoute::Refuse(why) = route(&hello(&[SIM], Some("z")), &builds[..1]) else {
            panic!("a pinned worker meets another build");
        };
        assert!(why.contains("serves build z"), "{why}");
        // Capabilities: a camera build refuses a worker that cannot render;
        // a training step waits in silence for a training worker.
        let HelloRoute::Refuse(why) = route(&sim, &[candidate("cam", 1, CAMERAS, true, 0)]) else {
            panic!("cannot render");
        };
        assert!(why.contains("camera views"), "{why}");
        assert_eq!(
            route(&sim, &[candidate("t", 1, TRAIN, true, 0)]),
            HelloRoute::Wait
        );
        assert_eq!(route(&hello(&[TRAIN], None), &builds), HelloRoute::Wait);
        assert_eq!(route(&sim, &[]), HelloRoute::Wait);
        // Another leap version: refused whatever the builds.
        let mut old = hello(&[SIM], None);
        old.leap_version = "0.0.1".into();
        let HelloRoute::Refuse(why) = route(&old, &builds) else {
            panic!("another version");
        };
        assert!(why.contains("same version"), "{why}");
    }
}
