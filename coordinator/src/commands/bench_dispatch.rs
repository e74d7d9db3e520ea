//! `coordinator bench-dispatch`: the protocol's throughput, measured end to end.
//! No-op jobs go through the real server, real worker processes and the real
//! journal (synced per batch); the rate counts from the first job handed out to
//! the last one committed.

use anyhow::Context;
use leap_common::jobs::{Job, JobKind};
use leap_protocol::build_id::BuildId;
use serde_json::json;

use crate::cli::{BenchDispatchArgs, ClusterArgs};
use crate::hub::build_run::BuildPlan;
use crate::hub::journal::Journal;
use crate::hub::one_build;

/// A job file without a scene: its workers can run no-op jobs only.
const BENCH_JOB: &str = r#"[task]
name = "dispatch-bench"

[[entities]]
name = "token"

[[positions]]
name = "a"
kind = "set"

[[positions]]
name = "b"
kind = "set"

[initial]
a = ["token"]

[[operations]]
name = "move_{entity}_to_{to}"
goal = "move the {entity} to {to}"
"#;

/// Runs the benchmark and prints the rate.
pub fn run(args: &BenchDispatchArgs) -> anyhow::Result<()> {
    let dir = tempfile::tempdir().context("cannot make a temporary folder")?;
    std::fs::create_dir_all(dir.path().join(".leap")).context("cannot make .leap")?;
    let journal = Journal::open(dir.path())?;
    let jobs: Vec<Job> = (0..args.jobs)
        .map(|index| {
            Job::new(
                "dispatch-bench",
                JobKind::Noop { index },
                Vec::new(),
                String::new(),
                "",
            )
        })
        .collect();
    let n = jobs.len();
    let plan = BuildPlan {
        build: BuildId::named(&format!("bench{:011x}", std::process::id())),
        job_name: "dispatch-bench.toml".into(),
        job_text: BENCH_JOB.into(),
        assets: Vec::new(),
        units: vec![1; n],
        unit: "jobs",
        capability: leap_protocol::messages::capability::SIM,
        train_inputs: Vec::new(),
        done: vec![None; n],
        jobs,
        priority: 1,
    };
    let cluster = ClusterArgs {
        listen: Vec::new(),
        connect: Vec::new(),
        lease_ms: 30_000,
        max_attempts: 3,
        tls: args.tls.clone(),
        insecure: false,
    };
    let mut options = crate::commands::cluster::serve_options(&cluster, args.workers)?;
    options.local_slots = args.slots;
    // The service records jobs in its SQLite store instead of the folder's journal.
    let served = if args.store {
        let store = crate::service::store::Store::open(&dir.path().join("state"))?;
        let table = crate::service::store_table::StoreTable::new(store, "dispatch-bench-v1");
        one_build::serve(plan, &options, dir.path(), table)?
    } else {
        one_build::serve(plan, &options, dir.path(), journal)?
    };
    let seconds = served.busy.as_secs_f64();
    let rate = served.jobs_run as f64 / seconds.max(1e-9);
    if args.json {
        leap_common::say!(
            "{}",
            json!({"jobs": served.jobs_run, "workers": args.workers, "slots": args.slots,
                   "store": if args.store { "sqlite" } else { "journal" },
                   "seconds": seconds, "jobs_per_second": rate,
                   "us_per_job": 1e6 / rate.max(1e-9)})
        )?;
    } else {
        leap_common::say!(
            "dispatch: {} no-op jobs through {} worker processes ({} slots each), recorded in the {}, in {seconds:.3} s: {rate:.0} jobs/s ({:.1} us a job)",
            served.jobs_run,
            args.workers,
            args.slots,
            if args.store {
                "service's SQLite store"
            } else {
                "folder journal"
            },
            1e6 / rate.max(1e-9)
        )?;
    }
    Ok(())
}
