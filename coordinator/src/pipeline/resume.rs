//! What a dataset folder already holds of a one-shot build: the jobs its
//! journal records whose files are intact, and whether its manifest vouches
//! for a complete dataset (then there is nothing to run).

use std::path::Path;

use anyhow::Context;
use leap_common::jobs::Job;
use leap_dataset::manifest::Manifest;
use leap_dataset::verify::{self, Depth};
use leap_protocol::messages::JobReport;

use crate::hub::journal::Journal;

/// A claimed folder's state at the start of a build.
pub struct Resume {
    /// The folder's journal, which the build goes on appending to.
    pub journal: Journal,
    /// Reports of jobs committed and intact, by job index.
    pub done: Vec<Option<JobReport>>,
    /// The manifest, where the dataset is complete and intact.
    pub complete: Option<Manifest>,
}

impl Resume {
    /// Reads `out`'s journal and manifest for the build `build_hash` of `jobs`.
    /// A manifest that vouches for files being rebuilt is removed first:
    /// readers trust it.
    pub fn read(out: &Path, jobs: &[Job], build_hash: &str) -> anyhow::Result<Resume> {
        let journal = Journal::open(out)?;
        // A job counts as done only if its recorded output is still intact.
        let done: Vec<_> = jobs.iter().map(|j| journal.done(out, j)).collect();
        let pending = done.iter().filter(|d| d.is_none()).count();
        let existing = match Manifest::read(out) {
            Ok(m) => m,
            Err(leap_dataset::DatasetError::Corrupt { path, reason, .. }) => {
                // Its advice is to run submit, which is what this is.
                tracing::warn!("{path} is corrupt ({reason}); rebuilding it");
                None
            }
            Err(e) => return Err(e.into()),
        };
        // Complete means: nothing to run, and every file the manifest vouches
        // for intact (the shards and state files were just checked above).
        let up_to_date = pending == 0
            && existing.as_ref().is_some_and(|m| {
                m.job_hash == build_hash && {
                    let problems = verify::verify(out, m, Depth::Checksums);
                    for p in &problems {
                        tracing::warn!("{p}; repairing it");
                    }
                    problems.is_empty()
                }
            });
        if pending > 0 && existing.is_some() {
            std::fs::remove_file(out.join("manifest.json")).with_context(|| {
                format!("cannot remove the stale {}/manifest.json", out.display())
            })?;
        }
        Ok(Resume {
            journal,
            done,
            complete: existing.filter(|_| up_to_date),
        })
    }
}
