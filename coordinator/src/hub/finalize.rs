//! The last step of a build: LeRobot metadata from the job reports, then the
//! manifest. Reports are merged in job order, so the bytes do not depend on which
//! worker finished first.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use leap_common::job_file::{DatasetMode, JobFile};
use leap_common::jobs::Job;
use leap_common::smsl::Smsl;
use leap_dataset::lerobot::{self, Episode};
use leap_dataset::manifest::{Artifact, Counts, MANIFEST_VERSION, Manifest};
use leap_dataset::schema::image_columns;
use leap_dataset::shard::sha256_hex;
use leap_dataset::stats::Moments;
use leap_protocol::messages::JobReport;

pub use leap_dataset::lerobot::tasks;

/// Writes `meta/*` and `manifest.json` (last) for a build whose jobs are all done.
pub fn finalize(
    dir: &Path,
    job: &JobFile,
    job_hash: &str,
    smsl: &Smsl,
    jobs: &[Job],
    reports: &[JobReport],
) -> anyhow::Result<Manifest> {
    let spec = &job.spec.dataset;
    let tasks = tasks(smsl);
    let mut shards = Vec::new();
    let mut state_configs = Vec::new();
    let mut failures = Vec::new();
    let mut stats: BTreeMap<String, Moments> = BTreeMap::new();
    let mut per_op: BTreeMap<String, u64> = BTreeMap::new();
    let mut episodes = Vec::new();
    for (j, r) in jobs.iter().zip(reports) {
        if let Some(s) = &r.shard {
            shards.push(s.clone());
        }
        if let Some(a) = &r.state_config {
            state_configs.push(a.clone());
        }
        failures.extend(r.failures.iter().cloned());
        for (k, m) in &r.stats {
            stats.entry(k.clone()).or_default().merge(m);
        }
        for (k, n) in &r.demos_per_operation {
            *per_op.entry(k.clone()).or_default() += n;
        }
        if let leap_common::jobs::JobKind::Demos { file_index, .. } = j.kind {
            episodes.extend(r.episodes.iter().map(|(index, task)| Episode {
                index: *index,
                task: task.clone(),
                file_index: i64::from(file_index),
            }));
        }
    }
    episodes.sort_by_key(|e| e.index);
    failures.sort_by_key(|f| f.episode_index);
    let demos = episodes.len() as u64;
    // Scalar columns' statistics follow from the indices alone.
    let task_index: BTreeMap<&str, usize> = tasks
        .iter()
        .enumerate()
        .map(|(i, t)| (t.as_str(), i))
        .collect();
    const SCALARS: [&str; 5] = [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ];
    let mut scalar_stats: [Moments; 5] = Default::default();
    for e in &episodes {
        let task = task_index.get(e.task.as_str()).copied().unwrap_or(0) as f64;
        let values = [0.0, 0.0, e.index as f64, e.index as f64, task];
        for (m, v) in scalar_stats.iter_mut().zip(values) {
            m.add_vector(&[v]);
        }
    }
    for (name, m) in SCALARS.into_iter().zip(scalar_stats) {
        stats.entry(name.to_string()).or_default().merge(&m);
    }
    lerobot::write_info(dir, demos, tasks.len() as u64, spec.cameras)?;
    lerobot::write_tasks(dir, &tasks)?;
    lerobot::write_episodes(dir, &episodes)?;
    lerobot::write_stats(dir, &stats, &image_columns(spec.cameras))?;
    let mut meta = Vec::new();
    for path in [
        "meta/info.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/stats.json",
    ] {
        let bytes =
            std::fs::read(dir.join(path)).with_context(|| format!("cannot read back {path}"))?;
        meta.push(Artifact {
            path: path.to_string(),
            sha256: sha256_hex(&bytes),
        });
    }
    let mut plan_files = Vec::new();
    for path in ["job.toml", "smsl.json"] {
        let bytes =
            std::fs::read(dir.join(path)).with_context(|| format!("cannot read back {path}"))?;
        plan_files.push(Artifact {
            path: path.to_string(),
            sha256: sha256_hex(&bytes),
        });
    }
    let manifest = Manifest {
        manifest_version: MANIFEST_VERSION,
        task: smsl.task.clone(),
        mode: match spec.mode {
            DatasetMode::Smsl => "smsl".into(),
            DatasetMode::RandomPlacement => "random-placement".into(),
            DatasetMode::DryRun => "dry-run".into(),
        },
        job_file: "job.toml".into(),
        job_hash: job_hash.to_string(),
        smsl: "smsl.json".into(),
        cameras: spec.cameras,
        counts: Counts {
            states: smsl.states.len() as u64,
            operations: smsl.operations.len() as u64,
            transitions: smsl.transitions.len() as u64,
            seeds: u64::from(spec.demos_per_transition),
            demos,
            failed: failures.len() as u64,
            shards: shards.len() as u64,
            bytes: shards.iter().map(|s| s.bytes).sum(),
        },
        demos_per_operation: per_op,
        shards,
        state_configs,
        lerobot: meta,
        plan_files,
        failures,
    };
    manifest.write(dir)?;
    Ok(manifest)
}
