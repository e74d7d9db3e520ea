//! The commit pipeline, on its own thread: a worker's outputs are checked
//! against their reports, written atomically (extra files first, the job's
//! output last: it marks the job written), and recorded in the build's
//! [`JobTable`] a batch at a time with one sync. The worker heard "accepted"
//! before (taken for commit, docs/protocol.md): an output that fails here is
//! refused after all and its job runs again, so the worker never waits on a
//! disk.

use std::path::Path;
use std::sync::mpsc as std_mpsc;

use leap_common::jobs::{Job, JobKind};
use leap_protocol::build_id::BuildId;
use leap_protocol::messages::{JobOutput, JobReport};
use tokio::sync::mpsc;

use crate::hub::job_table::JobTable;

/// How often a commit that found its table's disk full tries again.
const DISK_FULL_RETRY: std::time::Duration = std::time::Duration::from_secs(1);

/// A result on its way to durable storage.
pub struct CommitRequest {
    /// The job's index in the build.
    pub index: usize,
    /// The attempt that produced it.
    pub attempt: u64,
    /// The job.
    pub job: Job,
    /// What the worker sent.
    pub output: JobOutput,
}

/// What became of a [`CommitRequest`].
#[derive(Debug)]
pub enum Committed {
    /// Written and recorded.
    Done {
        /// The job's index.
        index: usize,
        /// Its report, as recorded.
        report: Box<JobReport>,
    },
    /// Refused by [`check`]: the attempt's job runs again.
    Rejected {
        /// The attempt.
        attempt: u64,
        /// Why.
        why: String,
    },
    /// A write or the record failed (a full disk): the build stops, nothing
    /// of the batch is recorded, so a later run does it again.
    Fatal(String),
}

/// Checks, writes and journals outputs, a batch at a time, off the event loop.
pub fn commit_loop(
    build: &BuildId,
    dir: &Path,
    mut table: Box<dyn JobTable>,
    requests: &std_mpsc::Receiver<CommitRequest>,
    results: &mpsc::UnboundedSender<(BuildId, Committed)>,
) {
    let send = |c: Committed| {
        let _ = results.send((build.clone(), c));
    };
    while let Ok(first) = requests.recv() {
        let mut batch = vec![first];
        while batch.len() < 512 {
            match requests.try_recv() {
                Ok(r) => batch.push(r),
                Err(_) => break,
            }
        }
        let mut records = Vec::new();
        let mut done = Vec::new();
        for r in batch {
            if let Err(why) = check(&r) {
                send(Committed::Rejected {
                    attempt: r.attempt,
                    why,
                });
                continue;
            }
            // A write that fails (a full disk) stops the build: nothing is recorded
            // for it, so a later run starts it again.
            if !r.output.bytes.is_empty() || r.output.report.expected_output().is_some() {
                // The extra files first: the job's output is what marks it written.
                let files = r
                    .output
                    .extra
                    .iter()
                    .map(|a| (a.path.as_str(), &a.bytes))
                    .chain([(r.job.output.as_str(), &r.output.bytes)]);
                for (file, bytes) in files {
                    let path = dir.join(file);
                    if let Err(e) = leap_dataset::atomic::write(&path, bytes) {
                        send(Committed::Fatal(format!(
                            "cannot write {}: {e}",
                            path.display()
                        )));
                        return;
                    }
                }
            }
            records.push((r.job.clone(), r.output.report.clone()));
            done.push((r.index, r.output.report));
        }
        // A full disk under the table (a service's --state) is waited out:
        // the outputs are written, and the workers' results queue meanwhile.
        let mut waiting = false;
        loop {
            match table.append(&records) {
                Ok(()) => break,
                Err(e) if crate::hub::job_table::is_disk_full(&e) => {
                    if !waiting {
                        tracing::error!("cannot record committed jobs ({e:#}); waiting for space");
                        waiting = true;
                    }
                    std::thread::sleep(DISK_FULL_RETRY);
                }
                Err(e) => {
                    send(Committed::Fatal(format!("{e:#}")));
                    return;
                }
            }
        }
        if waiting {
            tracing::warn!("space again: committed jobs recorded");
        }
        for (index, report) in done {
            send(Committed::Done {
                index,
                report: Box::new(report),
            });
        }
    }
}

/// An output is committed only if its bytes are what its report says they are.
fn check(r: &CommitRequest) -> Result<(), String> {
    let report = &r.output.report;
    if report.job != r.job.id {
        return Err(format!("the report names job {}", report.job));
    }
    match (&r.job.kind, report.expected_output()) {
        (JobKind::Noop { .. }, None) if r.output.bytes.is_empty() => return Ok(()),
        (JobKind::Noop { .. }, _) => return Err("a no-op job sent an output".into()),
        (_, None) => return Err("the report lists no output".into()),
        (_, Some((sha, size))) => {
            if let Some(size) = size
                && size != r.output.bytes.len() as u64
            {
                return Err(format!(
                    "the output has {} bytes, its report says {size} (truncated?)",
                    r.output.bytes.len()
                ));
            }
            if leap_dataset::shard::sha256_hex(&r.output.bytes) != sha {
                return Err("the output's SHA-256 differs from its report's".into());
            }
        }
    }
    check_extra(r)
}

/// A train or eval job's other files: each one its report lists, with the
/// bytes it vouches for, inside the model folder.
fn check_extra(r: &CommitRequest) -> Result<(), String> {
    let listed = r.output.report.files.get(1..).unwrap_or_default();
    if listed.len() != r.output.extra.len() {
        return Err(format!(
            "the report lists {} extra files, {} arrived",
            listed.len(),
            r.output.extra.len()
        ));
    }
    if let Some(first) = r.output.report.files.first()
        && first.path != r.job.output
    {
        return Err(format!(
            "the report's first file is {}, the job's output {}",
            first.path, r.job.output
        ));
    }
    for (want, got) in listed.iter().zip(&r.output.extra) {
        let inside = got.path.starts_with("model/")
            && std::path::Path::new(&got.path)
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
        if !inside || want.path != got.path {
            return Err(format!(
                "an extra file at {} (listed: {}); only files in model/ are taken",
                got.path, want.path
            ));
        }
        if want.bytes != got.bytes.len() as u64
            || leap_dataset::shard::sha256_hex(&got.bytes) != want.sha256
        {
            return Err(format!(
                "{} differs from its report (truncated or damaged)",
                got.path
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_common::jobs::JobId;
    use leap_protocol::messages::{Asset, FileReport};

    use crate::hub::journal::Journal;

    fn job(kind: JobKind, output: &str) -> Job {
        Job {
            id: JobId("j1".into()),
            kind,
            inputs: Vec::new(),
            output: output.into(),
        }
    }

    fn demos() -> JobKind {
        JobKind::Demos {
            seed: 0,
            first: 0,
            count: 1,
            file_index: 0,
            first_episode: 0,
        }
    }

    /// A shard job's output with a report that vouches for `claimed`.
    fn shard(bytes: &[u8], claimed: &[u8]) -> CommitRequest {
        let job = job(demos(), "data/chunk-000/file-000.parquet");
        let mut report = JobReport::empty(&job.id);
        report.shard = Some(leap_dataset::shard::ShardInfo {
            path: job.output.clone(),
            rows: 1,
            bytes: claimed.len() as u64,
            sha256: leap_dataset::shard::sha256_hex(claimed),
        });
        CommitRequest {
            index: 0,
            attempt: 7,
            job,
            output: JobOutput::new(report, bytes.to_vec()),
        }
    }

    /// A train job's output (`model/state.json`) and one extra file.
    fn train(extra_path: &str, extra: &[u8], listed: &[u8]) -> CommitRequest {
        let job = job(JobKind::Train { steps: 1 }, "model/state.json");
        let mut report = JobReport::empty(&job.id);
        report.files = vec![
            FileReport::of("model/state.json", b"{}"),
            FileReport::of("model/model.safetensors", listed),
        ];
        let mut output = JobOutput::new(report, b"{}".to_vec());
        output.extra.push(Asset {
            path: extra_path.into(),
            bytes: extra.to_vec(),
        });
        CommitRequest {
            index: 0,
            attempt: 1,
            job,
            output,
        }
    }

    #[test]
    fn outputs_must_be_what_their_reports_say() {
        assert_eq!(check(&shard(b"rows", b"rows")), Ok(()));
        let truncated = check(&shard(b"ro", b"rows")).expect_err("truncated");
        assert!(truncated.contains("truncated"), "{truncated}");
        let flipped = check(&shard(b"rowz", b"rows")).expect_err("flipped");
        assert!(flipped.contains("SHA-256"), "{flipped}");
        let mut other = shard(b"rows", b"rows");
        other.output.report.job = JobId("j2".into());
        assert!(
            check(&other)
                .expect_err("another job's")
                .contains("names job j2")
        );
        let mut unlisted = shard(b"rows", b"rows");
        unlisted.output.report.shard = None;
        assert!(
            check(&unlisted)
                .expect_err("no output")
                .contains("lists no output")
        );
    }

    #[test]
    fn a_noop_job_sends_nothing() {
        let noop = job(JobKind::Noop { index: 0 }, "noop/0");
        let request = |bytes: &[u8]| CommitRequest {
            index: 0,
            attempt: 1,
            job: noop.clone(),
            output: JobOutput::new(JobReport::empty(&noop.id), bytes.to_vec()),
        };
        assert_eq!(check(&request(b"")), Ok(()));
        assert!(check(&request(b"x")).is_err());
    }

    #[test]
    fn extra_files_are_listed_intact_and_inside_the_model_folder() {
        assert_eq!(check(&train("model/model.safetensors", b"w", b"w")), Ok(()));
        let damaged = check(&train("model/model.safetensors", b"x", b"w")).expect_err("damaged");
        assert!(damaged.contains("differs"), "{damaged}");
        for outside in [
            "../model.safetensors",
            "model/../../etc/passwd",
            "/etc/passwd",
            "data/x",
        ] {
            let why = check(&train(outside, b"w", b"w")).expect_err(outside);
            assert!(why.contains("only files in model/"), "{outside}: {why}");
        }
        let mut unlisted = train("model/model.safetensors", b"w", b"w");
        unlisted.output.report.files.truncate(1);
        assert!(
            check(&unlisted)
                .expect_err("unlisted")
                .contains("lists 0 extra files")
        );
    }

    /// The loop over real files and the real journal: a good output is written
    /// and recorded, a bad one rejected with nothing written, in one batch.
    #[test]
    fn the_loop_writes_records_and_rejects() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::create_dir_all(dir.path().join(".leap")).expect("mkdir");
        let (to_commit, requests) = std_mpsc::channel();
        let (results, mut committed) = mpsc::unbounded_channel();
        let mut bad = shard(b"rowz", b"rows");
        bad.job.id = JobId("j2".into());
        bad.job.output = "data/chunk-000/file-001.parquet".into();
        bad.output.report.job = bad.job.id.clone();
        bad.attempt = 8;
        to_commit.send(shard(b"rows", b"rows")).expect("sent");
        to_commit.send(bad).expect("sent");
        drop(to_commit);
        let table = Box::new(Journal::open(dir.path()).expect("journal"));
        commit_loop(&BuildId::named("b"), dir.path(), table, &requests, &results);
        let mut seen = Vec::new();
        while let Ok((build, c)) = committed.try_recv() {
            assert_eq!(build, "b");
            seen.push(c);
        }
        assert!(
            matches!(seen[0], Committed::Rejected { attempt: 8, .. }),
            "{seen:?}"
        );
        assert!(
            matches!(seen[1], Committed::Done { index: 0, .. }),
            "{seen:?}"
        );
        let data = dir.path().join("data/chunk-000");
        assert_eq!(
            std::fs::read(data.join("file-000.parquet")).expect("written"),
            b"rows"
        );
        assert!(!data.join("file-001.parquet").exists());
        let recorded = Journal::open(dir.path()).expect("reopens");
        assert_eq!(recorded.reports().len(), 1);
        assert!(recorded.reports().contains_key(&JobId("j1".into())));
    }
}
