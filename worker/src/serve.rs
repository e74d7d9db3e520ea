//! `worker --connect ENDPOINT`: a long-lived worker process on any machine.
//!
//! It says hello, receives the job file and its assets (no shared filesystem),
//! declares a liveliness token, then pulls jobs in batches sized to its free
//! slots, runs each on a blocking thread through [`run_job`], and sends each
//! result back, batched. Leases are renewed while jobs run. On SIGTERM (or
//! SIGINT) it stops claiming, finishes what runs, reports it and exits; on a
//! second one it hands back what it holds (the coordinator re-queues it without
//! counting a try) and exits at once. A training worker (`--train`) hands back
//! at the first: its trainer resumes from the last checkpoint wherever the job
//! runs next on this machine.

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_common::job_file::JobFile;
use leap_common::jobs::JobKind;
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::keys::{self, Request};
use leap_protocol::messages::{
    Assignment, Claim, ClaimReply, Done, DoneReply, Fetch, FetchReply, Hello, HelloReply,
    JobResult, Renew, RenewReply, Welcome, capability,
};
use leap_protocol::rpc;
use leap_protocol::session::{self, Role};
use leap_sim::assets::AssetSource;
use leap_sim::runner::Simulator;
use tokio::sync::mpsc;

use crate::run_job::{JobContext, run_job};
use crate::train_job::Trainer;

/// How to serve.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// The coordinator's (or router's) endpoint.
    pub connect: String,
    /// Jobs at once.
    pub slots: usize,
    /// Name in the coordinator's logs.
    pub name: String,
    /// Serve only this build.
    pub build: Option<String>,
    /// How long to look for a coordinator before giving up.
    pub connect_timeout: Duration,
    /// After a build finishes, wait for the next one instead of exiting.
    pub stay: bool,
    /// Offer the `train` capability (and only it): train and eval jobs run
    /// through this trainer.
    pub trainer: Option<Trainer>,
}

/// How long a claim may wait at the coordinator for a job to become ready.
const CLAIM_WAIT: Duration = Duration::from_millis(1000);
/// How long claims may go unanswered before the worker says hello again.
const SILENCE: Duration = Duration::from_secs(30);
/// A request's reply must come within this (a claim's wait comes on top).
const REQUEST_TIMEOUT: Duration = Duration::from_secs(10);

/// Makes this process exit when `parent` does (a local worker of a coordinator
/// that was killed must not linger): the kernel sends SIGTERM on its death.
pub fn exit_with_parent(parent: i32) -> anyhow::Result<()> {
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
        .context("cannot ask to be stopped with the coordinator")?;
    // The parent may have died before the request took effect.
    if nix::unistd::getppid().as_raw() != parent {
        bail!("the coordinator that started this worker (pid {parent}) is gone");
    }
    Ok(())
}

/// Runs the worker until its build is over, it is stopped, or it fails.
pub fn run(options: &ServeOptions) -> anyhow::Result<()> {
    let runtime = rpc::runtime().context("cannot start the async runtime")?;
    runtime.block_on(serve(options))
}

/// Why a build's work loop ends. Once one is known the worker claims no more
/// and leaves when its jobs are delivered; when several come up, the later
/// variant wins (a stop signal over all).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Ended {
    /// A service moved this worker to another build: say hello again.
    Moved,
    /// The coordinator forgot this worker (it restarted): say hello again.
    Forgotten,
    /// The coordinator said the build is over.
    Finished,
    /// SIGTERM/SIGINT.
    Stopped,
}

async fn serve(options: &ServeOptions) -> anyhow::Result<()> {
    let mut stop = stop_signal()?;
    let session = connect(options).await?;
    let result = async {
        let mut served = false;
        loop {
            // With --stay, a worker between builds waits for the next one for ever.
            let patience = (!(served && options.stay)).then_some(options.connect_timeout);
            let welcome = tokio::select! {
                w = hello(&session, options, patience) => w?,
                _ = stop.changed() => return Ok(()),
            };
            served = true;
            let span = tracing::info_span!("worker", name = %options.name, id = welcome.worker);
            let _enter = span.enter();
            tracing::info!(
                "serving build {} ({}) with {} slots",
                welcome.build,
                welcome.job_name,
                options.slots
            );
            match work(&session, options, welcome, &mut stop).await? {
                Ended::Finished if options.stay => {
                    tracing::info!("the build is finished; waiting for the next one")
                }
                Ended::Finished => {
                    tracing::info!("the build is finished; exiting");
                    return Ok(());
                }
                Ended::Stopped => return Ok(()),
                Ended::Forgotten => tracing::warn!("the coordinator restarted; saying hello again"),
                Ended::Moved => tracing::info!("moved to another build; saying hello again"),
            }
        }
    }
    .await;
    let _ = session.close().await;
    result
}

/// Counts SIGTERM and SIGINT: 1 means drain, 2 means hand back and leave.
fn stop_signal() -> anyhow::Result<tokio::sync::watch::Receiver<u32>> {
    use tokio::signal::unix::{SignalKind, signal};
    let (tx, rx) = tokio::sync::watch::channel(0u32);
    let mut term = signal(SignalKind::terminate()).context("cannot watch SIGTERM")?;
    let mut int = signal(SignalKind::interrupt()).context("cannot watch SIGINT")?;
    tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
            let n = *tx.borrow() + 1;
            if n == 1 {
                tracing::info!(
                    "stopping: finishing the jobs held (signal again to hand them back)"
                );
            }
            if tx.send(n).is_err() {
                return;
            }
        }
    });
    Ok(rx)
}

/// How long a stopping worker keeps trying to deliver its last results.
const DELIVERY_GRACE: Duration = Duration::from_secs(15);

/// Opens the session, retrying until the coordinator (or router) answers.
async fn connect(options: &ServeOptions) -> anyhow::Result<zenoh::Session> {
    let deadline = Instant::now() + options.connect_timeout;
    let connect = std::slice::from_ref(&options.connect);
    match rpc::open_retrying(Role::Worker, connect, deadline, Duration::from_millis(250)).await {
        Ok(s) => Ok(s),
        Err(e @ session::SessionError::Endpoint { .. }) => Err(e.into()),
        Err(e) => bail!(
            "no coordinator or router answers at {} within {:.0?} ({e}); start `coordinator submit --listen ...` there, or check the address",
            options.connect,
            options.connect_timeout
        ),
    }
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// Says hello until a coordinator welcomes this worker, or refuses it.
async fn hello(
    session: &zenoh::Session,
    options: &ServeOptions,
    patience: Option<Duration>,
) -> anyhow::Result<Welcome> {
    let message = Hello {
        leap_version: leap_protocol::LEAP_VERSION.into(),
        name: options.name.clone(),
        host: host_name(),
        pid: std::process::id(),
        slots: options.slots as u32,
        capabilities: match options.trainer {
            Some(_) => vec![capability::TRAIN.into()],
            None => vec![capability::SIM.into(), capability::CAMERAS.into()],
        },
        build: options.build.clone(),
    };
    let payload = codec::encode(&message);
    let deadline = patience.map(|p| Instant::now() + p);
    let mut refusals = Vec::new();
    loop {
        // Right after connecting, routes may not exist yet: no reply means ask again.
        let replies = session
            .get(keys::HELLO)
            .payload(payload.clone())
            .timeout(Duration::from_secs(2))
            .await
            .map_err(|e| anyhow::anyhow!("cannot send hello: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            match codec::decode::<HelloReply>(&rpc::reply_bytes(&reply)) {
                Ok(HelloReply::Welcome(w)) => return Ok(w),
                Ok(HelloReply::Refused(reason)) => refusals.push(reason),
                Err(DecodeError::Version { theirs, ours }) => refusals.push(format!(
                    "the coordinator speaks leap protocol {theirs}, this worker {ours}; run the same leap version on both"
                )),
                Err(DecodeError::Refused(reason)) => refusals.push(reason),
                Err(e) => refusals.push(format!("an unreadable answer to hello: {e}")),
            }
        }
        if !refusals.is_empty() {
            bail!(
                "refused by the coordinator at {}: {}",
                options.connect,
                refusals.join("; ")
            );
        }
        if deadline.is_some_and(|d| Instant::now() >= d) {
            bail!(
                "connected to {}, but no coordinator answered hello within {:.0?}; is a build running there?",
                options.connect,
                options.connect_timeout
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// One request/reply exchange; `None` when no reply came.
async fn request<T: serde::de::DeserializeOwned>(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
) -> anyhow::Result<Option<T>> {
    let Some(bytes) = rpc::ask(session, key, payload, timeout)
        .await
        .map_err(anyhow::Error::msg)?
    else {
        return Ok(None);
    };
    codec::decode::<T>(&bytes)
        .map(Some)
        .with_context(|| format!("the coordinator's answer on {key}"))
}

/// Fault injection for the fault tests (documented in docs/protocol.md): a job
/// whose output path contains `LEAP_FAULT_ABORT_JOB` kills this process; one
/// that contains `LEAP_FAULT_CORRUPT_ONCE` (`LEAP_FAULT_TRUNCATE_ONCE`) sends a
/// flipped (truncated) output on its first try.
struct Faults {
    abort: Option<String>,
    corrupt_once: Option<String>,
    truncate_once: Option<String>,
}

impl Faults {
    fn from_env() -> Faults {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        Faults {
            abort: var("LEAP_FAULT_ABORT_JOB"),
            corrupt_once: var("LEAP_FAULT_CORRUPT_ONCE"),
            truncate_once: var("LEAP_FAULT_TRUNCATE_ONCE"),
        }
    }
}

/// The worker's side of one build.
struct Build {
    /// `None` for a job file without a scene (only no-op jobs can run), and on
    /// a training worker.
    sim: Option<Simulator>,
    spec: leap_common::job_file::DatasetSpec,
    tasks: Vec<String>,
    faults: Faults,
    /// On a training worker: the trainer, the job file's `[train]` and what
    /// an evaluation needs of the build.
    training: Option<Training>,
}

struct Training {
    trainer: Trainer,
    spec: leap_common::training::TrainSpec,
    welcome: Welcome,
}

/// Fetched inputs by (path, SHA-256); a few seeds' stage-1 files at a time.
type InputCache = Arc<Mutex<HashMap<(String, String), Arc<Vec<u8>>>>>;
const CACHED_INPUTS: usize = 16;

async fn work(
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
        let sim = match job.spec.scene {
            Some(_) if training.is_none() => Some(Simulator::with_assets(&job, &assets)?),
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
    let mut running: HashSet<u64> = HashSet::new();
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
                            running.insert(a.attempt);
                            start(session.clone(), build_id.clone(), me, a, build.clone(), cache.clone(), done_tx.clone());
                        }
                    }
                    Ok(Some(ClaimReply::Nothing)) => silent_since = None,
                    Ok(None) => {
                        let since = *silent_since.get_or_insert_with(Instant::now);
                        if since.elapsed() > SILENCE {
                            tracing::warn!("no answer to claims for {SILENCE:.0?}; saying hello again");
                            ending = ending.max(Some(Ended::Forgotten));
                            // Results nobody takes are dropped after a grace; their jobs run elsewhere.
                            give_up_at.get_or_insert(Instant::now() + DELIVERY_GRACE);
                        } else {
                            tokio::time::sleep(Duration::from_millis(200)).await;
                        }
                    }
                    Ok(Some(ClaimReply::Finished)) => ending = ending.max(Some(Ended::Finished)),
                    Ok(Some(ClaimReply::Unknown)) => ending = ending.max(Some(Ended::Forgotten)),
                    Ok(Some(ClaimReply::Moved)) => ending = ending.max(Some(Ended::Moved)),
                    Err(e) => {
                        tracing::warn!("claim failed: {e:#}");
                        tokio::time::sleep(Duration::from_millis(200)).await;
                    }
                }
            }
            Some(result) = done_rx.recv() => {
                running.remove(&result.attempt);
                outbox.push(result);
                // Batch what else finished meanwhile into the same message.
                while let Ok(more) = done_rx.try_recv() {
                    running.remove(&more.attempt);
                    outbox.push(more);
                }
            }
            _ = renew_tick.tick(), if !running.is_empty() => {
                let message = codec::encode(&Renew { worker: me, attempts: running.iter().copied().collect() });
                match request::<RenewReply>(session, &keys::build_key(&build_id, Request::Renew), message, REQUEST_TIMEOUT).await {
                    Ok(Some(r)) => {
                        if !r.known {
                            ending = ending.max(Some(Ended::Forgotten));
                        }
                        for lost in r.lost {
                            tracing::warn!(attempt = lost, "lease lost: the job went to another worker; its result will be dropped");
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
                if *stop.borrow() >= 2 || options.trainer.is_some() {
                    let attempts: Vec<u64> = running.iter().copied().collect();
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
async fn send_results(session: &zenoh::Session, build: &str, me: u64, outbox: &mut Vec<JobResult>) {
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

/// Fetches a job's inputs, then runs it on a blocking thread.
fn start(
    session: zenoh::Session,
    build_id: String,
    me: u64,
    a: Assignment,
    build: Arc<Build>,
    cache: InputCache,
    done: mpsc::UnboundedSender<JobResult>,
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
            let run = tokio::task::spawn_blocking(move || run_assignment(&build, &a, &inputs));
            run.await.context("the job thread")?
        }
        .await;
        let _e = span.enter();
        match &outcome {
            Ok(_) => tracing::info!("finished in {:.2} s", started.elapsed().as_secs_f64()),
            Err(e) => tracing::warn!("job failed: {e:#}"),
        }
        let _ = done.send(JobResult {
            attempt,
            outcome: outcome.map_err(|e| format!("{e:#}")),
        });
    });
}

fn run_assignment(
    build: &Build,
    a: &Assignment,
    inputs: &HashMap<String, Arc<Vec<u8>>>,
) -> anyhow::Result<leap_protocol::messages::JobOutput> {
    if build
        .faults
        .abort
        .as_deref()
        .is_some_and(|f| a.job.output.contains(f))
    {
        eprintln!("LEAP_FAULT_ABORT_JOB: aborting on {}", a.job.output);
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
            JobKind::Train { .. } => return t.trainer.train(&t.welcome, &t.spec, &a.job, inputs),
            JobKind::Eval { .. } => return t.trainer.eval(&t.welcome, &a.job, inputs),
            _ => {}
        }
    }
    let Some(sim) = &build.sim else {
        bail!(
            "this worker cannot simulate: the job file has no [scene], or it is a training worker"
        );
    };
    let on_demo = || {};
    let ctx = JobContext {
        sim,
        spec: &build.spec,
        tasks: &build.tasks,
        on_demo: &on_demo,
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

async fn fetch(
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The order the work loop leaves in when several ends come up: a stop
    /// signal first, then the build's end, then a coordinator that forgot
    /// this worker, then a move.
    #[test]
    fn a_stop_outranks_every_other_end() {
        let mut ending = None;
        for why in [
            Ended::Finished,
            Ended::Moved,
            Ended::Stopped,
            Ended::Forgotten,
        ] {
            ending = ending.max(Some(why));
        }
        assert_eq!(ending, Some(Ended::Stopped));
        assert!(Ended::Finished > Ended::Forgotten && Ended::Forgotten > Ended::Moved);
        assert_eq!(None.max(Some(Ended::Moved)), Some(Ended::Moved));
    }
}
