//! A served build's end, the same on both hosts: its committed reports
//! finalized into the dataset ([`crate::pipeline::finalize`]), or why not;
//! then the job file's own bar on failed demos. Each way a build ends is a
//! [`BuildFailure`]; the service records its `Display`, the one-shot
//! `submit` says [`BuildFailure::in_folder`], which names the folder.

use std::path::Path;

use leap_dataset::manifest::Manifest;
use leap_protocol::messages::JobReport;

use crate::hub::build_run::BuildOutcome;
use crate::pipeline::check::Checked;
use crate::pipeline::finalize;

/// Why a build did not give a dataset to use.
#[derive(Debug, thiserror::Error)]
pub enum BuildFailure {
    /// Outputs could not be committed (a full disk).
    #[error("{0}")]
    Commit(String),
    /// Jobs failed for good.
    #[error("{} of {jobs} jobs failed; submit again to retry them (the others are reused)", failed.len())]
    JobsFailed {
        /// Each failed job: its id, output, tries and last error.
        failed: Vec<String>,
        /// Jobs in all.
        jobs: usize,
        /// Jobs committed.
        committed: usize,
    },
    /// The dataset could not be finalized.
    #[error("cannot finalize: {0:#}")]
    Finalize(anyhow::Error),
    /// More demos failed than the job file allows.
    #[error(
        "{failed} of {demos} demos failed, more than dataset.max_failed_fraction = {max}; the version is kept but not made latest"
    )]
    TooManyDemosFailed {
        /// Demos failed.
        failed: u64,
        /// Demos in all.
        demos: u64,
        /// `dataset.max_failed_fraction`.
        max: f64,
        /// The most common reasons, as `N x reason`.
        common: Vec<String>,
    },
    /// The training step failed, or its evaluation cannot be read.
    #[error("{0}")]
    Training(String),
}

impl BuildFailure {
    /// The failure as the one-shot `submit` says it: what is kept in `out`
    /// and how to go on.
    pub fn in_folder(&self, out: &Path) -> String {
        let out = out.display();
        match self {
            BuildFailure::Commit(why) => format!(
                "{why}; what is committed stays in {out}: run the same submit again to go on"
            ),
            BuildFailure::JobsFailed {
                failed,
                jobs,
                committed,
            } => format!(
                "{} of {jobs} jobs failed:\n  {}\nthe other {committed} jobs are committed in {out}; run the same submit again to retry the failed ones",
                failed.len(),
                failed.join("\n  ")
            ),
            BuildFailure::Finalize(e) => format!("{e:#}"),
            BuildFailure::TooManyDemosFailed {
                failed,
                demos,
                max,
                common,
            } => format!(
                "{failed} of {demos} demos failed ({:.1}%), more than dataset.max_failed_fraction = {max}; the dataset in {out} keeps them (success = false). Most common: {}. See `coordinator inspect {out}`",
                100.0 * *failed as f64 / (*demos).max(1) as f64,
                common.join("; "),
            ),
            BuildFailure::Training(why) => why.clone(),
        }
    }
}

/// Finalizes the dataset in `dir` from what the hub committed, or says why
/// it cannot be (the failed jobs themselves are in the build's events).
pub fn finish(
    dir: &Path,
    checked: &Checked,
    served: BuildOutcome,
) -> Result<Manifest, BuildFailure> {
    if let Some(fatal) = served.fatal {
        return Err(BuildFailure::Commit(fatal));
    }
    if !served.failures.is_empty() {
        return Err(BuildFailure::JobsFailed {
            failed: served
                .failures
                .iter()
                .map(|(j, f)| {
                    format!(
                        "job {} ({}) after {} tries: {}",
                        j.id, j.output, f.tries, f.error
                    )
                })
                .collect(),
            jobs: served.jobs.len(),
            committed: served.reports.iter().filter(|r| r.is_some()).count(),
        });
    }
    let reports: Vec<JobReport> = served
        .reports
        .into_iter()
        .collect::<Option<_>>()
        .ok_or_else(|| BuildFailure::Finalize(anyhow::anyhow!("a job left no report")))?;
    finalize::finalize(
        dir,
        &checked.job,
        &checked.identity.build,
        &checked.smsl,
        &served.jobs,
        &reports,
    )
    .map_err(BuildFailure::Finalize)
}

/// The job file's bar on failed demos (`dataset.max_failed_fraction`): a
/// dataset over it is kept, but not used (trained on, made `latest`).
pub fn within_bar(manifest: &Manifest, checked: &Checked) -> Result<(), BuildFailure> {
    let spec = &checked.job.spec.dataset;
    let c = &manifest.counts;
    if !spec.too_many_failed(c.failed, c.demos) {
        return Ok(());
    }
    let mut reasons: std::collections::BTreeMap<&str, u64> = std::collections::BTreeMap::new();
    for f in &manifest.failures {
        *reasons.entry(f.reason.as_str()).or_default() += 1;
    }
    let mut reasons: Vec<(&str, u64)> = reasons.into_iter().collect();
    reasons.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    Err(BuildFailure::TooManyDemosFailed {
        failed: c.failed,
        demos: c.demos,
        max: spec.max_failed_fraction,
        common: reasons
            .iter()
            .take(3)
            .map(|(r, n)| format!("{n} x {r}"))
            .collect(),
    })
}
