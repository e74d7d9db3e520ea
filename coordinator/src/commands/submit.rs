//! `coordinator submit`: builds a dataset from a job file on local workers.
//!
//! Everything that can refuse the job (the file, its scene and assets, the
//! plan, the build's size) runs before the dataset folder is touched, so a
//! refused job writes nothing.

use std::collections::{BTreeMap, HashMap};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use leap_common::job::JobFile;
use leap_common::jobs::{Job, JobKind};
use leap_dataset::manifest::Manifest;
use leap_dataset::verify::{self, Depth};
use leap_sim::runner::Simulator;
use leap_worker::run_job::{JobContext, JobReport};
use serde_json::json;

use crate::build::executor::{Executor, LocalExecutor};
use crate::build::table::JobTable;
use crate::build::{expand, finalize, folder};
use crate::cli::SubmitArgs;

/// Progress of one stage: a bar on a terminal, plain `progress:` lines otherwise.
struct Progress {
    bar: ProgressBar,
    plain: bool,
    stage: &'static str,
    unit: &'static str,
    total: u64,
    done: AtomicU64,
}

impl Progress {
    fn new(stage: &'static str, unit: &'static str, total: u64) -> Progress {
        let plain = !std::io::stderr().is_terminal();
        let bar = if plain {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
        } else {
            let bar = ProgressBar::new(total);
            let template = format!(
                "{stage} {{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {unit} ({{per_sec}}, eta {{eta}})"
            );
            if let Ok(style) = ProgressStyle::with_template(&template) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        };
        if plain && total > 0 {
            eprintln!("progress: {stage} 0/{total} {unit}");
        }
        Progress {
            bar,
            plain,
            stage,
            unit,
            total,
            done: AtomicU64::new(0),
        }
    }

    fn tick(&self) {
        let n = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        self.bar.inc(1);
        // Plain mode: a line per 10% of the stage.
        if self.plain && self.total > 0 && (n * 10 / self.total) != ((n - 1) * 10 / self.total) {
            eprintln!("progress: {} {n}/{} {}", self.stage, self.total, self.unit);
        }
    }
}

/// Builds (or resumes, or repairs) the dataset.
pub fn run(args: &SubmitArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    let identity = job.identity()?;
    let sim = Simulator::new(&job)?;
    let smsl = &sim.machine;
    expand::check_size(&job, smsl)?;
    let spec = &job.spec.dataset;
    let jobs = expand::expand(&identity.jobs, smsl, spec);
    let out: PathBuf = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("datasets").join(&smsl.task));

    let claim = folder::claim(&out, &job, &identity)?;
    folder::remove_stale_temporaries(&out, &claim)?;
    let smsl_bytes = serde_json::to_vec(smsl)?;
    let smsl_path = out.join("smsl.json");
    if std::fs::read(&smsl_path).ok().as_deref() != Some(smsl_bytes.as_slice()) {
        leap_dataset::atomic::write(&smsl_path, &smsl_bytes)
            .with_context(|| format!("cannot write {}", smsl_path.display()))?;
    }

    let table = JobTable::new(&out);
    let index_of: HashMap<_, _> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.id.clone(), i))
        .collect();
    // A job counts as done only if its recorded output is still intact.
    let mut reports: Vec<Option<JobReport>> = jobs.iter().map(|j| table.done(&out, j)).collect();
    let pending: Vec<usize> = (0..jobs.len()).filter(|&i| reports[i].is_none()).collect();
    let existing = match Manifest::read(&out) {
        Ok(m) => m,
        Err(e @ leap_dataset::DatasetError::Corrupt { .. }) => {
            tracing::warn!("{e}; rebuilding it");
            None
        }
        Err(e) => return Err(e.into()),
    };
    // Complete means: nothing to run, and every file the manifest vouches for
    // intact (the shards and state files were just checked by the job table).
    let up_to_date = pending.is_empty()
        && existing.as_ref().is_some_and(|m| {
            m.job_hash == identity.build && {
                let problems = verify::verify(&out, m, Depth::Checksums);
                for p in &problems {
                    tracing::warn!("{p}; repairing it");
                }
                problems.is_empty()
            }
        });

    let manifest = if up_to_date {
        existing.context("the manifest vanished")?
    } else {
        run_pending(
            args,
            &sim,
            &job,
            &out,
            &jobs,
            &pending,
            &index_of,
            &table,
            &mut reports,
        )?;
        let reports: Vec<JobReport> = reports
            .into_iter()
            .map(|r| r.context("a job left no report"))
            .collect::<anyhow::Result<_>>()?;
        finalize::finalize(&out, &job, &identity.build, smsl, &jobs, &reports)?
    };
    drop(claim);

    let seconds = started.elapsed().as_secs_f64();
    let c = &manifest.counts;
    let too_many_failed = c.failed as f64 > spec.max_failed_fraction * c.demos as f64;
    if args.json {
        crate::say!(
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
            })
        )?;
    } else {
        let verb = if up_to_date {
            "already complete"
        } else {
            "built"
        };
        crate::say!(
            "{}: {verb}: {} demos ({} failed) in {} shards, {:.1} MB, {seconds:.1} s -> {}",
            manifest.task,
            c.demos,
            c.failed,
            c.shards,
            c.bytes as f64 / 1e6,
            out.display()
        )?;
    }
    if too_many_failed {
        bail!(
            "{}",
            failure_summary(&manifest, spec.max_failed_fraction, &out)
        );
    }
    Ok(())
}

/// Runs the jobs not yet done, stage 1 first: every demo job reads its seed's
/// state configurations.
#[allow(clippy::too_many_arguments)]
fn run_pending(
    args: &SubmitArgs,
    sim: &Simulator,
    job: &JobFile,
    out: &Path,
    jobs: &[Job],
    pending: &[usize],
    index_of: &HashMap<leap_common::jobs::JobId, usize>,
    table: &JobTable,
    reports: &mut [Option<JobReport>],
) -> anyhow::Result<()> {
    let spec = &job.spec.dataset;
    let tasks = finalize::tasks(&sim.machine);
    let executor = LocalExecutor {
        workers: args.workers.unwrap_or_else(default_workers),
    };
    let (stage1, stage2): (Vec<Job>, Vec<Job>) = pending
        .iter()
        .map(|&i| jobs[i].clone())
        .partition(|j| matches!(j.kind, JobKind::StateConfigs { .. }));
    let demos: u64 = stage2
        .iter()
        .map(|j| match j.kind {
            JobKind::Demos { count, .. } => u64::from(count),
            JobKind::StateConfigs { .. } => 0,
        })
        .sum();
    let stages = [
        (
            true,
            stage1.as_slice(),
            "stage 1/2: state configurations",
            "seeds",
            stage1.len() as u64,
        ),
        (false, stage2.as_slice(), "stage 2/2: demos", "demos", demos),
    ];
    for (is_stage1, batch, stage, unit, total) in stages {
        if batch.is_empty() {
            continue;
        }
        let progress = Progress::new(stage, unit, total);
        let on_demo = || progress.tick();
        let ctx = JobContext {
            sim,
            spec,
            dir: out,
            tasks: &tasks,
            on_demo: &on_demo,
        };
        let mut record = |j: &Job, report: JobReport| -> anyhow::Result<()> {
            table.record(j, &report)?;
            if is_stage1 {
                progress.tick();
            }
            let i = *index_of.get(&j.id).context("a report for an unknown job")?;
            reports[i] = Some(report);
            Ok(())
        };
        executor.run(&ctx, batch, &mut record)?;
        progress.bar.finish_and_clear();
    }
    Ok(())
}

/// Why the build is refused although written: how many failed and why, most
/// common reasons first.
fn failure_summary(m: &Manifest, limit: f64, out: &Path) -> String {
    let c = &m.counts;
    let mut reasons: BTreeMap<&str, u64> = BTreeMap::new();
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

fn default_workers() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
