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
    /// The dataset trained on.
    pub dataset: String,
}

/// `config.json`'s current version.
pub const SAVED_VERSION: u32 = 1;
