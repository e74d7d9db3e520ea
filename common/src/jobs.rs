//! Build jobs: the independent, serialisable units a dataset build is made of.
//!
//! Stage 1 ([`JobKind::StateConfigs`]) walks the coverage paths for one seed and
//! stores the pose dictionary of every state; stage 2 ([`JobKind::Demos`]) records
//! the demonstrations of a run of transitions for one seed into one shard and
//! depends on the stage-1 job of its seed. A [`JobId`] is derived from everything
//! that determines the job's output (the job file's [`Identity::jobs`] basis, the
//! job's own fields, its inputs' ids and the content it records, such as the
//! goals of its transitions), so the same inputs always give the same id and an
//! incremental build reruns only the jobs whose id changed.
//!
//! [`Identity::jobs`]: crate::identity::Identity::jobs

use std::fmt;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Stable id of a job: 16 hex digits of a SHA-256 over its inputs.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct JobId(pub String);

impl fmt::Display for JobId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// What a job does.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
// Externally tagged (`{"demos": {...}}`): the protocol's postcard encoding
// cannot decode internally tagged enums.
#[serde(rename_all = "kebab-case")]
pub enum JobKind {
    /// Walk the coverage paths from a random initial scene; store every state's poses.
    StateConfigs {
        /// The scene seed.
        seed: u64,
    },
    /// Record demos of transitions `first..first + count` for one seed into one shard.
    Demos {
        /// The scene seed.
        seed: u64,
        /// First transition id.
        first: u32,
        /// Number of transitions.
        count: u32,
        /// Shard number (LeRobot `file_index`).
        file_index: u32,
        /// Global episode index of the first demo.
        first_episode: u64,
    },
    /// Train the job file's `[train]` policy on the committed dataset (a worker
    /// with the `train` capability). Output: [`MODEL_WEIGHTS`], plus
    /// [`MODEL_CONFIG`] and [`MODEL_STATE`].
    Train {
        /// Optimiser steps.
        steps: u64,
    },
    /// Score the trained policy closed-loop in the simulator. Output:
    /// [`EVAL_JSON`], plus [`EVAL_PLOT`].
    Eval {
        /// Episodes per operation.
        episodes: u32,
        /// Whole puzzles rolled out.
        rollouts: u32,
    },
    /// Does nothing and outputs nothing: measures and checks the protocol itself
    /// (`coordinator bench-dispatch`).
    Noop {
        /// Its number among the benchmark's jobs.
        index: u64,
    },
}

/// One unit of work.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Job {
    /// Stable id.
    pub id: JobId,
    /// What to do.
    pub kind: JobKind,
    /// Jobs whose outputs this one reads.
    pub inputs: Vec<JobId>,
    /// Output file, relative to the dataset folder.
    pub output: String,
}

impl Job {
    /// A job of `kind` for a job file whose identity has job basis `basis`;
    /// `content` is what else determines its output that the basis leaves out
    /// (a demo job: the goal and task index of each transition it records).
    pub fn new(
        basis: &str,
        kind: JobKind,
        inputs: Vec<JobId>,
        output: String,
        content: &str,
    ) -> Job {
        let mut h = Sha256::new();
        h.update(b"leap-job-v3\n");
        h.update(basis.as_bytes());
        // The kind's JSON is canonical: fixed field order, integers only.
        h.update(serde_json::to_vec(&kind).unwrap_or_default());
        for input in &inputs {
            h.update(b"\ninput ");
            h.update(input.0.as_bytes());
        }
        h.update(b"\ncontent ");
        h.update(content.as_bytes());
        let digest = h.finalize();
        let id = digest.iter().take(8).map(|b| format!("{b:02x}")).collect();
        Job {
            id: JobId(id),
            kind,
            inputs,
            output,
        }
    }
}

/// The trained weights, in the dataset folder (a train job's output).
pub const MODEL_WEIGHTS: &str = "model/model.safetensors";
/// The model's `config.json` (sizes, vocabulary, seeds trained on).
pub const MODEL_CONFIG: &str = "model/config.json";
/// The training history (losses per checkpoint).
pub const MODEL_STATE: &str = "model/state.json";
/// The evaluation's JSON (an eval job's output).
pub const EVAL_JSON: &str = "model/eval.json";
/// Its bar chart of success per operation.
pub const EVAL_PLOT: &str = "model/eval.png";

/// The trainer's files a train job resumes from, in the order they are
/// written (the trainer writes `state.json` last, so it vouches for the rest).
pub const CHECKPOINT_FILES: [&str; 3] = ["config.json", "checkpoint.safetensors", "state.json"];

/// Where the coordinator keeps the last checkpoint of train job `job`, inside
/// the dataset folder (never part of the dataset: the manifest does not list it).
pub fn checkpoint_dir(job: &JobId) -> String {
    format!(".leap/checkpoints/{}", job.0)
}

/// Where stage 1 of `seed` stores its state dictionary (`states/seed-NNNNNN.json`).
pub fn state_config_path(seed: u64) -> String {
    format!("states/seed-{seed:06}.json")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_stable_and_depend_on_inputs() {
        let job = |basis, seed, output: &str, content| {
            Job::new(
                basis,
                JobKind::StateConfigs { seed },
                vec![],
                output.into(),
                content,
            )
        };
        let a = job("h", 1, "x", "");
        let b = job("h", 1, "y", "");
        let c = job("h", 2, "x", "");
        let d = job("g", 1, "x", "");
        let e = job("h", 1, "x", "goal");
        assert_eq!(a.id, b.id);
        assert_ne!(a.id, c.id);
        assert_ne!(a.id, d.id);
        assert_ne!(a.id, e.id);
        let f = Job::new("h", a.kind.clone(), vec![c.id.clone()], "x".into(), "");
        assert_ne!(a.id, f.id, "inputs count");
        assert_eq!(a.id.0.len(), 16);
    }

    #[test]
    fn jobs_round_trip_through_json() {
        let job = Job::new(
            "h",
            JobKind::Demos {
                seed: 3,
                first: 64,
                count: 28,
                file_index: 7,
                first_episode: 340,
            },
            vec![JobId("00ff".into())],
            "data/chunk-000/file-007.parquet".into(),
            "",
        );
        let text = serde_json::to_string(&job).expect("serializes");
        assert_eq!(serde_json::from_str::<Job>(&text).expect("parses"), job);
    }
}
