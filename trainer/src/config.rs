//! What a model folder's `config.json` holds beside its weights. The model's
//! sizes and the training schedule are job-file values too (`[train]`), so
//! they live in `leap_common::training` and are re-exported here.

use serde::{Deserialize, Serialize};

pub use leap_common::training::{ModelConfig, Schedule, TrainConfig};

/// Applies `KEY=VALUE` settings (`--set model.width=32`) to both tables.
pub fn apply_settings(
    model: &mut ModelConfig,
    train: &mut TrainConfig,
    settings: &[String],
) -> anyhow::Result<()> {
    leap_common::training::apply_settings(model, train, settings)
        .map_err(|e| anyhow::anyhow!("--set {e}"))
}

/// What `config.json` of a model folder holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Saved {
    /// Format version.
    pub version: u32,
    /// The task the model was trained on.
    pub task: String,
    /// Its operations, in id order: a job evaluated with the model must have these.
    pub operations: Vec<String>,
    /// The goal vocabulary: word -> id (0 is padding, 1 unknown).
    pub vocabulary: Vec<String>,
    /// The architecture.
    pub model: ModelConfig,
    /// The training settings.
    pub train: TrainConfig,
    /// The seeds trained on (the evaluation must use others).
    pub train_seeds: Vec<i64>,
    /// The seeds validated on.
    pub validation_seeds: Vec<i64>,
    /// The dataset trained on, by identity: a path would be the training
    /// machine's own folder (a worker's work folder). Empty in model folders
    /// from before it was kept (they named the path, under `dataset`).
    #[serde(default)]
    pub dataset_identity: DatasetIdentity,
}

/// Which dataset a model was trained on, wherever it lies.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DatasetIdentity {
    /// SHA-256 of its `manifest.json`, which vouches for every file in it.
    pub manifest_sha256: String,
    /// The build's identity (the manifest's `job_hash`): the same job file and
    /// assets give the same one.
    pub job_hash: String,
    /// Demos in it.
    pub demos: u64,
}

impl DatasetIdentity {
    /// The identity of the dataset in `dir`.
    pub fn of(dir: &std::path::Path) -> anyhow::Result<DatasetIdentity> {
        use anyhow::Context;
        let path = dir.join("manifest.json");
        let bytes =
            std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let manifest: leap_dataset::manifest::Manifest = serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a leap manifest", path.display()))?;
        Ok(DatasetIdentity {
            manifest_sha256: leap_dataset::shard::sha256_hex(&bytes),
            job_hash: manifest.job_hash,
            demos: manifest.counts.demos,
        })
    }
}

/// `config.json`'s current version.
pub const SAVED_VERSION: u32 = 1;
