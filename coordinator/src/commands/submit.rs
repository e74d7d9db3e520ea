//! `coordinator submit`: builds a dataset from a job file on local workers.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use leap_common::job::JobFile;
use leap_common::jobs::{JobKind, job_hash};
use leap_dataset::manifest::Manifest;
use leap_sim::runner::Simulator;
use leap_worker::run_job::{JobContext, JobReport};
use serde_json::json;

use crate::build::executor::{Executor, LocalExecutor};
use crate::build::table::JobTable;
use crate::build::{expand, finalize};
use crate::cli::SubmitArgs;

/// Progress shown as a bar on a terminal, as plain lines otherwise.
struct Progress {
    bar: ProgressBar,
    plain: bool,
    total: u64,
    done: AtomicU64,
}

impl Progress {
    fn new(total: u64) -> Progress {
        let plain = !std::io::stderr().is_terminal();
        let bar = if plain {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
        } else {
            let bar = ProgressBar::new(total);
            if let Ok(style) = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} {msg} (eta {eta})",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        };
        Progress {
            bar,
            plain,
            total,
            done: AtomicU64::new(0),
        }
    }

    fn tick(&self, what: &str) {
        let n = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        self.bar.inc(1);
        // Plain mode: a line per 10% of the work.
        if self.plain && self.total > 0 && (n * 10 / self.total) != ((n - 1) * 10 / self.total) {
            eprintln!(
                "progress: {n}/{} (demos and state configurations; last: {what})",
                self.total
            );
        }
    }
}

/// Builds (or resumes) the dataset.
pub fn run(args: &SubmitArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    let hash = job_hash(&job.text);
    let sim = Simulator::new(&job)?;
    let smsl = &sim.machine;
    let out: PathBuf = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("datasets").join(&smsl.task));
    claim_folder(&out, &job.text, &hash)?;
    // One build per folder at a time; the lock goes with the process, even on SIGKILL.
    let _lock = lock_folder(&out)?;
    remove_stale_temporaries(&out)?;
    leap_dataset::atomic::write(&out.join("smsl.json"), &serde_json::to_vec(smsl)?)
        .with_context(|| format!("cannot write {}", out.display()))?;

    let spec = &job.spec.dataset;
    let jobs = expand::expand(&hash, smsl, spec);
    let table = JobTable::new(&out);
    let index_of: std::collections::HashMap<_, _> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| (j.id.clone(), i))
        .collect();
    let mut reports: Vec<Option<JobReport>> = jobs.iter().map(|j| table.done(&out, j)).collect();
    let pending: Vec<usize> = (0..jobs.len()).filter(|&i| reports[i].is_none()).collect();
    let existing = Manifest::read(&out)?;
    let up_to_date = pending.is_empty() && existing.as_ref().is_some_and(|m| m.job_hash == hash);

    let manifest = if up_to_date {
        existing.context("the manifest vanished")?
    } else {
        let units: u64 = pending
            .iter()
            .map(|&i| match jobs[i].kind {
                JobKind::StateConfigs { .. } => 1,
                JobKind::Demos { count, .. } => u64::from(count),
            })
            .sum();
        let progress = Progress::new(units);
        progress.bar.set_message("demos");
        let tasks = finalize::tasks(smsl);
        let on_demo = || progress.tick("demos");
        let ctx = JobContext {
            sim: &sim,
            spec,
            dir: &out,
            tasks: &tasks,
            on_demo: &on_demo,
        };
        let executor = LocalExecutor {
            workers: args.workers.unwrap_or_else(default_workers),
        };
        // Stage 1 before stage 2: every demo job reads its seed's state configurations.
        for stage in [true, false] {
            let batch: Vec<_> = pending
                .iter()
                .filter(|&&i| matches!(jobs[i].kind, JobKind::StateConfigs { .. }) == stage)
                .map(|&i| jobs[i].clone())
                .collect();
            let mut record =
                |j: &leap_common::jobs::Job, report: JobReport| -> anyhow::Result<()> {
                    table.record(j, &report)?;
                    if stage {
                        progress.tick("state configurations");
                    }
                    let i = *index_of.get(&j.id).context("a report for an unknown job")?;
                    reports[i] = Some(report);
                    Ok(())
                };
            executor.run(&ctx, &batch, &mut record)?;
        }
        progress.bar.finish_and_clear();
        let reports: Vec<JobReport> = reports
            .into_iter()
            .map(|r| r.context("a job left no report"))
            .collect::<anyhow::Result<_>>()?;
        finalize::finalize(&out, &job, &hash, smsl, &jobs, &reports)?
    };

    let seconds = started.elapsed().as_secs_f64();
    let c = &manifest.counts;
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
    Ok(())
}

/// Takes the folder's build lock (`.leap/lock`), released when the file closes.
fn lock_folder(out: &Path) -> anyhow::Result<std::fs::File> {
    let path = out.join(".leap/lock");
    std::fs::create_dir_all(out.join(".leap"))
        .with_context(|| format!("cannot create {}", out.display()))?;
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => {
            bail!(
                "another `coordinator submit` is building {}; wait for it or use another --out",
                out.display()
            )
        }
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
}

/// Removes temporary files a killed build left behind (`.NAME.tmp-PID`, see
/// `leap_dataset::atomic`); safe because this process holds the folder's lock.
fn remove_stale_temporaries(out: &Path) -> anyhow::Result<()> {
    let mut dirs = vec![out.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        for entry in
            std::fs::read_dir(&dir).with_context(|| format!("cannot list {}", dir.display()))?
        {
            let path = entry?.path();
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if path.is_dir() {
                dirs.push(path);
            } else if name.starts_with('.') && name.contains(".tmp-") {
                tracing::warn!("removing {} left by an interrupted build", path.display());
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
            }
        }
    }
    Ok(())
}

fn default_workers() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Makes `out` this job's folder: new, or already holding the same job file.
fn claim_folder(out: &Path, text: &str, hash: &str) -> anyhow::Result<()> {
    let job_copy = out.join("job.toml");
    match std::fs::read_to_string(&job_copy) {
        Ok(existing) if job_hash(&existing) == hash => Ok(()),
        Ok(_) => bail!(
            "{} holds a dataset of another job file (or other --set values); pass another --out or remove it",
            out.display()
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if out.exists()
                && std::fs::read_dir(out)
                    .map(|mut d| d.next().is_some())
                    .unwrap_or(false)
            {
                bail!(
                    "{} exists and is not a leap dataset; pass another --out",
                    out.display()
                );
            }
            leap_dataset::atomic::write(&job_copy, text.as_bytes())
                .with_context(|| format!("cannot write {}", job_copy.display()))
        }
        Err(e) => Err(e).with_context(|| format!("cannot read {}", job_copy.display())),
    }
}
