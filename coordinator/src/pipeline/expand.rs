//! Plan -> jobs. Stage 1: one state-configuration job per seed (SMSL mode). Stage 2:
//! per seed, one demo job per run of `transitions_per_shard` transitions. Episode
//! indices and shard numbers follow (seed, transition) order, so they do not
//! depend on how many workers run the jobs.

use leap_common::job_file::{DatasetMode, DatasetSpec, JobFile};
use leap_common::jobs::state_config_path;
use leap_common::jobs::{Job, JobKind};
use leap_common::smsl::Smsl;
use leap_dataset::lerobot::data_path;

/// Most jobs one build tracks: each costs a few hundred bytes in memory and a
/// report file in the folder.
pub const MAX_JOBS: u64 = 2_000_000;

/// Refuses a build too large to track, before any job is allocated; the
/// message carries the numbers and points at `demos_per_transition`.
pub fn check_size(job: &JobFile, smsl: &Smsl) -> Result<(), leap_common::job_file::JobError> {
    let spec = &job.spec.dataset;
    let transitions = smsl.transitions.len() as u64;
    let seeds = u64::from(spec.demos_per_transition);
    let per_seed = transitions.div_ceil(u64::from(spec.transitions_per_shard.max(1)))
        + u64::from(spec.mode == DatasetMode::Smsl);
    let jobs = u128::from(seeds) * u128::from(per_seed);
    if jobs > u128::from(MAX_JOBS) {
        return Err(job.error_at_key(
            "dataset.demos_per_transition",
            format!(
                "{seeds} demos per transition x {transitions} transitions = {} demos in {jobs} jobs, more than one build tracks ({MAX_JOBS} jobs); lower demos_per_transition or raise transitions_per_shard",
                u128::from(seeds) * u128::from(transitions)
            ),
        ));
    }
    Ok(())
}

/// Demos a job records: what a build's progress counts (both hosts, the
/// one-shot `submit` and the service, count them so).
pub fn units_of(job: &Job) -> u64 {
    match job.kind {
        JobKind::Demos { count, .. } => u64::from(count),
        JobKind::StateConfigs { .. }
        | JobKind::Noop { .. }
        | JobKind::Train { .. }
        | JobKind::Eval { .. } => 0,
    }
}

/// All jobs of a build, stage 1 first; `basis` is the job file's
/// [`leap_common::identity::Identity::jobs`]. Call [`check_size`] first.
pub fn expand(basis: &str, smsl: &Smsl, spec: &DatasetSpec) -> Vec<Job> {
    let job_hash = basis;
    let transitions = smsl.transitions.len() as u32;
    // What a shard records of each transition that the basis leaves out: its
    // goal and that goal's task index. A reworded goal changes only the ids of
    // the shards that hold it.
    let task_index: std::collections::HashMap<String, usize> = leap_dataset::lerobot::tasks(smsl)
        .into_iter()
        .enumerate()
        .map(|(i, g)| (g, i))
        .collect();
    let content = |first: u32, count: u32| {
        let recorded: Vec<(&str, usize)> = smsl.transitions
            [first as usize..(first + count) as usize]
            .iter()
            .map(|t| (t.goal.as_str(), task_index[&t.goal]))
            .collect();
        serde_json::to_string(&recorded).unwrap_or_default()
    };
    let chunk = spec.transitions_per_shard.max(1);
    let shards_per_seed = transitions.div_ceil(chunk);
    let mut stage1 = Vec::new();
    let mut stage2 = Vec::new();
    for k in 0..spec.demos_per_transition {
        let seed = spec.seed + u64::from(k);
        let inputs = if spec.mode == DatasetMode::Smsl {
            let job = Job::new(
                job_hash,
                JobKind::StateConfigs { seed },
                Vec::new(),
                state_config_path(seed),
                "",
            );
            let id = job.id.clone();
            stage1.push(job);
            vec![id]
        } else {
            Vec::new()
        };
        for c in 0..shards_per_seed {
            let first = c * chunk;
            let count = chunk.min(transitions - first);
            let file_index = k * shards_per_seed + c;
            if spec.mode == DatasetMode::DryRun {
                // The same jobs, none of which simulates or writes.
                let kind = JobKind::Noop {
                    index: u64::from(file_index),
                };
                stage2.push(Job::new(job_hash, kind, Vec::new(), String::new(), ""));
                continue;
            }
            let kind = JobKind::Demos {
                seed,
                first,
                count,
                file_index,
                first_episode: u64::from(k) * u64::from(transitions) + u64::from(first),
            };
            // A trajectory shard is renumbered into data/ at finalize; the
            // worker's own stays where a later version can reuse it.
            let output = if spec.trajectory() {
                leap_dataset::trajectory::shard_path(u64::from(file_index))
            } else {
                data_path(u64::from(file_index))
            };
            stage2.push(Job::new(
                job_hash,
                kind,
                inputs.clone(),
                output,
                &content(first, count),
            ));
        }
    }
    stage1.extend(stage2);
    stage1
}

// The river variant the service's end-to-end test shares with these tests.
#[cfg(test)]
use leap_fixtures::river;

#[cfg(test)]
mod tests {
    use super::river;
    use super::*;
    use leap_common::job_file::JobFile;
    use std::path::Path;

    #[test]
    fn jobs_cover_every_transition_and_seed_once() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let job = JobFile::load(
            &path,
            &[
                "dataset.demos_per_transition=3".into(),
                "dataset.transitions_per_shard=40".into(),
            ],
        )
        .expect("loads");
        let smsl = leap_common::smsl::plan(&job.compile().expect("compiles")).expect("plans");
        let jobs = expand("hash", &smsl, &job.spec.dataset);
        let stage1 = jobs
            .iter()
            .filter(|j| matches!(j.kind, JobKind::StateConfigs { .. }))
            .count();
        assert_eq!(stage1, 3);
        let mut episodes = Vec::new();
        for j in &jobs {
            if let JobKind::Demos {
                first,
                count,
                first_episode,
                ..
            } = j.kind
            {
                assert_eq!(
                    j.inputs.len(),
                    1,
                    "a demo job depends on its seed's stage 1"
                );
                episodes.extend((0..count).map(|i| (first_episode + u64::from(i), first + i)));
            }
        }
        assert_eq!(episodes.len(), 3 * 92);
        episodes.sort();
        assert!(
            episodes.windows(2).all(|w| w[0].0 + 1 == w[1].0),
            "episode indices are dense"
        );
        let ids: std::collections::BTreeSet<_> = jobs.iter().map(|j| j.id.clone()).collect();
        assert_eq!(ids.len(), jobs.len(), "ids are unique");
        assert_eq!(
            expand("hash", &smsl, &job.spec.dataset),
            jobs,
            "expansion is deterministic"
        );
    }

    fn river_jobs(text: Option<&str>, overrides: &[&str]) -> (Smsl, Vec<Job>) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let text = text.map_or_else(
            || std::fs::read_to_string(&path).expect("river"),
            str::to_string,
        );
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        let job = JobFile::parse(&path, &text, &overrides).expect("parses");
        let identity = leap_scene::assets::identity(&job).expect("identity");
        let smsl = leap_common::smsl::plan(&job.compile().expect("compiles")).expect("plans");
        let jobs = expand(&identity.jobs, &smsl, &job.spec.dataset);
        (smsl, jobs)
    }

    #[test]
    fn more_seeds_keep_every_old_id_and_a_reworded_goal_changes_only_its_shards() {
        // One transition a shard, so that shards without a landing exist.
        let small = ["dataset.transitions_per_shard=1"];
        let (_, base) = river_jobs(None, &[small[0], "dataset.demos_per_transition=2"]);
        let (_, more) = river_jobs(None, &[small[0], "dataset.demos_per_transition=3"]);
        let ids = |jobs: &[Job]| -> std::collections::BTreeSet<_> {
            jobs.iter().map(|j| j.id.clone()).collect()
        };
        assert!(ids(&base).is_subset(&ids(&more)), "old jobs are reused");
        assert_eq!(
            more.len() - base.len(),
            base.len() / 2,
            "one seed's jobs are new"
        );

        // Two operation blocks, then the second one's goal reworded.
        let two = two_operation_blocks(None);
        let (smsl, base) = river_jobs(Some(&two), &[small[0], "dataset.demos_per_transition=2"]);
        let reworded = two_operation_blocks(Some("carry the {entity} off the boat to the {to}"));
        let (resmsl, regoaled) = river_jobs(
            Some(&reworded),
            &[small[0], "dataset.demos_per_transition=2"],
        );
        let landing: std::collections::BTreeSet<_> = smsl
            .operations
            .iter()
            .filter(|o| o.name.starts_with("land_"))
            .map(|o| o.id)
            .collect();
        assert!(!landing.is_empty());
        let mut changed = 0;
        for (old, new) in base.iter().zip(&regoaled) {
            let holds = match old.kind {
                JobKind::Demos { first, count, .. } => smsl.transitions
                    [first as usize..(first + count) as usize]
                    .iter()
                    .any(|t| landing.contains(&t.operation)),
                _ => false,
            };
            assert_eq!(old.id != new.id, holds, "{:?}", old.kind);
            changed += usize::from(holds);
        }
        assert!(
            changed > 0 && changed < base.len() - 2,
            "{changed} of {}",
            base.len()
        );
        assert_eq!(smsl.transitions.len(), resmsl.transitions.len());
    }

    /// River with its operation block split in two; `landing` words the second's goal.
    fn two_operation_blocks(landing: Option<&str>) -> String {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let text = std::fs::read_to_string(path).expect("river");
        river::two_operation_blocks(&text, landing.unwrap_or(river::LANDING))
    }
}
