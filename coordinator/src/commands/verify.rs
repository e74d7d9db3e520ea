//! `coordinator verify`: every file the manifest lists, byte for byte, and
//! every shard's demos against what the dataset's own job file makes.

use anyhow::{Context, bail};
use leap_common::job_file::{DatasetMode, JobFile};
use leap_common::jobs::JobKind;
use leap_common::smsl::Smsl;
use leap_dataset::manifest::Manifest;
use leap_dataset::verify::{Depth, ExpectedDemo, ShardContent, verify_with};
use serde_json::json;

use crate::cli::VerifyArgs;

/// Prints what is wrong (or that nothing is) and fails if anything is.
pub fn run(args: &VerifyArgs) -> anyhow::Result<()> {
    let Some(m) = Manifest::read(&args.dir)? else {
        bail!(
            "{} has no manifest.json: it is not a finished leap dataset (run coordinator submit)",
            args.dir.display()
        );
    };
    // Without a job file that loads, the files are still checked byte for byte.
    let (expected, unplanned) = match shard_contents(&args.dir, &m) {
        Ok(expected) => (expected, None),
        Err(e) => (
            None,
            Some(leap_dataset::verify::Problem {
                path: m.job_file.clone(),
                what: format!("{e:#}; its shards' demos were not checked"),
            }),
        ),
    };
    let mut problems = verify_with(&args.dir, &m, Depth::Checksums, expected.as_deref());
    problems.extend(unplanned);
    let files = m.listed().len();
    if args.json {
        leap_common::say!(
            "{}",
            json!({
                "ok": problems.is_empty(),
                "files": files,
                "problems": problems
                    .iter()
                    .map(|p| json!({"path": p.path, "what": p.what}))
                    .collect::<Vec<_>>(),
            })
        )?;
    } else if problems.is_empty() {
        leap_common::say!(
            "{}: all {files} files match the manifest ({} shards, {} demos)",
            args.dir.display(),
            m.counts.shards,
            m.counts.demos
        )?;
    } else {
        for p in &problems {
            leap_common::say!("{p}")?;
        }
    }
    if !problems.is_empty() {
        bail!(
            "{}: {} of {files} files do not match the manifest; `coordinator submit` with the dataset's job file and --out {} re-runs what they came from",
            args.dir.display(),
            problems.len(),
            args.dir.display()
        );
    }
    Ok(())
}

/// What each shard of the dataset in `dir` must hold, from its stored job
/// file and state machine (both checked by SHA-256 against the manifest).
/// `None` for a trajectory dataset: its data files hold frames, renumbered
/// at finalize, and are checked byte for byte only.
fn shard_contents(
    dir: &std::path::Path,
    m: &Manifest,
) -> anyhow::Result<Option<Vec<ShardContent>>> {
    let job = JobFile::load(&dir.join(&m.job_file), &[])
        .context("the dataset's own job file does not load")?;
    if job.spec.dataset.trajectory() {
        return Ok(None);
    }
    let smsl_path = dir.join(&m.smsl);
    let smsl: Smsl = serde_json::from_slice(
        &std::fs::read(&smsl_path)
            .with_context(|| format!("cannot read {}", smsl_path.display()))?,
    )
    .with_context(|| format!("{} is not a state machine", smsl_path.display()))?;
    let random = job.spec.dataset.mode == DatasetMode::RandomPlacement;
    let jobs = crate::pipeline::expand::expand("", &smsl, &job.spec.dataset);
    Ok(Some(
        jobs.into_iter()
            .filter_map(|j| match j.kind {
                JobKind::Demos {
                    seed,
                    first,
                    count,
                    first_episode,
                    ..
                } => Some(ShardContent {
                    path: j.output,
                    seed: seed as i64,
                    demos: (first..first + count)
                        .map(|t| ExpectedDemo {
                            episode_index: (first_episode + u64::from(t - first)) as i64,
                            transition: if random { -1 } else { i64::from(t) },
                            goal: smsl.transitions[t as usize].goal.clone(),
                        })
                        .collect(),
                }),
                _ => None,
            })
            .collect(),
    ))
}
