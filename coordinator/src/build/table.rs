//! The job table of a build: which jobs are done, kept as one report file per job
//! under `.leap/reports/` in the dataset folder. A report is written (atomically)
//! only after the job's output was committed, so a crash at any moment leaves
//! either a finished job or one that will run again; never half of one.

use std::path::{Path, PathBuf};

use anyhow::Context;
use leap_common::jobs::Job;
use leap_dataset::shard::sha256_hex;
use leap_worker::run_job::JobReport;

/// The file-backed job table of one dataset folder.
pub struct JobTable {
    dir: PathBuf,
}

impl JobTable {
    /// The table of dataset folder `dataset`.
    pub fn new(dataset: &Path) -> JobTable {
        JobTable {
            dir: dataset.join(".leap/reports"),
        }
    }

    fn path(&self, job: &Job) -> PathBuf {
        self.dir.join(format!("{}.json", job.id))
    }

    /// The report of a finished job whose output is still intact, if any.
    pub fn done(&self, dataset: &Path, job: &Job) -> Option<JobReport> {
        let bytes = std::fs::read(self.path(job)).ok()?;
        let report: JobReport = serde_json::from_slice(&bytes).ok()?;
        let expected = report
            .shard
            .as_ref()
            .map(|s| s.sha256.clone())
            .or_else(|| report.state_config.as_ref().map(|a| a.sha256.clone()))?;
        let output = std::fs::read(dataset.join(&job.output)).ok()?;
        (sha256_hex(&output) == expected).then_some(report)
    }

    /// Records a finished job.
    pub fn record(&self, job: &Job, report: &JobReport) -> anyhow::Result<()> {
        let path = self.path(job);
        leap_dataset::atomic::write(&path, &serde_json::to_vec(report)?)
            .with_context(|| format!("cannot write {}", path.display()))
    }
}
