//! Running an assignment: its inputs fetched (and cached), the job on a
//! blocking thread, faults injected for the fault tests, the result sent on.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_common::jobs::JobKind;
use leap_protocol::build_id::BuildId;
use leap_protocol::codec;
use leap_protocol::keys::{self, Request};
use leap_protocol::messages::{
    Asset, Assignment, Checkpoint, CheckpointReply, Fetch, FetchReply, JobResult,
};
use tokio::sync::mpsc;

use crate::run_job::{Abandoned, JobContext, run_job};

use super::REQUEST_TIMEOUT;
use super::link::request;
use super::work::{Build, CACHED_INPUTS, InputCache};

/// Fetches a job's inputs, then runs it on a blocking thread; `abandon`, once
/// set, stops it before its next demo.
#[allow(clippy::too_many_arguments)]
pub(super) fn start(
    session: zenoh::Session,
    build_id: BuildId,
    me: u64,
    a: Assignment,
    build: Arc<Build>,
    cache: InputCache,
    done: mpsc::UnboundedSender<JobResult>,
    abandon: Arc<AtomicBool>,
) {
    // The job's lines name the worker too: its span's parent is the worker's.
    let worker_span = tracing::Span::current();
    tokio::spawn(async move {
        let attempt = a.attempt;
        let span = tracing::info_span!(parent: &worker_span, "job", job = %a.job.id, output = %a.job.output, try_number = a.try_number);
        span.in_scope(|| tracing::info!("running"));
        let started = Instant::now();
        let outcome = async {
            let mut inputs: HashMap<String, Arc<Vec<u8>>> = HashMap::new();
            for (path, sha) in &a.inputs {
                inputs.insert(
                    path.clone(),
                    fetch(&session, &build_id, me, path, sha, &cache).await?,
                );
            }
            // The latest checkpoint of a train job goes to the coordinator
            // (the newest only, if sending lags the trainer).
            let (checkpoints, latest) = tokio::sync::watch::channel(None);
            send_checkpoints(session.clone(), build_id.clone(), me, attempt, latest);
            let on_checkpoint = move |files| {
                let _ = checkpoints.send(Some(files));
            };
            let run = tokio::task::spawn_blocking(move || {
                let abandoned = || abandon.load(Ordering::Relaxed);
                run_assignment(&build, &a, &inputs, &abandoned, &on_checkpoint)
            });
            run.await.context("the job thread")?
        }
        .await;
        let _e = span.enter();
        match &outcome {
            Ok(_) => tracing::info!("finished in {:.2} s", started.elapsed().as_secs_f64()),
            Err(e) if e.downcast_ref::<Abandoned>().is_some() => tracing::warn!("job {e}"),
            Err(e) => tracing::warn!("job failed: {e:#}"),
        }
        let _ = done.send(JobResult {
            attempt,
            outcome: outcome.map_err(|e| format!("{e:#}")),
        });
    });
}

/// Sends each checkpoint `latest` receives as attempt `attempt`'s, until the
/// job ends (its sender is dropped).
fn send_checkpoints(
    session: zenoh::Session,
    build_id: BuildId,
    me: u64,
    attempt: u64,
    mut latest: tokio::sync::watch::Receiver<Option<Vec<Asset>>>,
) {
    tokio::spawn(async move {
        while latest.changed().await.is_ok() {
            let Some(files) = latest.borrow_and_update().clone() else {
                continue;
            };
            let message = codec::encode(&Checkpoint {
                worker: me,
                attempt,
                files,
            });
            let key = keys::build_key(&build_id, Request::Checkpoint);
            match request::<CheckpointReply>(&session, &key, message, REQUEST_TIMEOUT).await {
                Ok(Some(CheckpointReply::Stored)) => {
                    tracing::debug!("checkpoint kept by the coordinator")
                }
                Ok(Some(CheckpointReply::Refused(why))) => {
                    tracing::warn!("checkpoint not kept by the coordinator: {why}");
                }
                Ok(None) => tracing::warn!("no answer to a checkpoint"),
                Err(e) => tracing::warn!("checkpoint not sent: {e:#}"),
            }
        }
    });
}

pub(super) fn run_assignment(
    build: &Build,
    a: &Assignment,
    inputs: &HashMap<String, Arc<Vec<u8>>>,
    abandoned: &(dyn Fn() -> bool + Sync),
    on_checkpoint: &(dyn Fn(Vec<Asset>) + Sync),
) -> anyhow::Result<leap_protocol::messages::JobOutput> {
    if build
        .faults
        .abort
        .as_deref()
        .is_some_and(|f| a.job.output.contains(f))
    {
        leap_common::note!("LEAP_FAULT_ABORT_JOB: aborting on {}", a.job.output);
        std::process::abort();
    }
    if let JobKind::Noop { .. } = a.job.kind {
        return Ok(leap_protocol::messages::JobOutput::new(
            leap_protocol::messages::JobReport::empty(&a.job.id),
            Vec::new(),
        ));
    }
    // Training jobs go to the trainer; on a simulation worker `run_job` refuses them.
    if let Some(t) = &build.training {
        match a.job.kind {
            JobKind::Train { .. } => {
                return t.trainer.train(
                    &t.welcome,
                    &t.spec,
                    &a.job,
                    inputs,
                    abandoned,
                    on_checkpoint,
                );
            }
            JobKind::Eval { .. } => return t.trainer.eval(&t.welcome, &a.job, inputs, abandoned),
            _ => {}
        }
    }
    let Some(sim) = &build.sim else {
        bail!(
            "this worker cannot simulate: the job file has no [scene], or it is a training worker"
        );
    };
    let slow = build
        .faults
        .slow
        .as_deref()
        .is_some_and(|f| a.job.output.contains(f));
    let on_demo = || {
        if slow {
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    let ctx = JobContext {
        sim,
        spec: &build.spec,
        tasks: &build.tasks,
        on_demo: &on_demo,
        abandoned,
    };
    let get = |path: &str| {
        inputs
            .get(path)
            .cloned()
            .with_context(|| format!("the coordinator did not list {path} as an input"))
    };
    // A panic in one job (physics, a bug) is that job's failure, not the worker's.
    let mut output =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_job(&ctx, &a.job, &get)))
            .unwrap_or_else(|panic| {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a panic".into());
                Err(anyhow::anyhow!("the job panicked: {what}"))
            })?;
    let first_try_of = |fault: &Option<String>| {
        a.try_number == 1 && fault.as_deref().is_some_and(|f| a.job.output.contains(f))
    };
    if first_try_of(&build.faults.corrupt_once)
        && let Some(b) = output.bytes.last_mut()
    {
        *b ^= 0xff;
    }
    if first_try_of(&build.faults.truncate_once) {
        output.bytes.truncate(output.bytes.len() / 2);
    }
    Ok(output)
}

pub(super) async fn fetch(
    session: &zenoh::Session,
    build: &str,
    me: u64,
    path: &str,
    sha: &str,
    cache: &InputCache,
) -> anyhow::Result<Arc<Vec<u8>>> {
    let key = (path.to_string(), sha.to_string());
    if let Some(hit) = cache
        .lock()
        .map_err(|_| anyhow::anyhow!("input cache poisoned"))?
        .get(&key)
    {
        return Ok(hit.clone());
    }
    let message = codec::encode(&Fetch {
        worker: me,
        path: path.to_string(),
    });
    let bytes = match request::<FetchReply>(
        session,
        &keys::build_key(build, Request::Input),
        message,
        REQUEST_TIMEOUT,
    )
    .await?
    {
        Some(FetchReply::Bytes(b)) => b,
        Some(FetchReply::Missing(why)) => bail!("input {path}: {why}"),
        None => bail!("input {path}: no answer"),
    };
    if leap_dataset::shard::sha256_hex(&bytes) != sha {
        bail!("input {path} arrived damaged (SHA-256 differs)");
    }
    let bytes = Arc::new(bytes);
    let mut cache = cache
        .lock()
        .map_err(|_| anyhow::anyhow!("input cache poisoned"))?;
    if cache.len() >= CACHED_INPUTS {
        cache.clear();
    }
    cache.insert(key, bytes.clone());
    Ok(bytes)
}
