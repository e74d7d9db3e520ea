//! Where committed jobs are recorded, after their outputs are durable (the
//! worker heard "accepted", taken for commit, already): a one-shot build's
//! journal in its dataset folder ([`Journal`], `.leap/journal`) or a
//! service's store (SQLite, `service::store_table::StoreTable`). Both keep
//! the last report of a job recorded twice, and both are held to that by one
//! test suite ([`suite`]).

use std::collections::HashMap;

use leap_common::jobs::{Job, JobId};
use leap_protocol::messages::JobReport;

use crate::hub::journal::Journal;

/// Whether `e` says a disk is full: SQLite's `SQLITE_FULL`, or `ENOSPC` from
/// a file write. A full disk is waited out (space may come back); other
/// errors stop what failed.
pub fn is_disk_full(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<rusqlite::Error>()
            .is_some_and(|r| r.sqlite_error_code() == Some(rusqlite::ErrorCode::DiskFull))
            || c.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.raw_os_error() == Some(nix::libc::ENOSPC))
    })
}

/// A build's record of committed jobs.
pub trait JobTable: Send + 'static {
    /// Records a batch of committed jobs, durably, before it returns.
    fn append(&mut self, batch: &[(Job, JobReport)]) -> anyhow::Result<()>;

    /// Every job recorded, with its last report: what a resumed build trusts.
    fn recorded(&self) -> anyhow::Result<HashMap<JobId, JobReport>>;
}

impl JobTable for Journal {
    fn append(&mut self, batch: &[(Job, JobReport)]) -> anyhow::Result<()> {
        let lines: Vec<(JobId, JobReport)> = batch
            .iter()
            .map(|(j, r)| (j.id.clone(), r.clone()))
            .collect();
        Journal::append(self, &lines)
    }

    fn recorded(&self) -> anyhow::Result<HashMap<JobId, JobReport>> {
        Ok(self.reports().clone())
    }
}

/// What every [`JobTable`] must do, run against each implementation with
/// `open`, which opens a fresh handle on the same storage each time.
#[cfg(test)]
pub(crate) fn suite(mut open: impl FnMut() -> Box<dyn JobTable>) {
    use leap_common::jobs::JobKind;
    use leap_dataset::manifest::Artifact;

    let job = |n: u64| Job {
        id: JobId(format!("job-{n}")),
        kind: JobKind::Noop { index: n },
        inputs: Vec::new(),
        output: format!("out/{n}.bin"),
    };
    let report = |n: u64, sha: &str| {
        let mut r = JobReport::empty(&job(n).id);
        r.state_config = Some(Artifact {
            path: format!("out/{n}.bin"),
            sha256: sha.to_string(),
        });
        r
    };
    let mut table = open();
    assert!(
        table.recorded().expect("reads").is_empty(),
        "a new table is empty"
    );
    table.append(&[]).expect("an empty batch is fine");
    table
        .append(&[(job(1), report(1, "a")), (job(2), report(2, "b"))])
        .expect("appends");
    drop(table);
    // What was appended is there for the next handle (a restarted build).
    let mut table = open();
    let recorded = table.recorded().expect("reads");
    assert_eq!(recorded.len(), 2);
    assert_eq!(recorded[&job(2).id], report(2, "b"));
    // A job committed again (a retried attempt): its last report counts.
    table
        .append(&[(job(2), report(2, "c")), (job(3), report(3, "d"))])
        .expect("appends");
    assert_eq!(table.recorded().expect("reads")[&job(2).id], report(2, "c"));
    drop(table);
    let recorded = open().recorded().expect("reads");
    assert_eq!(
        recorded,
        HashMap::from([
            (job(1).id, report(1, "a")),
            (job(2).id, report(2, "c")),
            (job(3).id, report(3, "d")),
        ])
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_journal_is_a_job_table() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::create_dir_all(dir.path().join(".leap")).expect("mkdir");
        suite(|| Box::new(Journal::open(dir.path()).expect("opens")));
    }

    #[test]
    fn the_service_store_is_a_job_table() {
        use crate::service::store::Store;
        use crate::service::store_table::StoreTable;
        let dir = tempfile::tempdir().expect("temp dir");
        suite(|| {
            Box::new(StoreTable::new(
                Store::open(dir.path()).expect("opens"),
                "river-v1",
            ))
        });
    }
}
