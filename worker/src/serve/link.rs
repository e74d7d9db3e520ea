//! The worker's session with its coordinator: connecting until it answers,
//! saying hello until a build welcomes it, and one request and its reply.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::keys;
use leap_protocol::messages::{Hello, HelloReply, Welcome, capability};
use leap_protocol::rpc;
use leap_protocol::session::Role;

use super::ServeOptions;

/// Opens the session, retrying until the coordinator (or router) answers.
pub(super) async fn connect(options: &ServeOptions) -> anyhow::Result<zenoh::Session> {
    let deadline = Instant::now() + options.connect_timeout;
    let connect = std::slice::from_ref(&options.connect);
    match rpc::open_retrying(
        Role::Worker,
        connect,
        &options.security,
        deadline,
        Duration::from_millis(250),
    )
    .await
    {
        Ok(s) => Ok(s),
        Err(e) if e.is_usage() => Err(e.into()),
        Err(e) => {
            // A TLS listener closes a clear-text link at once (Zenoh's log
            // says "early eof"); its error here says only that none answered.
            // Zenoh says only "Unable to connect to any of ..."; what a TLS
            // dial most often lacks is said here.
            let hint = match options.connect.strip_prefix("tls/") {
                None => "; a coordinator with --tls closes clear-text links: connect to tls/HOST:PORT with --tls FOLDER".to_string(),
                Some(address) => {
                    let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
                    format!(
                        "; over TLS, also check that the coordinator's certificate names {host} (`coordinator certs issue CA NAME --role coordinator --host {host}`) and that this identity comes from the coordinator's CA"
                    )
                }
            };
            bail!(
                "no coordinator or router answers at {} within {:.0?} ({e}); start `coordinator submit --listen ...` there, or check the address{hint}",
                options.connect,
                options.connect_timeout
            )
        }
    }
}

/// This machine's name, as hellos and default worker names give it.
pub(crate) fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// Says hello until a coordinator welcomes this worker, or refuses it.
pub(super) async fn hello(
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
            // Access control drops a denied or unknown name's messages unanswered.
            let admitted = match options.security.name() {
                Some(name) => {
                    format!(", and does its roster admit {name} as a worker (not denied)?")
                }
                None => "?".into(),
            };
            bail!(
                "connected to {}, but no coordinator answered hello within {:.0?}; is a build running there{admitted}",
                options.connect,
                options.connect_timeout
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// One request/reply exchange; `None` when no reply came.
pub(super) async fn request<T: serde::de::DeserializeOwned>(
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
