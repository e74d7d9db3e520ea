//! What a model is and how it is trained, as settable values (`--set KEY=VALUE`)
//! and as the `config.json` a model folder keeps beside its weights.

use serde::{Deserialize, Serialize};

/// The architecture: sizes that let one recipe train on a CPU at reduced scale
/// and at the paper's scale on a GPU.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Heightmap pixels per model pixel (1: the full 320 x 160; 2: 160 x 80).
    pub scale: usize,
    /// Channels of the first stage; each stage down doubles them.
    pub width: i64,
    /// Stages down (and up again) of each network.
    pub depth: usize,
    /// Rotations of the place (the transport's yaw bins).
    pub rotations: i64,
    /// Side of the crop around the pick, in model pixels (even).
    pub crop: i64,
    /// Channels of the transport's key and query features.
    pub features: i64,
    /// Size of a word embedding.
    pub word_dim: i64,
    /// Size of the goal's embedding the decoders are conditioned on.
    pub lang_dim: i64,
    /// Longest goal, in words.
    pub max_words: i64,
}

impl Default for ModelConfig {
    fn default() -> Self {
        // CPU scale: half resolution, a small net; Hanoi's rings are symmetric.
        ModelConfig {
            scale: 2,
            width: 16,
            depth: 3,
            rotations: 1,
            crop: 32,
            features: 8,
            word_dim: 16,
            lang_dim: 64,
            max_words: 16,
        }
    }
}

impl ModelConfig {
    /// Model image rows and columns.
    pub fn image_size(&self) -> (i64, i64) {
        (
            (crate::data::ROWS / self.scale) as i64,
            (crate::data::COLS / self.scale) as i64,
        )
    }

    /// Refuses sizes the networks cannot have.
    pub fn check(&self) -> anyhow::Result<()> {
        let (rows, cols) = self.image_size();
        let unit = 1i64 << self.depth;
        anyhow::ensure!(
            matches!(self.scale, 1 | 2 | 4),
            "model.scale is {}; use 1 (full resolution), 2 or 4",
            self.scale
        );
        anyhow::ensure!(
            rows % unit == 0 && cols % unit == 0,
            "model.depth {} halves a {rows} x {cols} image too often; lower it",
            self.depth
        );
        anyhow::ensure!(
            self.crop >= 4 && self.crop % 2 == 0 && self.crop % unit == 0,
            "model.crop is {}; give an even size divisible by 2^depth = {unit}",
            self.crop
        );
        anyhow::ensure!(
            self.width > 0 && self.features > 0 && self.rotations > 0 && self.max_words > 0,
            "model.width, features, rotations and max_words must be above 0"
        );
        Ok(())
    }
}

/// The learning rate over the steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// Warm-up, then a cosine down to a tenth.
    Cosine,
    /// Warm-up, then a tenth of the rate for the last third of the steps.
    Step,
}

/// How training goes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Optimiser steps.
    pub steps: u64,
    /// Samples per step.
    pub batch: usize,
    /// Adam's learning rate.
    pub lr: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Steps of linear warm-up.
    pub warmup: u64,
    /// Seed of batch order and augmentation.
    pub seed: u64,
    /// Random rotation of image and labels, standard deviation in degrees (SE(2) augmentation).
    pub rotate_deg: f64,
    /// Random shift, at most this many model pixels each way.
    pub shift_px: i64,
    /// Fraction of seeds held out for validation.
    pub validation: f64,
    /// Steps between validation losses and checkpoints.
    pub every: u64,
    /// Loader threads decoding PNGs and augmenting.
    pub loaders: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 2000,
            batch: 8,
            lr: 1e-3,
            schedule: Schedule::Cosine,
            warmup: 50,
            seed: 0,
            rotate_deg: 0.0,
            shift_px: 4,
            validation: 0.1,
            every: 100,
            loaders: 2,
        }
    }
}

impl TrainConfig {
    /// The learning rate at `step`.
    pub fn lr_at(&self, step: u64) -> f64 {
        if step < self.warmup {
            return self.lr * (step + 1) as f64 / self.warmup as f64;
        }
        let t =
            (step - self.warmup) as f64 / (self.steps.saturating_sub(self.warmup)).max(1) as f64;
        match self.schedule {
            Schedule::Cosine => {
                self.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
            }
            Schedule::Step => {
                if t < 2.0 / 3.0 {
                    self.lr
                } else {
                    self.lr * 0.1
                }
            }
        }
    }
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

/// Applies `KEY=VALUE` settings (`model.width=32`, `train.lr=0.0005`) to both tables.
pub fn apply_settings(
    model: &mut ModelConfig,
    train: &mut TrainConfig,
    settings: &[String],
) -> anyhow::Result<()> {
    let mut m = serde_json::to_value(&*model)?;
    let mut t = serde_json::to_value(&*train)?;
    for setting in settings {
        let (key, raw) = setting.split_once('=').ok_or_else(|| {
            anyhow::anyhow!("--set {setting}: expected KEY=VALUE, e.g. model.width=32")
        })?;
        let (table, field) = key.split_once('.').ok_or_else(|| {
            anyhow::anyhow!("--set {setting}: the key needs a table, model. or train.")
        })?;
        let target = match table {
            "model" => &mut m,
            "train" => &mut t,
            other => {
                anyhow::bail!("--set {setting}: unknown table `{other}`; use model. or train.")
            }
        };
        let map = target
            .as_object_mut()
            .ok_or_else(|| anyhow::anyhow!("internal: a table is not an object"))?;
        if !map.contains_key(field) {
            let keys: Vec<&String> = map.keys().collect();
            anyhow::bail!("--set {setting}: unknown key `{field}`; {table} has {keys:?}");
        }
        let value: serde_json::Value = serde_json::from_str(raw)
            .unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
        map.insert(field.to_string(), value);
    }
    *model = serde_json::from_value(m).map_err(|e| anyhow::anyhow!("--set: model: {e}"))?;
    *train = serde_json::from_value(t).map_err(|e| anyhow::anyhow!("--set: train: {e}"))?;
    Ok(())
}
