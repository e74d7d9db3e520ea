//! `coordinator submit`'s way to serve: one build on a hub of its own, with
//! its local workers, until every job is committed or failed.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context;
use leap_protocol::keys;
use leap_protocol::messages::capability;
use leap_protocol::session::{self, Role};

use crate::hub::build_run::BuildOutcome;
use crate::hub::build_run::BuildPlan;
use crate::hub::job_table::JobTable;
use crate::hub::server::{Hub, HubOptions};
use crate::pipeline::local_workers::LocalWorkers;

/// How long a finished build's coordinator stays to tell its workers: each
/// hears it at its next claim, answered at once, and leaves; one that claimed
/// after the coordinator had gone would hear nothing, wait out its silence
/// and then look for a coordinator for its whole connect timeout.
const LINGER: Duration = Duration::from_secs(10);

/// Runs one build's jobs on whoever connects, until each is committed or failed.
pub fn serve(
    plan: BuildPlan,
    options: &HubOptions,
    dir: &Path,
    table: impl JobTable,
) -> anyhow::Result<BuildOutcome> {
    let runtime = runtime()?;
    runtime.block_on(async {
        let session = session::open(
            Role::Coordinator,
            &options.listen,
            &options.connect,
            &options.security,
        )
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
    options: &HubOptions,
    dir: &Path,
    table: Box<dyn JobTable>,
) -> anyhow::Result<BuildOutcome> {
    let build = plan.build.clone();
    let capability = plan.capability;
    let mut hub = Hub::open(session, options.policy, false).await?;
    let open = hub.add(session, plan, dir, table, true).await?;
    if open == 0 {
        return hub.take(&build).context("the build vanished");
    }
    let mut local = LocalWorkers::start(options, Some(&build))?;
    let endpoints = options.endpoints();
    // One line a script (or a test) can wait for: the build is being served.
    leap_common::note!(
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
        if served.is_some() && tick {
            let at = *finished_at.get_or_insert_with(Instant::now);
            // Workers, local or not, learn it from their next claim and exit.
            if at.elapsed() > LINGER
                || (local.all_exited() && !workers_remain(session, &build).await)
            {
                break;
            }
        }
    }
    local.stop();
    served.context("the build vanished")
}

/// Whether a worker of `build` still holds its liveliness token.
async fn workers_remain(session: &zenoh::Session, build: &str) -> bool {
    let asked = session
        .liveliness()
        .get(keys::worker_tokens(build))
        .timeout(Duration::from_millis(500))
        .await;
    match asked {
        Ok(replies) => replies
            .recv_async()
            .await
            .is_ok_and(|reply| reply.result().is_ok()),
        Err(_) => false,
    }
}
