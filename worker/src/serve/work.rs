//! One build's work loop: claims sized to the free slots, results batched back,
//! leases renewed, and the end (finished, stopped, forgotten, moved).

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use leap_common::job_file::JobFile;
use leap_protocol::codec;
use leap_protocol::keys::{self, Request};
use leap_protocol::messages::{
    Claim, ClaimReply, Done, DoneReply, JobResult, Leave, LeaveReply, Renew, RenewReply, Welcome,
};
use leap_sim::assets::AssetSource;
use leap_sim::runner::Simulator;
use tokio::sync::mpsc;

use crate::train_job::Trainer;

use super::execute::start;
use super::faults::Faults;
use super::link::request;
use super::{CLAIM_WAIT, DELIVERY_GRACE, Ended, REQUEST_TIMEOUT, SILENCE, ServeOptions};

/// The worker's side of one build.
pub(super) struct Build {
    /// `None` for a job file without a scene (only no-op jobs can run), and on
    /// a training worker.
    pub(super) sim: Option<Simulator>,
    pub(super) spec: leap_common::job_file::DatasetSpec,
    pub(super) tasks: Vec<String>,
    pub(super) faults: Faults,
    /// On a training worker: the trainer, the job file's `[train]` and what
    /// an evaluation needs of the build.
    pub(super) training: Option<Training>,
}

pub(super) struct Training {
    pub(super) trainer: Trainer,
    pub(super) spec: leap_common::training::TrainSpec,
    pub(super) welcome: Welcome,
}

/// Fetched inputs by (path, SHA-256); a few seeds' stage-1 files at a time.
pub(super) type InputCache = Arc<Mutex<HashMap<(String, String), Arc<Vec<u8>>>>>;
pub(super) const CACHED_INPUTS: usize = 16;

pub(super) async fn work(
    session: &zenoh::Session,
    options: &ServeOptions,
    welcome: Welcome,
    stop: &mut tokio::sync::watch::Receiver<u32>,
) -> anyhow::Result<Ended> {
    let build_id = welcome.build.clone();
    let me = welcome.worker;
    let job = JobFile::parse(Path::new(&welcome.job_name), &welcome.job_text, &[])
        .context("the job file the coordinator sent")?;
    let assets = AssetSource::Memory(
        welcome
            .assets
            .iter()
            .map(|a| (a.path.clone(), a.bytes.clone()))
            .collect(),
    );
    let training = match &options.trainer {
        Some(trainer) => Some(Training {
            trainer: trainer.clone(),
            spec: job.spec.train.clone().unwrap_or_default(),
            welcome: welcome.clone(),
        }),
        None => None,
    };
    let build = tokio::task::spawn_blocking(move || -> anyhow::Result<Build> {
        // A job file without a scene (the dispatch benchmark's) runs no-op jobs
        // only; a training worker simulates only through the trainer.
        let dry_run = job.spec.dataset.mode == leap_common::job_file::DatasetMode::DryRun;
        let sim = match job.spec.scene {
            Some(_) if training.is_none() && !dry_run => {
                Some(Simulator::with_assets(&job, &assets)?)
            }
            _ => None,
        };
        let tasks = sim
            .as_ref()
            .map_or_else(Vec::new, |s| leap_dataset::lerobot::tasks(&s.machine));
        Ok(Build {
            spec: job.spec.dataset.clone(),
            sim,
            tasks,
            faults: Faults::from_env(),
            training,
        })
    })
    .await??;
    let build = Arc::new(build);
    let _token = session
        .liveliness()
        .declare_token(keys::worker_token(&build_id, me))
        .await
        .map_err(|e| anyhow::anyhow!("cannot declare the liveliness token: {e}"))?;
    let lease = Duration::from_millis(welcome.lease_ms.max(300));
    let mut renew_tick = tokio::time::interval(lease / 3);
    renew_tick.tick().await;
    let cache: InputCache = Arc::default();
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<JobResult>();
    // Held attempts, each with the flag that stops it when nobody wants it.
    let mut running: HashMap<u64, Arc<AtomicBool>> = HashMap::new();
    let abandon_all = |running: &HashMap<u64, Arc<AtomicBool>>| {
        running
            .values()
            .for_each(|f| f.store(true, Ordering::Relaxed));
    };
    let mut outbox: Vec<JobResult> = Vec::new();
    let mut claim: Option<tokio::task::JoinHandle<anyhow::Result<Option<ClaimReply>>>> = None;
    let mut ending = (*stop.borrow() > 0).then_some(Ended::Stopped);
    // Claims nobody answers: the build's coordinator is gone (or dropped the
    // build). After a while, say hello again instead of asking for ever.
    let mut silent_since: Option<Instant> = None;
    let mut give_up_at: Option<Instant> = None;
    loop {
        // Ask for work while slots are free; one claim at a time, as a long poll.
        let free = options.slots.saturating_sub(running.len());
        if claim.is_none() && free > 0 && ending.is_none() {
            let message = codec::encode(&Claim {
                worker: me,
                max: free as u32,
                wait_ms: CLAIM_WAIT.as_millis() as u64,
            });
            let (session, key) = (session.clone(), keys::build_key(&build_id, Request::Claim));
            claim = Some(tokio::spawn(async move {
                request::<ClaimReply>(&session, &key, message, CLAIM_WAIT + REQUEST_TIMEOUT).await
            }));
        }
        if !outbox.is_empty() {
            send_results(session, &build_id, me, &mut outbox).await;
            if give_up_at.is_some_and(|t| Instant::now() > t) && !outbox.is_empty() {
                tracing::warn!(
                    "cannot deliver {} results; their jobs will run again elsewhere",
                    outbox.len()
                );
                outbox.clear();
            }
        }
        if running.is_empty()
            && outbox.is_empty()
            && claim.is_none()
            && let Some(why) = ending
        {
            return Ok(why);
        }
        tokio::select! {
            reply = async {
                match claim.as_mut() {
                    Some(c) => c.await,
                    None => std::future::pending().await,
                }
            }, if claim.is_some() => {
                claim = None;
                match reply.context("the claim task")? {
                    Ok(Some(ClaimReply::Jobs(assignments))) => {
                        silent_since = None;
                        for a in assignments {
                            let abandon = Arc::new(AtomicBool::new(false));
                            running.insert(a.attempt, abandon.clone());
                            start(session.clone(), build_id.clone(), me, a, build.clone(), cache.clone(), done_tx.clone(), abandon);
                        }
                    }
                    Ok(Some(ClaimReply::Nothing)) => silent_since = None,
                    Ok(None) => {
                        let since = *silent_since.get_or_insert_with(Instant::now);
                        if since.elapsed() > SILENCE {
                            tracing::warn!("no answer to claims or renewals for {SILENCE:.0?}; saying hello again");
                            ending = ending.max(Some(Ended::Forgotten));
                            // Results nobody takes are dropped after a grace; their jobs run elsewhere.
                            give_up_at.get_or_insert(Instant::now() + DELIVERY_GRACE);
                        } else {
                            tokio::time::sleep(Duration::from_millis(200)).await;
                        }
                    }
                    // The build is over (finished or cancelled): what still
                    // runs is nobody's any more.
                    Ok(Some(ClaimReply::Finished)) => {
                        abandon_all(&running);
                        ending = ending.max(Some(Ended::Finished));
                    }
                    Ok(Some(ClaimReply::Unknown)) => {
                        abandon_all(&running);
                        ending = ending.max(Some(Ended::Forgotten));
                    }
                    Ok(Some(ClaimReply::Moved)) => ending = ending.max(Some(Ended::Moved)),
                    Err(e) => {
                        tracing::warn!("claim failed: {e:#}");
                        tokio::time::sleep(Duration::from_millis(200)).await;
                    }
                }
            }
            Some(result) = done_rx.recv() => {
                // An abandoned attempt's result (stopped or not) has no taker.
                let mut keep = |r: JobResult| {
                    if running.remove(&r.attempt).is_some_and(|f| !f.load(Ordering::Relaxed)) {
                        outbox.push(r);
                    }
                };
                keep(result);
                // Batch what else finished meanwhile into the same message.
                while let Ok(more) = done_rx.try_recv() {
                    keep(more);
                }
            }
            _ = renew_tick.tick(), if !running.is_empty() => {
                let message = codec::encode(&Renew { worker: me, attempts: running.keys().copied().collect() });
                match request::<RenewReply>(session, &keys::build_key(&build_id, Request::Renew), message, REQUEST_TIMEOUT).await {
                    Ok(Some(r)) => {
                        // An answered renewal is the coordinator alive, however
                        // slow its claims: silence counts from the last answer.
                        silent_since = None;
                        // Unknown: the build is over (cancelled, finished) or its
                        // coordinator restarted; either way no one takes these results.
                        if !r.known {
                            abandon_all(&running);
                            ending = ending.max(Some(Ended::Forgotten));
                        }
                        for lost in r.lost {
                            tracing::warn!(attempt = lost, "lease lost: the job went to another worker; stopping it");
                            if let Some(f) = running.get(&lost) {
                                f.store(true, Ordering::Relaxed);
                            }
                        }
                    }
                    Ok(None) => tracing::warn!("no answer to a lease renewal"),
                    Err(e) => tracing::warn!("lease renewal failed: {e:#}"),
                }
            }
            // Results that found no taker: try again a little later.
            _ = tokio::time::sleep(Duration::from_millis(500)), if !outbox.is_empty() => {}
            Ok(()) = stop.changed() => {
                ending = ending.max(Some(Ended::Stopped));
                give_up_at.get_or_insert(Instant::now() + DELIVERY_GRACE);
                // Training runs for long and resumes from its checkpoint: a
                // training worker hands its job back at the first signal.
                let handing_back = *stop.borrow() >= 2 || options.trainer.is_some();
                // The coordinator logs a leaving worker as leaving (an
                // `scancel`), not as one whose token vanished.
                let leave = codec::encode(&Leave {
                    worker: me,
                    holding: running.len() as u32,
                    handing_back,
                });
                let key = keys::build_key(&build_id, Request::Leave);
                // Briefly: a coordinator of an older leap answers nothing.
                let _ = request::<LeaveReply>(session, &key, leave, Duration::from_secs(2)).await;
                if handing_back {
                    let attempts: Vec<u64> = running.keys().copied().collect();
                    tracing::warn!("handing back {} jobs and leaving", attempts.len());
                    let message = codec::encode(&Renew { worker: me, attempts });
                    let key = keys::build_key(&build_id, Request::Release);
                    let _ = request::<RenewReply>(session, &key, message, REQUEST_TIMEOUT).await;
                    return Ok(Ended::Stopped);
                }
            }
        }
    }
}

/// Sends finished results in one message; keeps them for a retry if no answer came.
pub(super) async fn send_results(
    session: &zenoh::Session,
    build: &str,
    me: u64,
    outbox: &mut Vec<JobResult>,
) {
    let message = codec::encode(&Done {
        worker: me,
        results: std::mem::take(outbox),
    });
    match request::<DoneReply>(
        session,
        &keys::build_key(build, Request::Done),
        message.clone(),
        REQUEST_TIMEOUT,
    )
    .await
    {
        Ok(Some(reply)) => {
            for (attempt, why) in reply.dropped {
                tracing::warn!(attempt, "result dropped by the coordinator: {why}");
            }
        }
        Ok(None) | Err(_) => {
            tracing::warn!("no answer to a result; sending it again");
            if let Ok(done) = codec::decode::<Done>(&message) {
                *outbox = done.results;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
}
