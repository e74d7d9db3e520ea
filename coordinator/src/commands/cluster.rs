//! Where a coordinator meets its workers, from the flags `submit`, `serve`
//! and `bench-dispatch` share: endpoints, leases, and who may come in. It
//! fails closed: listening beyond loopback takes mutual TLS with a roster,
//! or `--insecure`, said out loud.

use std::time::Duration;

use anyhow::{Context, bail};
use leap_protocol::security::{Identity, Security};
use leap_protocol::session::is_loopback;

use crate::certs;
use crate::cli::ClusterArgs;
use crate::hub::dispatch::Policy;
use crate::hub::server::HubOptions;
use crate::pipeline::local_workers::worker_program;

/// `--workers`, checked against the endpoints: zero local workers needs a way
/// for others to join.
pub fn local_workers(cluster: &ClusterArgs, workers: Option<usize>) -> anyhow::Result<usize> {
    let open = !cluster.listen.is_empty() || !cluster.connect.is_empty();
    match workers {
        Some(0) if !open => bail!(
            "--workers 0 starts no local worker, and without --listen or --connect no other worker can join: give 1 or more, or add --listen tls/0.0.0.0:7447 with --tls FOLDER (or --insecure on a network you trust)"
        ),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// Endpoints, policy and security from the flags; a free loopback port when
/// no endpoint is given.
pub fn serve_options(cluster: &ClusterArgs, local_workers: usize) -> anyhow::Result<HubOptions> {
    let security = listener_security(cluster)?;
    let mut listen = cluster.listen.clone();
    if listen.is_empty() && cluster.connect.is_empty() {
        let endpoint = leap_protocol::session::free_loopback_endpoint()
            .context("cannot find a free loopback port")?;
        listen.push(match security.is_tls() {
            true => endpoint.replacen("tcp/", "tls/", 1),
            false => endpoint,
        });
    }
    check_exposure(&listen, &security, cluster.insecure)?;
    if cluster.lease_ms < 100 {
        bail!(
            "--lease-ms {} is too short for a worker to renew; give 100 or more",
            cluster.lease_ms
        );
    }
    if cluster.max_attempts == 0 {
        bail!("--max-attempts 0 would never run a job; give 1 or more");
    }
    let mut local_args = Vec::new();
    if let Security::Tls { identity, .. } = &security {
        // Local workers come in under the coordinator's own name.
        local_args.extend(["--tls".into(), identity.folder().display().to_string()]);
    }
    Ok(HubOptions {
        listen,
        connect: cluster.connect.clone(),
        policy: Policy {
            lease: Duration::from_millis(cluster.lease_ms),
            max_attempts: cluster.max_attempts,
            backoff: Duration::from_millis(200),
        },
        local_workers,
        local_slots: 1,
        worker_bin: worker_program()?,
        local_args,
        security,
    })
}

/// `--tls FOLDER`: this coordinator's identity and the roster beside it.
fn listener_security(cluster: &ClusterArgs) -> anyhow::Result<Security> {
    let Some(folder) = &cluster.tls else {
        return Ok(Security::Plain);
    };
    let identity = Identity::open(folder)?;
    let roster = certs::listener_roster(folder)?;
    Ok(Security::Tls {
        identity,
        roster: Some(roster),
    })
}

/// Refuses to listen beyond loopback in clear text unless told `--insecure`
/// (which is then said at start, where an operator reads it).
fn check_exposure(listen: &[String], security: &Security, insecure: bool) -> anyhow::Result<()> {
    if security.is_tls() {
        if insecure {
            bail!("--insecure and --tls contradict each other; give one");
        }
        return Ok(());
    }
    let Some(open) = listen.iter().find(|e| !is_loopback(e)) else {
        return Ok(());
    };
    if !insecure {
        bail!(
            "--listen {open} reaches beyond this machine, and without TLS anyone who reaches it may submit, cancel, claim jobs and send results: \
             give --tls FOLDER (`coordinator certs init` and `certs issue --role coordinator`, docs/security.md), \
             or --insecure on a network you trust"
        );
    }
    tracing::warn!(
        "--insecure: {open} takes anyone who reaches it, unauthenticated and in clear text"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clear_text_beyond_loopback_needs_insecure() {
        let open = ["tcp/0.0.0.0:7447".to_string()];
        let err = check_exposure(&open, &Security::Plain, false).expect_err("refused");
        assert!(err.to_string().contains("--insecure"), "{err}");
        assert!(check_exposure(&open, &Security::Plain, true).is_ok());
        let local = ["tcp/127.0.0.1:7447".to_string()];
        assert!(check_exposure(&local, &Security::Plain, false).is_ok());
    }
}
