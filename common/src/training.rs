//! How a policy is trained: the model's sizes and the training schedule as
//! settable values (`trainer train --set KEY=VALUE`, or a job file's `[train]`
//! section), so that a job file is checked at load, before any demo is
//! recorded, by the same rules the trainer applies.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Most optimiser steps (CLIPort trains 200,000).
pub const MAX_STEPS: u64 = 10_000_000;
/// Largest batch.
pub const MAX_BATCH: usize = 1024;
/// Most evaluation episodes per operation, and most whole-puzzle roll-outs.
pub const MAX_EPISODES: u32 = 10_000;
/// Most channels (`model.width`, `features`) and embedding sizes.
pub const MAX_CHANNELS: i64 = 1024;

/// Rows of the heightmap a model reads at full resolution (Ravens' 320 x 160).
pub const HEIGHTMAP_ROWS: usize = 320;
/// Its columns.
pub const HEIGHTMAP_COLS: usize = 160;

/// `[train]`: training and closed-loop evaluation as steps of a build. After the
/// dataset is committed, the coordinator hands a `train` job and then an `eval`
/// job to a worker that offers the `train` capability (`worker --train`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSpec {
    /// Optimiser steps.
    pub steps: u64,
    /// Samples per step.
    pub batch: usize,
    /// Evaluation episodes per operation.
    pub episodes: u32,
    /// Whole puzzles rolled out after the per-operation evaluation.
    pub rollouts: u32,
    /// Model and training settings, e.g. `"model.width" = 32`, `"train.lr" = 0.0005`.
    pub set: BTreeMap<String, serde_json::Value>,
}

impl Default for TrainSpec {
    fn default() -> Self {
        TrainSpec {
            steps: 2000,
            batch: 8,
            episodes: 10,
            rollouts: 0,
            set: BTreeMap::new(),
        }
    }
}

impl TrainSpec {
    /// `set` as `KEY=VALUE` settings, in key order.
    pub fn settings(&self) -> Vec<String> {
        self.set.iter().map(|(k, v)| format!("{k}={v}")).collect()
    }

    /// The model and training configuration it gives; why not, if it is unusable.
    pub fn configs(&self) -> Result<(ModelConfig, TrainConfig), String> {
        let (mut model, mut train) = (ModelConfig::default(), TrainConfig::default());
        apply_settings(&mut model, &mut train, &self.settings())?;
        train.steps = self.steps;
        train.batch = self.batch;
        model.check()?;
        train.check()?;
        if self.episodes > MAX_EPISODES || self.rollouts > MAX_EPISODES {
            return Err(format!(
                "train.episodes is {}, train.rollouts {}; give at most {MAX_EPISODES} each",
                self.episodes, self.rollouts
            ));
        }
        Ok((model, train))
    }
}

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
            (HEIGHTMAP_ROWS / self.scale) as i64,
            (HEIGHTMAP_COLS / self.scale) as i64,
        )
    }

    /// Refuses sizes the networks cannot have.
    pub fn check(&self) -> Result<(), String> {
        if !matches!(self.scale, 1 | 2 | 4) {
            return Err(format!(
                "model.scale is {}; use 1 (full resolution), 2 or 4",
                self.scale
            ));
        }
        let (rows, cols) = self.image_size();
        if self.depth > 6 {
            return Err(format!("model.depth is {}; use 1 to 6", self.depth));
        }
        let unit = 1i64 << self.depth;
        if rows % unit != 0 || cols % unit != 0 {
            return Err(format!(
                "model.depth {} halves a {rows} x {cols} image too often; lower it",
                self.depth
            ));
        }
        if self.crop < 4 || self.crop % 2 != 0 || self.crop % unit != 0 {
            return Err(format!(
                "model.crop is {}; give an even size divisible by 2^depth = {unit}",
                self.crop
            ));
        }
        if self.width <= 0 || self.features <= 0 || self.rotations <= 0 || self.max_words <= 0 {
            return Err("model.width, features, rotations and max_words must be above 0".into());
        }
        for (key, value) in [
            ("width", self.width),
            ("features", self.features),
            ("word_dim", self.word_dim),
            ("lang_dim", self.lang_dim),
        ] {
            if !(1..=MAX_CHANNELS).contains(&value) {
                return Err(format!("model.{key} is {value}; use 1 to {MAX_CHANNELS}"));
            }
        }
        if self.rotations > 360 || self.max_words > 256 || self.crop > 256 {
            return Err(format!(
                "model.rotations {}, max_words {}, crop {}: use at most 360, 256 and 256",
                self.rotations, self.max_words, self.crop
            ));
        }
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
    /// Refuses a schedule the trainer cannot run (a step that divides by
    /// zero, a rate that is no number) or one no machine finishes.
    pub fn check(&self) -> Result<(), String> {
        if !(1..=MAX_STEPS).contains(&self.steps) {
            return Err(format!(
                "train.steps is {}; use 1 to {MAX_STEPS}",
                self.steps
            ));
        }
        if !(1..=MAX_BATCH).contains(&self.batch) {
            return Err(format!(
                "train.batch is {}; use 1 to {MAX_BATCH}",
                self.batch
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0 && self.lr <= 1.0) {
            return Err(format!(
                "train.lr is {}; give a rate above 0 and at most 1, e.g. 0.001",
                self.lr
            ));
        }
        if self.every == 0 {
            return Err("train.every is 0; give the steps between checkpoints (1 or more)".into());
        }
        if !(self.rotate_deg.is_finite() && (0.0..=180.0).contains(&self.rotate_deg)) {
            return Err(format!(
                "train.rotate_deg is {}; use 0 to 180",
                self.rotate_deg
            ));
        }
        if !(0..=64).contains(&self.shift_px) {
            return Err(format!("train.shift_px is {}; use 0 to 64", self.shift_px));
        }
        if !(self.validation.is_finite() && (0.0..=0.9).contains(&self.validation)) {
            return Err(format!(
                "train.validation is {}; give the fraction of seeds held out, 0 to 0.9",
                self.validation
            ));
        }
        if !(1..=64).contains(&self.loaders) {
            return Err(format!("train.loaders is {}; use 1 to 64", self.loaders));
        }
        Ok(())
    }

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

/// Applies `KEY=VALUE` settings (`model.width=32`, `train.lr=0.0005`) to both
/// tables; an error names the setting and what the table has.
pub fn apply_settings(
    model: &mut ModelConfig,
    train: &mut TrainConfig,
    settings: &[String],
) -> Result<(), String> {
    let internal = |e: serde_json::Error| format!("internal: {e}");
    let mut m = serde_json::to_value(&*model).map_err(internal)?;
    let mut t = serde_json::to_value(&*train).map_err(internal)?;
    for setting in settings {
        let (key, raw) = setting
            .split_once('=')
            .ok_or_else(|| format!("{setting}: expected KEY=VALUE, e.g. model.width=32"))?;
        let (table, field) = key
            .split_once('.')
            .ok_or_else(|| format!("{setting}: the key needs a table, model. or train."))?;
        let target = match table {
            "model" => &mut m,
            "train" => &mut t,
            other => {
                return Err(format!(
                    "{setting}: unknown table `{other}`; use model. or train."
                ));
            }
        };
        let Some(map) = target.as_object_mut() else {
            return Err("internal: a table is not an object".into());
        };
        if !map.contains_key(field) {
            let keys: Vec<&String> = map.keys().collect();
            return Err(format!(
                "{setting}: unknown key `{field}`; {table} has {keys:?}"
            ));
        }
        let value: serde_json::Value = serde_json::from_str(raw)
            .unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
        // A job file's `nan` or `inf` arrives as null (JSON has no such numbers).
        if value.is_null() || matches!(raw, "nan" | "NaN" | "inf" | "-inf") {
            return Err(format!(
                "{key} = {raw}: not a finite number; give a plain number"
            ));
        }
        map.insert(field.to_string(), value);
    }
    *model = serde_json::from_value(m).map_err(|e| format!("model: {e}"))?;
    *train = serde_json::from_value(t).map_err(|e| format!("train: {e}"))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_reach_their_tables_and_bad_ones_are_named() {
        let mut spec = TrainSpec::default();
        spec.set.insert("model.width".into(), serde_json::json!(8));
        spec.set.insert("train.lr".into(), serde_json::json!(0.01));
        let (model, train) = spec.configs().expect("usable");
        assert_eq!((model.width, train.lr, train.steps), (8, 0.01, 2000));
        spec.set.insert("model.nope".into(), serde_json::json!(1));
        let e = spec.configs().expect_err("unknown key");
        assert!(e.contains("unknown key `nope`"), "{e}");
        let mut spec = TrainSpec::default();
        spec.set.insert("model.crop".into(), serde_json::json!(3));
        assert!(spec.configs().expect_err("odd crop").contains("model.crop"));
        let mut spec = TrainSpec::default();
        spec.set.insert("model.depth".into(), serde_json::json!(70));
        assert!(spec.configs().expect_err("deep").contains("model.depth"));
    }

    /// What an adversarial tester put in `[train]`: each refused at load,
    /// naming the setting, instead of failing after the dataset is built.
    #[test]
    fn settings_no_trainer_can_run_are_refused() {
        let refused = |spec: TrainSpec, names: &str| {
            let e = spec.configs().expect_err(names);
            assert!(e.contains(names), "{names}: {e}");
        };
        let with = |key: &str, value: serde_json::Value| {
            let mut spec = TrainSpec::default();
            spec.set.insert(key.into(), value);
            spec
        };
        refused(
            TrainSpec {
                batch: 100_000_000_000,
                ..TrainSpec::default()
            },
            "train.batch",
        );
        refused(
            TrainSpec {
                steps: u64::MAX,
                ..TrainSpec::default()
            },
            "train.steps",
        );
        refused(
            TrainSpec {
                steps: 0,
                ..TrainSpec::default()
            },
            "train.steps",
        );
        refused(
            TrainSpec {
                rollouts: 100_000_000,
                ..TrainSpec::default()
            },
            "train.rollouts",
        );
        refused(
            with("model.width", serde_json::json!(100_000_000)),
            "model.width",
        );
        refused(with("train.every", serde_json::json!(0)), "train.every");
        refused(with("train.lr", serde_json::json!(-1.0)), "train.lr");
        // TOML's nan becomes JSON null on its way in.
        refused(
            with("train.lr", serde_json::Value::Null),
            "not a finite number",
        );
        let (mut model, mut train) = (ModelConfig::default(), TrainConfig::default());
        let e = apply_settings(&mut model, &mut train, &["train.lr=nan".into()]).expect_err("nan");
        assert!(e.contains("not a finite number"), "{e}");
        // The defaults and the paper's scale pass.
        TrainSpec::default().configs().expect("defaults");
        TrainSpec {
            steps: 200_000,
            batch: 1,
            ..TrainSpec::default()
        }
        .configs()
        .expect("CLIPort's schedule");
    }
}
