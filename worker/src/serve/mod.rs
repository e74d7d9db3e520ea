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

mod execute;
mod faults;
mod link;
mod work;

pub(crate) use link::host_name;

use self::link::{connect, hello};
use self::work::work;

use std::time::Duration;

use anyhow::{Context, bail};
use leap_protocol::build_id::BuildId;
use leap_protocol::rpc;

use crate::train_job::Trainer;

/// How to serve.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// The coordinator's (or router's) endpoint.
    pub connect: String,
    /// Plain, or mutual TLS as this worker's identity.
    pub security: leap_protocol::security::Security,
    /// Jobs at once.
    pub slots: usize,
    /// Name in the coordinator's logs.
    pub name: String,
    /// Serve only this build.
    pub build: Option<BuildId>,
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
/// that was killed must not linger): the kernel sends SIGKILL on its death.
/// Not SIGTERM: that drains, finishing the running jobs for a coordinator
/// that is gone and then waiting out its requests, while a restarted service
/// has started new local workers of the same names. What the dead worker
/// held runs again; a trainer child exits when its stdin closes with us.
pub fn exit_with_parent(parent: i32) -> anyhow::Result<()> {
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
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
            // Said at the default level: on `scancel` this is what the
            // operator reads in the task's log, not a crash.
            if n == 1 {
                leap_common::note!(
                    "worker: stopping on a signal: finishing the jobs held, then leaving (signal again to hand them back)"
                );
            } else if n == 2 {
                leap_common::note!("worker: handing the jobs held back and leaving now");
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
