//! `coordinator serve`: the long-lived coordinator service (see `crate::service`).

use anyhow::bail;

use crate::cli::ServeArgs;
use crate::commands::cluster::serve_options;
use crate::pipeline::check::PlanLimits;
use crate::service::{self, ServiceOptions};

/// Runs the service until SIGTERM or SIGINT.
pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    let mut cluster = args.cluster.clone();
    if cluster.listen.is_empty() && cluster.connect.is_empty() {
        cluster
            .listen
            .push(service::client::DEFAULT_SERVICE.to_string());
    }
    // Listening beyond loopback means a cluster: its workers are elsewhere.
    let loopback_only = cluster.connect.is_empty()
        && cluster
            .listen
            .iter()
            .all(|e| leap_protocol::session::is_loopback(e));
    let workers = match args.workers {
        Some(n) => n,
        None if loopback_only => std::thread::available_parallelism().map_or(1, |n| n.get()),
        None => 0,
    };
    if workers == 0 && loopback_only {
        bail!(
            "--workers 0 on a loopback-only service leaves no way for a worker to join from elsewhere: give --workers 1 or more, or --listen tls/0.0.0.0:7447 with --tls FOLDER (or --insecure on a network you trust)"
        );
    }
    let serve = serve_options(&cluster, workers)?;
    service::run(ServiceOptions {
        serve,
        state: args.state.clone(),
        data: args.data.clone(),
        http: args.http.clone(),
        min_schedule_interval_s: args.min_schedule_interval,
        plan_limits: PlanLimits {
            max_candidates: args.max_candidates,
            max_states: args.max_states,
            max_transitions: args.max_transitions,
        },
    })
}
