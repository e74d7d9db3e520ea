//! Turning a submitted job file into a servable build, off the event loop:
//! the checks both hosts run ([`crate::pipeline::check`]), the version
//! folder with `job.toml` and `smsl.json`, and the jobs already done: this build's own (a restarted service) and every
//! job an earlier version committed under the same id, hard-linked in.
//!
//! Hard links, not a content-addressed store: each version folder stays a
//! plain, self-contained LeRobot dataset that any tool reads and that can be
//! deleted on its own, while a reused shard costs no space. Links need the
//! versions on one filesystem (they are: all under `--data`); where linking
//! fails the file is copied. Committed outputs are never rewritten in place
//! (every write is a new file renamed over the path), so a link never sees
//! another version's later change.

use std::path::{Path, PathBuf};

use anyhow::Context;
use leap_common::jobs::JobKind;
use leap_protocol::messages::{Asset, JobReport};

use crate::hub::build_run::BuildPlan;
use crate::pipeline::check::{self, Checked, PlanLimits};
use crate::pipeline::intact::intact;
use crate::service::store::{BuildRow, JobRow, Store};

/// A build ready for the hub.
pub struct Prepared {
    /// What the hub serves.
    pub plan: BuildPlan,
    /// The checked job file.
    pub checked: Checked,
    /// Its version folder.
    pub dir: PathBuf,
    /// Jobs linked from earlier versions by this preparation.
    pub reused: u64,
    /// Demos in all.
    pub demos: u64,
}

/// Prepares the build of `row` into its folder: plan files, done and reused
/// jobs (recorded in the store before the build is served).
pub fn prepare(
    store: &mut Store,
    row: &BuildRow,
    assets: Vec<Asset>,
    limits: PlanLimits,
) -> anyhow::Result<Prepared> {
    let (build, dir, priority) = (&row.id, row.dir.as_path(), row.priority);
    let (job_name, job_text) = (row.job_name.as_str(), row.job_text.as_str());
    let checked = check::check_within(job_name, job_text, &assets, limits)?;
    for warning in &checked.warnings {
        tracing::warn!(build = %build, "{job_name}: {warning}");
    }
    let jobs = checked.jobs();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    write_if_changed(&dir.join("job.toml"), job_text.as_bytes())?;
    write_if_changed(&dir.join("smsl.json"), &serde_json::to_vec(&checked.smsl)?)?;

    let own = store.jobs_of(build)?;
    let mut done: Vec<Option<JobReport>> = Vec::with_capacity(jobs.len());
    let mut linked = Vec::new();
    for job in &jobs {
        // This build's own commit (a restart), if its files are intact.
        if let Some(row) = own.get(&job.id)
            && intact(dir, &job.output, &row.report)
        {
            done.push(Some(row.report.clone()));
            continue;
        }
        let mut found = None;
        if !matches!(job.kind, JobKind::Noop { .. }) {
            for (other, row) in store.outputs_of(&job.id, build)? {
                if intact(&other, &row.output, &row.report)
                    && link_all(&other, &row.output, dir, &job.output, &row.report)?
                {
                    found = Some(row.report);
                    break;
                }
            }
        }
        if let Some(report) = &found {
            linked.push(JobRow {
                job: job.id.clone(),
                output: job.output.clone(),
                report: report.clone(),
                reused: true,
            });
        }
        done.push(found);
    }
    store.append_jobs(build, &linked)?;
    let plan = checked.build_plan(build.clone(), job_name.to_string(), jobs, done, priority);
    let demos = plan.units.iter().sum();
    Ok(Prepared {
        plan,
        checked,
        dir: dir.to_path_buf(),
        reused: linked.len() as u64,
        demos,
    })
}

/// Links every file `report` vouches for from the version in `from_dir`
/// into `to_dir` (the output from `from_output` to `to_output`); whether all
/// of them could be.
fn link_all(
    from_dir: &Path,
    from_output: &str,
    to_dir: &Path,
    to_output: &str,
    report: &JobReport,
) -> anyhow::Result<bool> {
    for (path, _) in report.written(from_output) {
        let to = if path == from_output {
            to_output
        } else {
            &path
        };
        if !link(&from_dir.join(&path), &to_dir.join(to))? {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Hard-links `from` to `to` (a copy where links cannot be made); whether it worked.
fn link(from: &Path, to: &Path) -> anyhow::Result<bool> {
    if let Some(parent) = to.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    if std::fs::symlink_metadata(to).is_ok() {
        std::fs::remove_file(to).with_context(|| format!("cannot replace {}", to.display()))?;
    }
    match std::fs::hard_link(from, to) {
        Ok(()) => Ok(true),
        Err(e) => {
            tracing::debug!("cannot link {} ({e}); copying it", from.display());
            let bytes = match std::fs::read(from) {
                Ok(b) => b,
                Err(_) => return Ok(false),
            };
            leap_dataset::atomic::write(to, &bytes)
                .with_context(|| format!("cannot write {}", to.display()))?;
            Ok(true)
        }
    }
}

fn write_if_changed(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    leap_dataset::atomic::write_if_changed(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}
