//! `coordinator serve`: a long-lived coordinator. It keeps its state in a
//! durable store ([`store`], SQLite), takes builds from clients over Zenoh
//! (the control plane of `leap_protocol::control`), prepares each off the
//! event loop ([`prepare`]: a new dataset version, reusing every unchanged
//! shard of earlier ones), serves all of them on one [`Hub`] that shares the
//! connected workers, finalizes each into `DATA/<task>/v<N>/` and only then
//! points `DATA/<task>/latest` at it. Schedules ([`schedule`]) start builds at
//! their times. A SIGKILL loses nothing: at start every unfinished build is
//! prepared again from the store and resumes.
//!
//! This module is the event loop; a build's life is [`lifecycle`], the
//! requests of clients [`control_plane`].

pub mod client;
pub mod control_plane;
pub mod http;
pub mod isolate;
pub mod lifecycle;
pub mod local_credential;
pub mod prepare;
pub mod schedule;
pub mod status;
pub mod store;
pub mod store_table;

use std::path::PathBuf;

use anyhow::Context;
use leap_protocol::codec;
use leap_protocol::keys;
use leap_protocol::rpc;
use leap_protocol::session::{self, Role};
use tokio::sync::mpsc;
use zenoh::query::Query;

use crate::hub::server::{Hub, HubOptions};
use crate::pipeline::folder::lock_file;
use crate::pipeline::local_workers::LocalWorkers;
use crate::pipeline::training;
use crate::service::control_plane::{Answer, Caller, CheckedRequest};
use crate::service::lifecycle::{PrepareDone, Service};
use crate::service::local_credential::LocalCredential;
use crate::service::store::Store;

/// How the service runs.
pub struct ServiceOptions {
    /// Endpoints, policy and local workers.
    pub serve: HubOptions,
    /// The store's folder.
    pub state: PathBuf,
    /// Where dataset versions go.
    pub data: PathBuf,
    /// Serve the status page here (`127.0.0.1:8080`).
    pub http: Option<String>,
    /// The shortest time between two runs of a schedule it accepts.
    pub min_schedule_interval_s: u64,
    /// How far a submitted job file's plan may grow.
    pub plan_limits: crate::pipeline::check::PlanLimits,
}

/// Job files checked at once (each may plan up to the limits' states); a
/// large one is checked alone ([`control_plane::PendingCheck::weight`]).
const CONCURRENT_CHECKS: usize = 2;

/// The lock file a service holds in its `--data` folder.
pub const DATA_LOCK: &str = ".leap-service.lock";

/// Runs the service until SIGTERM or SIGINT.
pub fn run(options: ServiceOptions) -> anyhow::Result<()> {
    for (flag, dir) in [("--state", &options.state), ("--data", &options.data)] {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create {flag} {}", dir.display()))?;
    }
    // One service per state folder.
    let _state_lock = lock_file(&options.state.join("lock"), || {
        format!(
            "another `coordinator serve` uses --state {}; stop it or give another folder",
            options.state.display()
        )
    })?;
    // And per data folder: two services writing one --data would number the
    // same versions and write into the same folders.
    let _data_lock = lock_file(&options.data.join(DATA_LOCK), || {
        format!(
            "another `coordinator serve` writes --data {}; give each service its own --data folder",
            options.data.display()
        )
    })?;
    let store = Store::open(&options.state)?;
    let runtime = crate::hub::one_build::runtime()?;
    runtime.block_on(serve(options, store))
}

async fn serve(options: ServiceOptions, store: Store) -> anyhow::Result<()> {
    let o = &options.serve;
    let session = session::open(Role::Coordinator, &o.listen, &o.connect, &o.security)
        .await
        .context("cannot open the coordinator's Zenoh session")?;
    let mut hub = Hub::open(&session, o.policy, true).await?;
    let (control_tx, mut control_rx) = mpsc::unbounded_channel::<Query>();
    let _control = session
        .declare_queryable(format!("{}/**", keys::CONTROL))
        .callback(move |q| {
            let _ = control_tx.send(q);
        })
        .await
        .map_err(|e| anyhow::anyhow!("cannot declare {}/**: {e}", keys::CONTROL))?;
    // Under access control the key a request came on says who sent it; on
    // loopback in clear text the credential says the user started us.
    let verified = o.security.is_tls();
    let credential = local_credential(o)?;
    let (prepared_tx, mut prepared_rx) = mpsc::unbounded_channel::<PrepareDone>();
    let page = match &options.http {
        Some(addr) => {
            let shared = http::Shared::default();
            let bound = http::start(addr, shared.clone())?;
            leap_common::note!("status page on http://{bound}/");
            Some(shared)
        }
        None => None,
    };
    let mut service = Service::new(store, options.data.clone(), prepared_tx, page);
    service.local_credential = credential.as_ref().map(LocalCredential::shown);
    service.min_schedule_interval_s = options.min_schedule_interval_s;
    service.plan_limits = options.plan_limits;
    let (checked_tx, mut checked_rx) = mpsc::unbounded_channel::<(Query, CheckedRequest)>();
    let checks = std::sync::Arc::new(tokio::sync::Semaphore::new(CONCURRENT_CHECKS));
    service.resume()?;
    service.load_schedules()?;
    let mut local = LocalWorkers::start(o, None)?;
    // One local training worker for `[train]` steps, waiting between them.
    let mut trainer = {
        let (mut t, missing) = training::local_trainer(o, &options.data.join(".train"));
        if let Some(program) = missing {
            tracing::warn!(
                "no trainer program {}: [train] steps wait for a `worker --train` to connect",
                program.display()
            );
        }
        // Patient: a service may go days without a training step.
        t.local_args
            .extend(["--connect-timeout".into(), "31536000".into()]);
        LocalWorkers::start(&t, None)?
    };
    let endpoints = o.endpoints();
    // One line a script (or a test) can wait for.
    leap_common::note!(
        "serving: endpoints {endpoints}, {} local workers, state {}, data {}",
        o.local_workers,
        options.state.display(),
        options.data.display()
    );
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("cannot watch SIGTERM")?;
    loop {
        tokio::select! {
            event = hub.next_event() => {
                let tick = event.is_tick();
                hub.handle(event).await;
                if tick {
                    local.supervise(false)?;
                    trainer.supervise(false)?;
                    service.on_tick(&mut hub)?;
                    if let Err(e) = service.start_training(&session, &mut hub).await {
                        service.on_store_error(e)?;
                    }
                }
            }
            Some(q) = control_rx.recv() => {
                let body = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let mut caller = Caller::of_key(q.key_expr().as_str(), verified);
                if let (Some(c), Caller::Operator { name, .. }) = (&credential, &caller) {
                    let presented = q.attachment().map(|a| a.to_bytes().into_owned());
                    if !c.admits(presented.as_deref()) {
                        caller = Caller::Unproven(name.clone());
                    }
                }
                match service.on_control(&mut hub, &body, caller) {
                    Answer::Now(reply) => rpc::answer(&q, codec::encode(&reply)).await,
                    Answer::Check(pending) => {
                        let (tx, checks) = (checked_tx.clone(), checks.clone());
                        tokio::spawn(async move {
                            // A large plan takes every slot: two at once would
                            // hold twice its memory.
                            let Ok((pending, weight)) = tokio::task::spawn_blocking(move || {
                                let weight = pending.weight(CONCURRENT_CHECKS as u32);
                                (pending, weight)
                            })
                            .await
                            else {
                                return;
                            };
                            let Ok(_permit) = checks.acquire_many_owned(weight).await else {
                                return;
                            };
                            if let Ok(done) = tokio::task::spawn_blocking(move || pending.run()).await {
                                let _ = tx.send((q, done));
                            }
                        });
                    }
                }
            }
            Some((q, done)) = checked_rx.recv() => {
                let reply = service.on_checked(done);
                rpc::answer(&q, codec::encode(&reply)).await;
            }
            Some(done) = prepared_rx.recv() => {
                // Not lost on a full disk: the store still says preparing,
                // and the next start prepares it again.
                if let Err(e) = service.on_prepared(&session, &mut hub, done).await {
                    service.on_store_error(e)?;
                }
            }
            _ = term.recv() => break,
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    tracing::info!("stopping; unfinished builds resume at the next start");
    local.stop();
    trainer.stop();
    let _ = session.close().await;
    Ok(())
}

/// The credential a service in clear text on loopback only writes for its
/// user's clients; `None` with TLS (the roster decides), with `--connect`
/// (others reach it through the router) or beyond loopback (`--insecure`
/// said so).
fn local_credential(o: &HubOptions) -> anyhow::Result<Option<LocalCredential>> {
    let loopback_only = !o.security.is_tls()
        && o.connect.is_empty()
        && !o.listen.is_empty()
        && o.listen.iter().all(|e| session::is_loopback(e));
    if !loopback_only {
        return Ok(None);
    }
    let ports: Vec<u16> = o
        .listen
        .iter()
        .filter_map(|e| session::port_of(e))
        .collect();
    Ok(Some(LocalCredential::create(&ports)?))
}
