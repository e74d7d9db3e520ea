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

/// LeRobot's index columns, whose statistics follow from the indices alone.
const SCALARS: [&str; 5] = [
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
];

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
    let mut videos = Vec::new();
    if spec.trajectory() {
        // The workers' shards renumbered into data/ (and their access units
        // muxed into videos/), which the manifest lists.
        (shards, videos) = trajectory_meta(dir, job, smsl, jobs, reports, &task_index, &failures)?;
    } else {
        lerobot::write_info(dir, demos, tasks.len() as u64, spec.cameras)?;
        lerobot::write_episodes(dir, &episodes)?;
        lerobot::write_stats(dir, &stats, &image_columns(spec.cameras))?;
    }
    lerobot::write_tasks(dir, &tasks)?;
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
        record: spec.trajectory().then(|| "trajectory".to_string()),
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
        videos,
        state_configs,
        lerobot: meta,
        plan_files,
        failures,
    };
    manifest.write(dir)?;
    Ok(manifest)
}

/// A trajectory dataset's data files and `meta/*` (but the tasks): every
/// worker's shard renumbered, in job order, into `data/` (episodes contiguous
/// from 0, frames too; failed demos left out unless `dataset.keep_failed`),
/// in a video layout its access units muxed into one video per camera beside
/// it (`videos/KEY/chunk-XXX/file-YYY.mp4`, the data file's numbers), the
/// episodes with what leap knows of them, statistics over the kept
/// episodes. Returns the data files and the videos.
#[allow(clippy::type_complexity)]
fn trajectory_meta(
    dir: &Path,
    job: &JobFile,
    smsl: &Smsl,
    jobs: &[Job],
    reports: &[JobReport],
    task_index: &BTreeMap<&str, usize>,
    failures: &[leap_dataset::manifest::Failure],
) -> anyhow::Result<(
    Vec<leap_dataset::shard::ShardInfo>,
    Vec<leap_dataset::shard::ShardInfo>,
)> {
    use leap_common::jobs::JobKind;
    use leap_dataset::lerobot::{Totals, TrajectoryEpisode};
    use leap_dataset::trajectory::Layout;
    let spec = &job.spec.dataset;
    let layout = Layout::of(spec);
    let mut videos = Vec::new();
    let random = spec.mode == DatasetMode::RandomPlacement;
    let failed: BTreeMap<i64, &str> = failures
        .iter()
        .map(|f| (f.episode_index, f.reason.as_str()))
        .collect();
    let mut episodes = Vec::new();
    let mut stats: BTreeMap<String, Moments> = BTreeMap::new();
    let mut scalars: [Moments; 5] = Default::default();
    let mut data = Vec::new();
    let mut frames = 0i64;
    for (j, r) in jobs.iter().zip(reports) {
        let JobKind::Demos {
            seed,
            first,
            file_index,
            ..
        } = j.kind
        else {
            continue;
        };
        if r.frames.len() != r.episodes.len() || r.episode_stats.len() != r.episodes.len() {
            anyhow::bail!(
                "the report of {} lists {} episodes, {} frame counts and {} statistics; run the build again",
                j.output,
                r.episodes.len(),
                r.frames.len(),
                r.episode_stats.len()
            );
        }
        let mut renumbered = Vec::with_capacity(r.episodes.len());
        let from_index = frames;
        for (k, ((global, goal), &length)) in r.episodes.iter().zip(&r.frames).enumerate() {
            let failure = failed.get(global).copied();
            if failure.is_some() && !spec.keep_failed {
                renumbered.push(None);
                continue;
            }
            let index = episodes.len() as i64;
            renumbered.push(Some(index));
            let t = &smsl.transitions[(first as usize) + k];
            let from = leap_dataset::schema::Provenance::of(smsl, t, random);
            let length = length as i64;
            episodes.push(TrajectoryEpisode {
                index,
                task: goal.clone(),
                length,
                file_index: i64::from(file_index),
                from_index: frames,
                operation: smsl.operations[t.operation.0 as usize].name.clone(),
                transition: from.transition,
                from_state: from.from_state,
                to_state: from.to_state,
                from_name: from.from_name,
                to_name: from.to_name,
                seed: seed as i64,
                success: failure.is_none(),
                failure: failure.unwrap_or_default().to_string(),
                video: None,
                stats: r.episode_stats[k].clone(),
            });
            for (name, m) in &r.episode_stats[k] {
                stats.entry(name.clone()).or_default().merge(m);
            }
            let task = task_index.get(goal.as_str()).copied().unwrap_or(0) as f64;
            let mut own: [Moments; 5] = Default::default();
            for f in 0..length {
                let values = [
                    f as f64 / f64::from(spec.fps),
                    f as f64,
                    index as f64,
                    (frames + f) as f64,
                    task,
                ];
                for (m, v) in own.iter_mut().zip(values) {
                    m.add_vector(&[v]);
                }
            }
            for ((name, m), all) in SCALARS.into_iter().zip(own).zip(scalars.iter_mut()) {
                all.merge(&m);
                if let Some(e) = episodes.last_mut() {
                    e.stats.insert(name.to_string(), m);
                }
            }
            frames += length;
        }
        if frames == from_index {
            continue;
        }
        let raw = std::fs::read(dir.join(&j.output))
            .with_context(|| format!("cannot read the shard {}", j.output))?;
        let out = leap_dataset::trajectory::reindex(&raw, layout, &renumbered, from_index)
            .with_context(|| format!("cannot renumber the shard {}", j.output))?;
        let first_kept = episodes.len() - out.videos.first().map_or(0, |v| v.episodes.len());
        for camera in &out.videos {
            let file = write_video(dir, spec, camera, u64::from(file_index))?;
            // Every camera has every frame: their spans are the same.
            for (e, span) in episodes[first_kept..].iter_mut().zip(&file.spans) {
                e.video = Some(*span);
            }
            videos.push(file.info);
        }
        let path = leap_dataset::lerobot::data_path(u64::from(file_index));
        leap_dataset::atomic::write(&dir.join(&path), &out.bytes)
            .with_context(|| format!("cannot write {path}"))?;
        data.push(leap_dataset::shard::ShardInfo {
            path,
            rows: out.rows,
            bytes: out.bytes.len() as u64,
            sha256: sha256_hex(&out.bytes),
        });
    }
    for (name, m) in SCALARS.into_iter().zip(scalars) {
        stats.insert(name.to_string(), m);
    }
    lerobot::write_info_of(
        dir,
        Totals {
            episodes: episodes.len() as u64,
            frames: frames as u64,
            tasks: task_index.len() as u64,
            fps: spec.fps,
            videos: layout.video,
        },
        leap_dataset::trajectory::lerobot_features(spec.resolution, spec.fps, layout),
    )?;
    lerobot::write_trajectory_episodes(
        dir,
        &episodes,
        &leap_dataset::trajectory::video_keys(layout),
        &leap_dataset::trajectory::camera_features(layout),
    )?;
    lerobot::write_stats(
        dir,
        &stats,
        &leap_dataset::trajectory::camera_features(layout),
    )?;
    Ok((data, videos))
}

/// A written video file and its episodes' spans in it.
struct VideoFile {
    info: leap_dataset::shard::ShardInfo,
    spans: Vec<(f64, f64)>,
}

/// One camera's video of data file `file_index`.
fn write_video(
    dir: &Path,
    spec: &leap_common::job_file::DatasetSpec,
    camera: &leap_dataset::trajectory::CameraUnits,
    file_index: u64,
) -> anyhow::Result<VideoFile> {
    use leap_dataset::video::{self, VideoTrack};
    let [width, height] = spec.resolution;
    let episodes: Vec<Vec<&[u8]>> = camera
        .episodes
        .iter()
        .map(|e| e.iter().map(Vec::as_slice).collect())
        .collect();
    let path = video::video_path(&camera.key, file_index);
    let muxed = video::mux(
        VideoTrack {
            width,
            height,
            fps: spec.fps,
        },
        &episodes,
    )
    .with_context(|| format!("cannot mux {path}"))?;
    leap_dataset::atomic::write(&dir.join(&path), &muxed.bytes)
        .with_context(|| format!("cannot write {path}"))?;
    Ok(VideoFile {
        info: leap_dataset::shard::ShardInfo {
            path,
            rows: episodes.iter().map(|e| e.len() as u64).sum(),
            bytes: muxed.bytes.len() as u64,
            sha256: sha256_hex(&muxed.bytes),
        },
        spans: muxed.spans,
    })
}
