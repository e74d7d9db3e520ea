//! The service's [`JobTable`]: a committed job goes into the store, in the
//! committer's batch transaction (the one-off build's table is
//! [`crate::hub::journal::Journal`]; one test suite runs both).

use std::collections::HashMap;

use leap_common::jobs::{Job, JobId};
use leap_protocol::messages::JobReport;

use crate::hub::job_table::JobTable;
use crate::service::store::{JobRow, Store};

/// A committed job goes into the store, in the committer's batch transaction.
pub struct StoreTable {
    store: Store,
    build: String,
}

impl StoreTable {
    /// Records `build`'s committed jobs through `store`.
    pub fn new(store: Store, build: &str) -> StoreTable {
        StoreTable {
            store,
            build: build.to_string(),
        }
    }
}

impl JobTable for StoreTable {
    fn append(&mut self, batch: &[(Job, JobReport)]) -> anyhow::Result<()> {
        let rows: Vec<JobRow> = batch
            .iter()
            .map(|(j, r)| JobRow {
                job: j.id.clone(),
                output: j.output.clone(),
                report: r.clone(),
                reused: false,
            })
            .collect();
        self.store.append_jobs(&self.build, &rows)
    }

    fn recorded(&self) -> anyhow::Result<HashMap<JobId, JobReport>> {
        Ok(self
            .store
            .jobs_of(&self.build)?
            .into_iter()
            .map(|(id, row)| (id, row.report))
            .collect())
    }
}
