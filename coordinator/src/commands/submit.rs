//! `coordinator submit`: builds a dataset from a job file on worker processes.
//!
//! Everything that can refuse the job (the file, its scene and assets, the
//! plan, the build's size) runs before the dataset folder is touched, so a
//! refused job writes nothing. The build then runs through the protocol: on
//! local `worker` processes (the embedded default, on a loopback port), and on
//! any worker that connects to `--listen` or through a `--connect`ed router.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use leap_common::job_file::JobFile;
use leap_dataset::manifest::Manifest;
use leap_dataset::verify::{self, Depth};
use leap_protocol::build_id::BuildId;
use leap_protocol::messages::Asset;
use serde_json::json;

use crate::cli::SubmitArgs;
use crate::commands::cluster;
use crate::hub::build_run::BuildPlan;
use crate::hub::journal::Journal;
use crate::hub::one_build;
use crate::pipeline::{expand, finalize, folder, training};

/// Builds (or resumes, or repairs) the dataset.
pub fn run(args: &SubmitArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let local_workers = local_workers(args)?;
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    let assets = leap_scene::assets::read_assets(&job)?;
    let identity = leap_common::identity::Identity::of_assets(&job, &assets)?;
    let task = job.compile()?;
    let smsl = leap_common::smsl::plan(&task)
        .with_context(|| format!("planning {}", args.job.job.display()))?;
    // The scene is checked here, without physics: workers would refuse it
    // later. A dry run simulates nothing.
    if job.spec.dataset.mode != leap_common::job_file::DatasetMode::DryRun {
        let model = leap_scene::model::SceneModel::new(&job, &task)?;
        leap_scene::model::check_capacity(&job, &model, &smsl)?;
    }
    expand::check_size(&job, &smsl)?;
    if let Some(report) = smsl.unreachable_report() {
        // Built as the paper's Chess counts them: every valid state's demos.
        leap_common::note!(
            "note: {report}; their demos are recorded too, each from a stored configuration of its source state (`plan.unreachable = \"skip\"` leaves them out)"
        );
    }
    let spec = &job.spec.dataset;
    let jobs = expand::expand(&identity.jobs, &smsl, spec);
    let out: PathBuf = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("datasets").join(&smsl.task));

    let build_id = BuildId::of_identity(&identity.build);
    let claim = folder::claim(&out, &job, &identity)?;
    folder::remove_stale_temporaries(&out, &claim)?;
    let smsl_path = out.join("smsl.json");
    leap_dataset::atomic::write_if_changed(&smsl_path, &serde_json::to_vec(&smsl)?)
        .with_context(|| format!("cannot write {}", smsl_path.display()))?;

    let journal = Journal::open(&out)?;
    // A job counts as done only if its recorded output is still intact.
    let done: Vec<_> = jobs.iter().map(|j| journal.done(&out, j)).collect();
    let pending = done.iter().filter(|d| d.is_none()).count();
    let existing = match Manifest::read(&out) {
        Ok(m) => m,
        Err(leap_dataset::DatasetError::Corrupt { path, reason, .. }) => {
            // Its advice is to run submit, which is what this is.
            tracing::warn!("{path} is corrupt ({reason}); rebuilding it");
            None
        }
        Err(e) => return Err(e.into()),
    };
    // Complete means: nothing to run, and every file the manifest vouches for
    // intact (the shards and state files were just checked by the journal).
    let up_to_date = pending == 0
        && existing.as_ref().is_some_and(|m| {
            m.job_hash == identity.build && {
                let problems = verify::verify(&out, m, Depth::Checksums);
                for p in &problems {
                    tracing::warn!("{p}; repairing it");
                }
                problems.is_empty()
            }
        });

    let mut jobs_run = 0;
    let mut workers_seen = 0;
    let manifest = if up_to_date {
        existing.context("the manifest vanished")?
    } else {
        if pending > 0 && existing.is_some() {
            // Readers trust the manifest: none while its files are being rebuilt.
            std::fs::remove_file(out.join("manifest.json")).with_context(|| {
                format!("cannot remove the stale {}/manifest.json", out.display())
            })?;
        }
        let plan = BuildPlan {
            build: build_id.clone(),
            job_name: job_name(args),
            job_text: job.text.clone(),
            assets: assets
                .iter()
                .map(|(path, bytes)| Asset {
                    path: path.clone(),
                    bytes: bytes.clone(),
                })
                .collect(),
            units: jobs.iter().map(expand::units_of).collect(),
            unit: "demos",
            capability: leap_protocol::messages::capability::of_dataset(spec),
            train_inputs: Vec::new(),
            jobs: jobs.clone(),
            done,
            priority: 1,
        };
        let options = cluster::serve_options(&args.cluster, local_workers)?;
        let served = one_build::serve(plan, &options, &out, journal)?;
        if let Some(fatal) = served.fatal {
            bail!(
                "{fatal}; what is committed stays in {}: run the same submit again to go on",
                out.display()
            );
        }
        jobs_run = served.jobs_run;
        workers_seen = served.workers_seen;
        if !served.failures.is_empty() {
            let committed = served.reports.iter().filter(|r| r.is_some()).count();
            let lines: Vec<String> = served
                .failures
                .iter()
                .map(|(j, f)| {
                    format!(
                        "job {} ({}) after {} tries: {}",
                        j.id, j.output, f.tries, f.error
                    )
                })
                .collect();
            bail!(
                "{} of {} jobs failed:\n  {}\nthe other {committed} jobs are committed in {}; run the same submit again to retry the failed ones",
                served.failures.len(),
                jobs.len(),
                lines.join("\n  "),
                out.display()
            );
        }
        let reports = served
            .reports
            .into_iter()
            .map(|r| r.context("a job left no report"))
            .collect::<anyhow::Result<Vec<_>>>()?;
        finalize::finalize(&out, &job, &identity.build, &smsl, &jobs, &reports)?
    };
    let c = &manifest.counts;
    let too_many_failed = spec.too_many_failed(c.failed, c.demos);
    // Training reads the committed dataset; not one that failed its own bar.
    let trained = match &job.spec.train {
        Some(train) if !too_many_failed => {
            let step = training::Step {
                build: &build_id,
                job_name: job_name(args),
                job_text: &job.text,
                assets: assets
                    .into_iter()
                    .map(|(path, bytes)| Asset { path, bytes })
                    .collect(),
                basis: &identity.jobs,
                spec: train,
            };
            // A fresh loopback port for the step's session, unless one was given.
            let options = cluster::serve_options(&args.cluster, local_workers)?;
            Some(training::run(step, &out, &manifest, &options)?)
        }
        _ => None,
    };
    drop(claim);

    let seconds = started.elapsed().as_secs_f64();
    if args.json {
        leap_common::say!(
            "{}",
            json!({
                "task": manifest.task,
                "mode": manifest.mode,
                "demos": c.demos,
                "failed": c.failed,
                "shards": c.shards,
                "bytes": c.bytes,
                "seconds": seconds,
                "out": out,
                "up_to_date": up_to_date,
                "too_many_failed": too_many_failed,
                "jobs": jobs.len(),
                "jobs_run": jobs_run,
                "workers_seen": workers_seen,
                "train": trained.as_ref().map(|t| json!({
                    "model": out.join(leap_common::jobs::MODEL_WEIGHTS),
                    "mean_success": t.eval.get("mean_success"),
                    "per_operation": t.eval.get("per_operation"),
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
        if let Some(t) = &trained {
            leap_common::say!(
                "{}: trained and evaluated: mean success {} over {} operations -> {}",
                manifest.task,
                t.eval
                    .get("mean_success")
                    .and_then(serde_json::Value::as_f64)
                    .map_or("-".into(), |m| format!("{m:.3}")),
                t.eval
                    .get("per_operation")
                    .and_then(serde_json::Value::as_object)
                    .map_or(0, serde_json::Map::len),
                out.join("model").display()
            )?;
        }
    }
    if too_many_failed {
        bail!(
            "{}",
            failure_summary(&manifest, spec.max_failed_fraction, &out)
        );
    }
    Ok(())
}

/// The job file's name, for workers' messages.
fn job_name(args: &SubmitArgs) -> String {
    args.job
        .job
        .file_name()
        .map_or_else(|| "job.toml".into(), |n| n.to_string_lossy().into_owned())
}

/// `--workers`, checked against the endpoints: zero local workers needs a way
/// for others to join.
fn local_workers(args: &SubmitArgs) -> anyhow::Result<usize> {
    let open = !args.cluster.listen.is_empty() || !args.cluster.connect.is_empty();
    match args.workers {
        Some(0) if !open => bail!(
            "--workers 0 starts no local worker, and without --listen or --connect no other worker can join: give 1 or more, or add --listen tls/0.0.0.0:7447 with --tls FOLDER (or --insecure on a network you trust)"
        ),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// Why the build is refused although written: how many failed and why, most
/// common reasons first.
fn failure_summary(m: &Manifest, limit: f64, out: &Path) -> String {
    let c = &m.counts;
    let mut reasons: std::collections::BTreeMap<&str, u64> = std::collections::BTreeMap::new();
    for f in &m.failures {
        *reasons.entry(f.reason.as_str()).or_default() += 1;
    }
    let mut reasons: Vec<(&str, u64)> = reasons.into_iter().collect();
    reasons.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let top: Vec<String> = reasons
        .iter()
        .take(3)
        .map(|(r, n)| format!("{n} x {r}"))
        .collect();
    format!(
        "{} of {} demos failed ({:.1}%), more than dataset.max_failed_fraction = {limit}; the dataset in {} keeps them (success = false). Most common: {}. See `coordinator inspect {}`",
        c.failed,
        c.demos,
        100.0 * c.failed as f64 / c.demos.max(1) as f64,
        out.display(),
        top.join("; "),
        out.display()
    )
}
