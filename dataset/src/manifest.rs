//! The manifest: the one file readers trust. It is written last; a shard it does
//! not list does not exist.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::DatasetError;
use crate::shard::ShardInfo;

/// Manifest format version.
pub const MANIFEST_VERSION: u32 = 2;

/// A demo that failed verification.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failure {
    /// Global episode index (its row is in the shards, with `success = false`).
    pub episode_index: i64,
    /// Transition id (-1 in random-placement mode).
    pub transition: i64,
    /// Operation name.
    pub operation: String,
    /// Scene seed.
    pub seed: i64,
    /// Why it failed.
    pub reason: String,
}

/// Counts of a build.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    /// SMSL states.
    pub states: u64,
    /// SMSL operations.
    pub operations: u64,
    /// SMSL transitions.
    pub transitions: u64,
    /// Seeds (demos per transition).
    pub seeds: u64,
    /// Demos recorded (successes and failures).
    pub demos: u64,
    /// Demos that failed verification.
    pub failed: u64,
    /// Shards.
    pub shards: u64,
    /// Bytes of all shards.
    pub bytes: u64,
}

/// A stored artifact other than a shard.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Artifact {
    /// Path relative to the dataset folder.
    pub path: String,
    /// SHA-256, hex.
    pub sha256: String,
}

/// `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version.
    pub manifest_version: u32,
    /// Task name.
    pub task: String,
    /// `smsl` or `random-placement`.
    pub mode: String,
    /// The effective job file (after overrides), copied into the dataset.
    pub job_file: String,
    /// The build's identity: a SHA-256 over the job's model and its assets
    /// (`leap_common::identity`), not over the file's bytes.
    pub job_hash: String,
    /// The planned state machine.
    pub smsl: String,
    /// Whether camera views are recorded.
    pub cameras: bool,
    /// What a demo records: `trajectory` (frames), or absent for the
    /// paper's one-frame `primitive` record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<String>,
    /// Counts.
    pub counts: Counts,
    /// Demos per operation name.
    pub demos_per_operation: BTreeMap<String, u64>,
    /// Every shard.
    pub shards: Vec<ShardInfo>,
    /// A trajectory dataset's camera videos (`rows`: their frames); absent
    /// from datasets without.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub videos: Vec<ShardInfo>,
    /// Stage-1 state configurations (one per seed).
    pub state_configs: Vec<Artifact>,
    /// LeRobot metadata files.
    pub lerobot: Vec<Artifact>,
    /// The job file and the SMSL JSON as stored in the folder.
    pub plan_files: Vec<Artifact>,
    /// Demos that failed verification.
    pub failures: Vec<Failure>,
}

impl Manifest {
    /// Whether demos are trajectories (LeRobot episodes of frames), not the
    /// paper's one-frame pick-and-place records.
    pub fn is_trajectory(&self) -> bool {
        self.record.as_deref() == Some("trajectory")
    }

    /// Refuses a trajectory dataset for `what`, which reads one-frame records.
    pub fn require_primitive(&self, dir: &Path, what: &str) -> Result<(), DatasetError> {
        if self.is_trajectory() {
            return Err(DatasetError::Invalid(format!(
                "{} is a trajectory dataset (dataset.record = \"trajectory\"): {what} reads the paper's one-frame pick-and-place records. Train LeRobot policies on it with lerobot-train (README, \"Training LeRobot policies on leap data\"), or build with record = \"primitive\" for {what}",
                dir.display()
            )));
        }
        Ok(())
    }

    /// Every file the manifest vouches for, with its SHA-256 and (for shards) size.
    pub fn listed(&self) -> Vec<(&str, &str, Option<u64>)> {
        let mut out: Vec<(&str, &str, Option<u64>)> = Vec::new();
        for a in self.plan_files.iter().chain(&self.state_configs) {
            out.push((&a.path, &a.sha256, None));
        }
        for s in self.shards.iter().chain(&self.videos) {
            out.push((&s.path, &s.sha256, Some(s.bytes)));
        }
        for a in &self.lerobot {
            out.push((&a.path, &a.sha256, None));
        }
        out
    }

    /// Reads `dir/manifest.json`, if there is one.
    pub fn read(dir: &Path) -> Result<Option<Manifest>, DatasetError> {
        let path = dir.join("manifest.json");
        match std::fs::read(&path) {
            Ok(bytes) => match serde_json::from_slice(&bytes) {
                Ok(m) => Ok(Some(m)),
                Err(e) => Err(DatasetError::Corrupt {
                    path: path.display().to_string(),
                    reason: e.to_string(),
                    advice: "run `coordinator submit` with the dataset's job file and --out to rebuild it",
                }),
            },
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(DatasetError::Io(path.display().to_string(), e)),
        }
    }

    /// Writes `dir/manifest.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        let mut bytes = serde_json::to_vec_pretty(self)?;
        bytes.push(b'\n');
        let path = dir.join("manifest.json");
        crate::atomic::write(&path, &bytes)
            .map_err(|e| DatasetError::Io(path.display().to_string(), e))
    }
}
