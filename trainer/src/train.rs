//! `trainer train`: the training loop. Adam with a warm-up and a cosine (or
//! step) schedule, batches from loader threads, a validation loss on held-out
//! seeds, and checkpoints a kill cannot corrupt: weights and optimiser state as
//! `.safetensors`, `config.json`, and `state.json` written last, each atomically.
//! Batches depend on (seed, step) only and Adam's state is saved, so a resumed
//! run continues exactly where the checkpoint left off: `checkpoint.safetensors`
//! holds weights, Adam's moments and the step in one file, replaced in one rename.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor, nn};

use crate::config::{ModelConfig, SAVED_VERSION, Saved, TrainConfig};
use crate::data::{self, Batch, Dataset, Loader};
use crate::model::Transporter;
use crate::vocab::Vocabulary;

/// What `train` needs.
pub struct TrainArgs {
    /// The dataset folder.
    pub dataset: PathBuf,
    /// The model folder.
    pub out: PathBuf,
    /// The architecture.
    pub model: ModelConfig,
    /// The schedule.
    pub train: TrainConfig,
    /// Continue from the folder's checkpoint.
    pub resume: bool,
    /// Where to train.
    pub device: Device,
    /// Print one JSON object at the end.
    pub json: bool,
}

/// Progress of a model folder (`state.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct State {
    /// Steps done.
    pub step: u64,
    /// (step, training loss, validation loss) at each checkpoint.
    pub history: Vec<(u64, f64, Option<f64>)>,
}

/// The files of a model folder.
pub struct ModelFiles {
    dir: PathBuf,
}

impl ModelFiles {
    /// The files of `dir`.
    pub fn new(dir: &Path) -> ModelFiles {
        ModelFiles {
            dir: dir.to_path_buf(),
        }
    }
    /// `config.json`.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.json")
    }
    /// The weights.
    pub fn weights(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }
    fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint.safetensors")
    }
    fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }

    /// Reads `config.json`.
    pub fn read_config(&self) -> anyhow::Result<Saved> {
        let path = self.config();
        let bytes = std::fs::read(&path).with_context(|| {
            format!(
                "{} is not a model folder (no config.json); train one with `trainer train`",
                self.dir.display()
            )
        })?;
        let saved: Saved = serde_json::from_slice(&bytes)
            .with_context(|| format!("{} is not a trainer config", path.display()))?;
        anyhow::ensure!(
            saved.version == SAVED_VERSION,
            "{} is config version {}, this trainer reads {SAVED_VERSION}",
            path.display(),
            saved.version
        );
        Ok(saved)
    }
}

/// Writes through a temporary file and a rename: a kill leaves the old file or the new.
fn atomic(path: &Path, write: impl FnOnce(&Path) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The temporary keeps the extension: safetensors writers look at it.
    let tmp = path.with_file_name(format!(".tmp-{}-{name}", std::process::id()));
    write(&tmp)?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Adam, kept by hand so that its moments are saved with the weights.
pub struct Adam {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: i64,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl Adam {
    /// Adam over every variable of `vs`.
    pub fn new(vs: &nn::VarStore) -> Adam {
        let mut params: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let zeros = |p: &Tensor| p.zeros_like();
        Adam {
            m: params.iter().map(|(_, p)| zeros(p)).collect(),
            v: params.iter().map(|(_, p)| zeros(p)).collect(),
            params,
            t: 0,
        }
    }

    /// Backpropagates `loss` and updates every parameter with learning rate `lr`.
    /// The gradients come back from autograd directly (nothing accumulates in
    /// `.grad`, nothing needs zeroing), and the update is in place throughout:
    /// it runs for every parameter tensor at every step.
    pub fn backward_step(&mut self, loss: &Tensor, lr: f64) {
        let params: Vec<&Tensor> = self.params.iter().map(|(_, p)| p).collect();
        let grads = Tensor::run_backward(&[loss], &params, false, false);
        self.t += 1;
        let (c1, c2) = (
            1.0 - BETA1.powi(self.t as i32),
            1.0 - BETA2.powi(self.t as i32),
        );
        tch::no_grad(|| {
            for (((_, p), g), (m, v)) in self
                .params
                .iter_mut()
                .zip(&grads)
                .zip(self.m.iter_mut().zip(self.v.iter_mut()))
            {
                if !g.defined() {
                    continue;
                }
                // m = b1 m + (1 - b1) g; v = b2 v + (1 - b2) g^2, in place.
                let _ = m.lerp_(g, 1.0 - BETA1);
                let _ = v.lerp_(&g.square(), 1.0 - BETA2);
                // p -= lr (m / c1) / (sqrt(v / c2) + eps).
                let mut denom = v.sqrt();
                let _ = denom.g_mul_scalar_(1.0 / c2.sqrt()).g_add_scalar_(EPS);
                let _ = p.addcdiv_(&(&*m * (-lr / c1)), &denom);
            }
        });
    }

    /// Weights, moments and the step in one safetensors file.
    fn save(&self, step: u64, path: &Path) -> anyhow::Result<()> {
        let mut named: Vec<(String, Tensor)> = Vec::new();
        for ((name, p), (m, v)) in self.params.iter().zip(self.m.iter().zip(&self.v)) {
            named.push((format!("param.{name}"), p.detach()));
            named.push((format!("m.{name}"), m.shallow_clone()));
            named.push((format!("v.{name}"), v.shallow_clone()));
        }
        named.push(("t".into(), Tensor::from_slice(&[self.t])));
        named.push(("step".into(), Tensor::from_slice(&[step as i64])));
        Tensor::write_safetensors(&named, path).context("cannot write the checkpoint")
    }

    /// Restores what [`Adam::save`] wrote; the step it was taken at.
    fn load(&mut self, path: &Path) -> anyhow::Result<u64> {
        let saved: BTreeMap<String, Tensor> = Tensor::read_safetensors(path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .into_iter()
            .collect();
        tch::no_grad(|| -> anyhow::Result<u64> {
            for ((name, p), (m, v)) in self
                .params
                .iter_mut()
                .zip(self.m.iter_mut().zip(self.v.iter_mut()))
            {
                let get = |k: String| {
                    saved
                        .get(&k)
                        .with_context(|| format!("{} lacks {k}", path.display()))
                };
                p.copy_(get(format!("param.{name}"))?);
                m.copy_(get(format!("m.{name}"))?);
                v.copy_(get(format!("v.{name}"))?);
            }
            self.t = saved
                .get("t")
                .context("no Adam step in the checkpoint")?
                .int64_value(&[0]);
            Ok(saved
                .get("step")
                .context("no step in the checkpoint")?
                .int64_value(&[0]) as u64)
        })
    }
}

fn tensors(batch: &Batch, model: &ModelConfig, device: Device) -> (Tensor, Tensor, Tensor) {
    let (rows, cols) = model.image_size();
    let n = batch.len as i64;
    let input = Tensor::from_slice(&batch.inputs)
        .reshape([n, data::CHANNELS, rows, cols])
        .to_device(device);
    let tokens = Tensor::from_slice(&batch.tokens)
        .reshape([n, model.max_words])
        .to_device(device);
    let places = Tensor::from_slice(&batch.places).to_device(device);
    (input, tokens, places)
}

/// Splits the dataset's seeds: the last `fraction` (at least one, if there are
/// two or more) are held out for validation.
pub fn split_seeds(demos: &[data::Demo], fraction: f64) -> (Vec<i64>, Vec<i64>) {
    let mut seeds: Vec<i64> = demos.iter().map(|d| d.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let held = if seeds.len() >= 2 {
        ((seeds.len() as f64 * fraction).round() as usize).clamp(1, seeds.len() - 1)
    } else {
        0
    };
    let validation = seeds.split_off(seeds.len() - held);
    (seeds, validation)
}

/// Trains (or resumes) and writes the model folder.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    args.model.check().map_err(anyhow::Error::msg)?;
    args.train.check().map_err(anyhow::Error::msg)?;
    let dataset: Dataset = data::load(&args.dataset)?;
    warn_if_it_cannot_turn(&args.dataset, &args.model);
    let files = ModelFiles::new(&args.out);
    let (saved, mut state) = if args.resume {
        let saved = files.read_config()?;
        anyhow::ensure!(
            saved.task == dataset.task && saved.operations == dataset.operations,
            "{} holds a model of task `{}`; the dataset is of `{}`",
            args.out.display(),
            saved.task,
            dataset.task
        );
        // The history only; the step comes from the checkpoint.
        let state: State = std::fs::read(files.state())
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_default();
        (
            Saved {
                train: TrainConfig {
                    steps: args.train.steps,
                    ..saved.train.clone()
                },
                ..saved
            },
            state,
        )
    } else {
        if files.config().exists() {
            bail!(
                "{} already holds a model; pass --resume to continue it, or another --out",
                args.out.display()
            );
        }
        let vocab = Vocabulary::of(dataset.goals.iter().map(String::as_str));
        let (train_seeds, validation_seeds) = split_seeds(&dataset.demos, args.train.validation);
        (
            Saved {
                version: SAVED_VERSION,
                task: dataset.task.clone(),
                operations: dataset.operations.clone(),
                vocabulary: vocab.words().to_vec(),
                model: args.model.clone(),
                train: args.train.clone(),
                train_seeds,
                validation_seeds,
                dataset_identity: crate::config::DatasetIdentity::of(&args.dataset)?,
            },
            State::default(),
        )
    };
    let vocab = Arc::new(Vocabulary::from_words(saved.vocabulary.clone()));
    let model_cfg = saved.model.clone();
    let train_cfg = saved.train.clone();
    let pool: Vec<usize> = (0..dataset.demos.len())
        .filter(|&i| saved.train_seeds.contains(&dataset.demos[i].seed))
        .collect();
    let held: Vec<usize> = (0..dataset.demos.len())
        .filter(|&i| saved.validation_seeds.contains(&dataset.demos[i].seed))
        .take(64)
        .collect();
    anyhow::ensure!(
        !pool.is_empty(),
        "no demo of the training seeds {:?} in the dataset",
        saved.train_seeds
    );

    let vs = nn::VarStore::new(args.device);
    tch::manual_seed(train_cfg.seed as i64);
    let net = Transporter::new(&vs.root(), &model_cfg, vocab.size());
    let mut adam = Adam::new(&vs);
    if args.resume && files.checkpoint().exists() {
        state.step = adam.load(&files.checkpoint())?;
        state.history.retain(|h| h.0 <= state.step);
        leap_common::note!(
            "resuming from the checkpoint at step {} of {}",
            state.step,
            train_cfg.steps
        );
    } else if args.resume {
        // Killed before its first checkpoint: start over from the same seed.
        state = State::default();
    } else {
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        atomic(&files.config(), |p| {
            Ok(std::fs::write(p, serde_json::to_vec_pretty(&saved)?)?)
        })?;
    }
    let demos = Arc::new(dataset.demos);
    let validation = data::plain_batches(&demos, &held, &vocab, &model_cfg, train_cfg.batch)?;
    let mut loader = Loader::start(
        state.step,
        demos.clone(),
        Arc::new(pool),
        vocab.clone(),
        model_cfg.clone(),
        train_cfg.clone(),
    )?;

    let bar = progress(train_cfg.steps, state.step);
    let started = Instant::now();
    let first = state.step;
    let (mut recent, mut recent_n) = (0.0, 0u32);
    let mut last_val = None;
    while state.step < train_cfg.steps {
        let batch = loader.next_batch()?;
        let (input, tokens, places) = tensors(&batch, &model_cfg, args.device);
        let (a, t) = net.losses(&input, &tokens, &batch.picks, &places);
        let loss = &a + &t;
        adam.backward_step(&loss, train_cfg.lr_at(state.step));
        state.step += 1;
        recent += loss.double_value(&[]);
        recent_n += 1;
        let rate = (state.step - first) as f64 / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_position(state.step);
        bar.set_message(format!(
            "loss {:.3}, {rate:.2} steps/s",
            recent / f64::from(recent_n)
        ));
        if state.step % train_cfg.every == 0 || state.step == train_cfg.steps {
            let train_loss = recent / f64::from(recent_n);
            let val = validate(&net, &validation, &model_cfg, args.device);
            last_val = val;
            let line = format!(
                "step {}: loss {train_loss:.4} (attention {:.4}, transport {:.4}){}, {rate:.2} steps/s",
                state.step,
                a.double_value(&[]),
                t.double_value(&[]),
                val.map_or(String::new(), |v| format!(", validation {v:.4}"))
            );
            state.history.push((state.step, train_loss, val));
            (recent, recent_n) = (0.0, 0);
            save(&vs, &adam, &state, &files)?;
            // Printed once the checkpoint is durable: a kill after it resumes here.
            bar.suspend(|| leap_common::note!("{line}"));
        }
    }
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let last = state.history.last().map(|h| h.1);
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "steps": state.step, "seconds": seconds, "loss": last, "validation": last_val,
                "steps_per_second": (state.step - first) as f64 / seconds.max(1e-9), "out": args.out,
            })
        );
    } else {
        println!(
            "trained {} steps in {seconds:.1} s (loss {}) -> {}",
            state.step - first,
            last.map_or("-".into(), |l| format!("{l:.4}")),
            args.out.display()
        );
    }
    Ok(())
}

/// One rotation means every place keeps the pick's yaw: right for symmetric
/// entities only. Says so when the dataset's job file has others.
fn warn_if_it_cannot_turn(dataset: &Path, model: &ModelConfig) {
    if model.rotations > 1 {
        return;
    }
    let Ok(job) = leap_common::job_file::JobFile::load(&dataset.join("job.toml"), &[]) else {
        return;
    };
    let turned: Vec<&String> = job
        .spec
        .scene
        .iter()
        .flat_map(|s| s.entities.iter())
        .filter(|(_, e)| !e.symmetric)
        .map(|(name, _)| name)
        .collect();
    if !turned.is_empty() {
        leap_common::note!(
            "warning: model.rotations is 1, so no place can turn, but {} must land within the task's yaw tolerance; give --set model.rotations=12 or more",
            turned
                .iter()
                .map(|n| format!("`{n}`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}

fn progress(total: u64, at: u64) -> ProgressBar {
    let bar = if std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(total);
        if let Ok(style) = ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} steps {msg} (eta {eta})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar
    } else {
        ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
    };
    bar.set_position(at);
    bar
}

/// Mean loss over the validation batches (no augmentation, no gradients).
fn validate(
    net: &Transporter,
    batches: &[Batch],
    model: &ModelConfig,
    device: Device,
) -> Option<f64> {
    if batches.is_empty() {
        return None;
    }
    let total: f64 = tch::no_grad(|| {
        batches
            .iter()
            .map(|b| {
                let (input, tokens, places) = tensors(b, model, device);
                let (a, t) = net.losses(&input, &tokens, &b.picks, &places);
                (a + t).to_kind(Kind::Double).double_value(&[])
            })
            .sum()
    });
    Some(total / batches.len() as f64)
}

fn save(vs: &nn::VarStore, adam: &Adam, state: &State, files: &ModelFiles) -> anyhow::Result<()> {
    // The checkpoint is what a resume reads: one file, one rename.
    atomic(&files.checkpoint(), |p| adam.save(state.step, p))?;
    atomic(&files.weights(), |p| {
        vs.save(p).context("cannot save the weights")
    })?;
    atomic(&files.state(), |p| {
        Ok(std::fs::write(p, serde_json::to_vec_pretty(state)?)?)
    })
}
