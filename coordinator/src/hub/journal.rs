//! The job table of a build: an append-only journal (`.leap/journal`) of
//! finished jobs, one JSON line each: `{"job": ID, "report": {...}}`.
//!
//! Durability is ordered: a batch's outputs are written and synced first, then
//! its lines are appended and synced once for the whole batch (what makes
//! thousands of commits a second possible). A crash at any moment leaves each
//! job recorded with its output intact, or not recorded (it runs again). A torn
//! last line, from a crash mid-append, is ignored and terminated before the
//! next append.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use leap_common::jobs::{Job, JobId};
use leap_protocol::messages::JobReport;
use serde::{Deserialize, Serialize};

use crate::pipeline::intact::intact;

#[derive(Serialize, Deserialize)]
struct Line {
    job: JobId,
    report: JobReport,
}

/// The journal of one dataset folder.
pub struct Journal {
    path: PathBuf,
    file: File,
    reports: HashMap<JobId, JobReport>,
}

impl Journal {
    /// Opens (or creates) `dataset/.leap/journal` and reads what it records.
    pub fn open(dataset: &Path) -> anyhow::Result<Journal> {
        let path = dataset.join(".leap/journal");
        let mut reports = HashMap::new();
        let mut torn = false;
        match File::open(&path) {
            Ok(f) => {
                let mut reader = BufReader::new(f);
                let mut line = Vec::new();
                loop {
                    line.clear();
                    let n = reader
                        .read_until(b'\n', &mut line)
                        .with_context(|| format!("cannot read {}", path.display()))?;
                    if n == 0 {
                        break;
                    }
                    torn = line.last() != Some(&b'\n');
                    match serde_json::from_slice::<Line>(&line) {
                        Ok(l) => {
                            reports.insert(l.job, l.report);
                        }
                        Err(e) => tracing::warn!(
                            "{}: skipping an unreadable line ({e}); its job runs again",
                            path.display()
                        ),
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        }
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        if torn {
            file.write_all(b"\n")
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        Ok(Journal {
            path,
            file,
            reports,
        })
    }

    /// The report of a finished job whose output is still intact, if any.
    pub fn done(&self, dataset: &Path, job: &Job) -> Option<JobReport> {
        let report = self.reports.get(&job.id)?;
        intact(dataset, &job.output, report).then(|| report.clone())
    }

    /// Every job recorded, with its last report (intact or not).
    pub fn reports(&self) -> &HashMap<JobId, JobReport> {
        &self.reports
    }

    /// Records finished jobs (whose outputs are already durable), synced once.
    pub fn append(&mut self, batch: &[(JobId, JobReport)]) -> anyhow::Result<()> {
        if batch.is_empty() {
            return Ok(());
        }
        let mut text = Vec::new();
        for (job, report) in batch {
            serde_json::to_writer(
                &mut text,
                &Line {
                    job: job.clone(),
                    report: report.clone(),
                },
            )?;
            text.push(b'\n');
        }
        self.file
            .write_all(&text)
            .and_then(|()| self.file.sync_data())
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        for (job, report) in batch {
            self.reports.insert(job.clone(), report.clone());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(id: &str) -> JobReport {
        JobReport::empty(&JobId(id.into()))
    }

    #[test]
    fn records_survive_reopening_and_a_torn_line() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::create_dir_all(dir.path().join(".leap")).expect("mkdir");
        let mut j = Journal::open(dir.path()).expect("opens");
        j.append(&[
            (JobId("a".into()), report("a")),
            (JobId("b".into()), report("b")),
        ])
        .expect("appends");
        drop(j);
        // A crash mid-append leaves half a line.
        let path = dir.path().join(".leap/journal");
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .expect("open");
        f.write_all(b"{\"job\":\"c\",\"rep").expect("torn");
        drop(f);
        let mut j = Journal::open(dir.path()).expect("reopens");
        assert_eq!(j.reports.len(), 2);
        j.append(&[(JobId("d".into()), report("d"))])
            .expect("appends");
        let j = Journal::open(dir.path()).expect("reopens");
        let mut ids: Vec<&str> = j.reports.keys().map(|k| k.0.as_str()).collect();
        ids.sort();
        assert_eq!(ids, ["a", "b", "d"]);
    }
}
