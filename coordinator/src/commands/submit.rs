//! `coordinator submit`: builds a dataset from a job file on worker processes.
//!
//! The one-shot host of the build pipeline ([`crate::pipeline`]), as the
//! service is the other. Everything that can refuse the job runs before the
//! dataset folder is touched, so a refused job writes nothing. The build then
//! runs through the protocol: on local `worker` processes (the embedded
//! default, on a loopback port), and on any worker that connects to
//! `--listen` or through a `--connect`ed router.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, anyhow};
use leap_protocol::build_id::BuildId;
use serde_json::json;

use crate::cli::SubmitArgs;
use crate::commands::cluster;
use crate::hub::one_build;
use crate::pipeline::resume::Resume;
use crate::pipeline::{check, finish, folder, training};

/// Builds (or resumes, or repairs) the dataset.
pub fn run(args: &SubmitArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let local_workers = cluster::local_workers(&args.cluster, args.workers)?;
    let checked = check::check_file(&args.job.job, &args.job.overrides)?;
    let (job, smsl, identity) = (&checked.job, &checked.smsl, &checked.identity);
    for warning in &checked.warnings {
        leap_common::note!("warning: {warning}");
    }
    if let Some(report) = smsl.unreachable_report() {
        // Built as the paper's Chess counts them: every valid state's demos.
        leap_common::note!(
            "note: {report}; their demos are recorded too, each from a stored configuration of its source state (`plan.unreachable = \"skip\"` leaves them out)"
        );
    }
    let jobs = checked.jobs();
    let out: PathBuf = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("datasets").join(&smsl.task));

    let build_id = BuildId::of_identity(&identity.build);
    let claim = folder::claim(&out, job, identity)?;
    folder::remove_stale_temporaries(&out, &claim)?;
    let smsl_path = out.join("smsl.json");
    leap_dataset::atomic::write_if_changed(&smsl_path, &serde_json::to_vec(smsl)?)
        .with_context(|| format!("cannot write {}", smsl_path.display()))?;

    let resume = Resume::read(&out, &jobs, &identity.build)?;
    let up_to_date = resume.complete.is_some();
    let (mut jobs_run, mut workers_seen) = (0, 0);
    let jobs_count = jobs.len();
    let manifest = match resume.complete {
        Some(manifest) => manifest,
        None => {
            let plan = checked.build_plan(build_id.clone(), job_name(args), jobs, resume.done, 1);
            let options = cluster::serve_options(&args.cluster, local_workers)?;
            let served = one_build::serve(plan, &options, &out, resume.journal)?;
            (jobs_run, workers_seen) = (served.jobs_run, served.workers_seen);
            finish::finish(&out, &checked, served).map_err(|f| anyhow!(f.in_folder(&out)))?
        }
    };
    let bar = finish::within_bar(&manifest, &checked);
    // Training reads the committed dataset; not one that failed its own bar.
    let trained = match &job.spec.train {
        Some(spec) if bar.is_ok() => {
            let step = training::Step {
                build: &build_id,
                job_name: job_name(args),
                job_text: &job.text,
                assets: checked.assets.clone(),
                basis: &identity.jobs,
                spec,
            };
            // A fresh loopback port for the step's session, unless one was given.
            let options = cluster::serve_options(&args.cluster, local_workers)?;
            Some(training::run(step, &out, &manifest, &options)?)
        }
        _ => None,
    };
    drop(claim);

    let c = &manifest.counts;
    let seconds = started.elapsed().as_secs_f64();
    let mean_success = trained.as_ref().and_then(|t| t.eval.get("mean_success"));
    let per_operation = trained.as_ref().and_then(|t| t.eval.get("per_operation"));
    if args.json {
        leap_common::say!(
            "{}",
            json!({
                "task": manifest.task, "mode": manifest.mode, "demos": c.demos,
                "failed": c.failed, "shards": c.shards, "bytes": c.bytes,
                "seconds": seconds, "out": out, "up_to_date": up_to_date,
                "too_many_failed": bar.is_err(), "jobs": jobs_count,
                "jobs_run": jobs_run, "workers_seen": workers_seen,
                "train": trained.as_ref().map(|t| json!({
                    "model": out.join(leap_common::jobs::MODEL_WEIGHTS),
                    "mean_success": mean_success, "per_operation": per_operation,
                    "jobs_run": t.jobs_run,
                })),
            })
        )?;
    } else {
        let verb = if up_to_date {
            "already complete"
        } else {
            "built"
        };
        leap_common::say!(
            "{}: {verb}: {} demos ({} failed) in {} shards, {:.1} MB, {seconds:.1} s -> {}",
            manifest.task,
            c.demos,
            c.failed,
            c.shards,
            c.bytes as f64 / 1e6,
            out.display()
        )?;
        if trained.is_some() {
            leap_common::say!(
                "{}: trained and evaluated: mean success {} over {} operations -> {}",
                manifest.task,
                mean_success
                    .and_then(serde_json::Value::as_f64)
                    .map_or("-".into(), |m| format!("{m:.3}")),
                per_operation
                    .and_then(serde_json::Value::as_object)
                    .map_or(0, serde_json::Map::len),
                out.join("model").display()
            )?;
        }
    }
    bar.map_err(|f| anyhow!(f.in_folder(&out)))
}

/// The job file's name, for workers' messages.
fn job_name(args: &SubmitArgs) -> String {
    args.job
        .job
        .file_name()
        .map_or_else(|| "job.toml".into(), |n| n.to_string_lossy().into_owned())
}
