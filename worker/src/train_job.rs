//! Train and eval jobs on a `worker --train`: the dataset (or the model) comes
//! over the protocol into a work folder, the `trainer` program does the work in
//! a child process, and the files it wrote go back as the job's output.
//!
//! The worker drives the trainer as a program rather than linking it: libtorch
//! stays out of the worker, and a crash in training is a failed attempt, not a
//! dead worker. Each job has its own work folder (`DIR/<build>/<job id>/`),
//! kept after an attempt fails, so the next attempt on this machine resumes
//! from the trainer's last checkpoint instead of starting over. Each new
//! checkpoint also goes to the coordinator (`on_checkpoint`), which lists it as
//! the job's inputs: an attempt on another machine resumes from it too.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Component, Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use leap_common::jobs::{
    CHECKPOINT_FILES, EVAL_JSON, EVAL_PLOT, Job, MODEL_CONFIG, MODEL_STATE, MODEL_WEIGHTS,
    checkpoint_dir,
};
use leap_common::training::TrainSpec;
use leap_protocol::messages::{Asset, FileReport, JobOutput, JobReport, Welcome};

/// Where a training worker runs the trainer.
#[derive(Clone, Debug)]
pub struct Trainer {
    /// The `trainer` program.
    pub program: PathBuf,
    /// The work folder: datasets fetched, checkpoints, models.
    pub dir: PathBuf,
}

/// Inputs by path inside the dataset folder.
pub type Inputs = HashMap<String, Arc<Vec<u8>>>;

impl Trainer {
    fn work(&self, build: &str, job: &Job) -> anyhow::Result<PathBuf> {
        let dir = self.dir.join(build).join(&job.id.0);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create the work folder {}", dir.display()))?;
        Ok(dir)
    }

    /// Trains on the fetched dataset as `spec` says, resuming from the newer
    /// of this folder's checkpoint and the one the coordinator sent; hands
    /// each new checkpoint to `on_checkpoint`.
    pub fn train(
        &self,
        build: &Welcome,
        spec: &TrainSpec,
        job: &Job,
        inputs: &Inputs,
        abandoned: &(dyn Fn() -> bool + Sync),
        on_checkpoint: &(dyn Fn(Vec<Asset>) + Sync),
    ) -> anyhow::Result<JobOutput> {
        let work = self.work(&build.build, job)?;
        let dataset = work.join("dataset");
        let model = work.join("model");
        let sent_prefix = format!("{}/", checkpoint_dir(&job.id));
        let mut sent = Vec::new();
        for (path, bytes) in inputs {
            match path.strip_prefix(&sent_prefix) {
                Some(name) => sent.push(Asset {
                    path: name.to_string(),
                    bytes: bytes.to_vec(),
                }),
                None => write_inside(&dataset, path, bytes)?,
            }
        }
        if !sent.is_empty() {
            adopt_checkpoint(&model, &sent)?;
        }
        let mut args: Vec<String> = vec![
            "train".into(),
            "--dataset".into(),
            dataset.display().to_string(),
            "--out".into(),
            model.display().to_string(),
            "--steps".into(),
            spec.steps.to_string(),
            "--batch".into(),
            spec.batch.to_string(),
        ];
        for s in spec.settings() {
            args.extend(["--set".into(), s]);
        }
        // A folder with a config is a training begun by an earlier attempt.
        if model.join("config.json").exists() {
            args.push("--resume".into());
        }
        let last_sent = std::sync::Mutex::new(None::<Vec<u8>>);
        let poll = || {
            if let Some(files) = new_checkpoint(&model, spec.steps, &last_sent) {
                on_checkpoint(files);
            }
        };
        self.run(&args, abandoned, &poll)?;
        output(
            job,
            &[
                (MODEL_WEIGHTS, model.join("model.safetensors")),
                (MODEL_CONFIG, model.join("config.json")),
                (MODEL_STATE, model.join("state.json")),
            ],
        )
    }

    /// Scores the fetched model closed-loop in the simulator, in the scene of
    /// the build's job file and assets.
    pub fn eval(
        &self,
        build: &Welcome,
        job: &Job,
        inputs: &Inputs,
        abandoned: &(dyn Fn() -> bool + Sync),
    ) -> anyhow::Result<JobOutput> {
        let leap_common::jobs::JobKind::Eval { episodes, rollouts } = job.kind else {
            bail!("not an eval job");
        };
        let work = self.work(&build.build, job)?;
        for (path, bytes) in inputs {
            write_inside(&work, path, bytes)?;
        }
        let assets = work.join("assets");
        for a in &build.assets {
            write_inside(&assets, &a.path, &a.bytes)?;
        }
        let name = Path::new(&build.job_name)
            .file_name()
            .map_or_else(|| "job.toml".into(), |n| n.to_string_lossy().into_owned());
        let job_file = work.join(name);
        leap_dataset::atomic::write_if_changed(&job_file, build.job_text.as_bytes())
            .with_context(|| format!("cannot write {}", job_file.display()))?;
        let assets_toml = serde_json::to_string(&assets.display().to_string())?;
        let json = work.join(EVAL_JSON);
        let plot = work.join(EVAL_PLOT);
        let args: Vec<String> = vec![
            "eval".into(),
            "--model".into(),
            work.join("model").display().to_string(),
            "--job".into(),
            job_file.display().to_string(),
            "--set".into(),
            format!("scene.assets={assets_toml}"),
            "--episodes".into(),
            episodes.to_string(),
            "--rollouts".into(),
            rollouts.to_string(),
            "--plot".into(),
            plot.display().to_string(),
            "--json".into(),
        ];
        let stdout = self.run(&args, abandoned, &|| {})?;
        leap_dataset::atomic::write(&json, &stdout)
            .with_context(|| format!("cannot write {}", json.display()))?;
        output(job, &[(EVAL_JSON, json), (EVAL_PLOT, plot)])
    }

    /// Runs the trainer; its stdout. Its stderr (progress, losses) is this
    /// worker's. It exits when this process does: its stdin is a pipe that
    /// closes with us (`--exit-on-stdin-close`); and it is stopped (SIGTERM;
    /// its checkpoint stays for a later attempt) once `abandoned` says nobody
    /// wants the job any more. `poll` runs at each look at it (5 a second).
    fn run(
        &self,
        args: &[String],
        abandoned: &(dyn Fn() -> bool + Sync),
        poll: &(dyn Fn() + Sync),
    ) -> anyhow::Result<Vec<u8>> {
        let mut child = Command::new(&self.program)
            .args(args)
            .arg("--exit-on-stdin-close")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| {
                format!(
                    "cannot start the trainer {} (give --trainer, or set LEAP_TRAINER)",
                    self.program.display()
                )
            })?;
        tracing::info!(pid = child.id(), "trainer {}", args[0]);
        let pid = nix::unistd::Pid::from_raw(child.id() as i32);
        let started = std::time::Instant::now();
        let (ended, stopped) = (AtomicBool::new(false), AtomicBool::new(false));
        let (stdout, status) = std::thread::scope(|scope| -> anyhow::Result<_> {
            std::thread::Builder::new()
                .name("trainer-watch".into())
                .spawn_scoped(scope, || {
                    while !ended.load(Ordering::Relaxed) {
                        if abandoned() {
                            stopped.store(true, Ordering::Relaxed);
                            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
                            return;
                        }
                        poll();
                        std::thread::sleep(std::time::Duration::from_millis(200));
                    }
                })
                .context("cannot watch the trainer")?;
            let mut stdout = Vec::new();
            let read = match child.stdout.take() {
                Some(mut out) => out.read_to_end(&mut stdout).map(|_| ()),
                None => Ok(()),
            };
            let status = child.wait();
            ended.store(true, Ordering::Relaxed);
            read.context("cannot read the trainer's output")?;
            Ok((stdout, status.context("cannot wait for the trainer")?))
        })?;
        if stopped.load(Ordering::Relaxed) {
            return Err(crate::run_job::Abandoned {
                after: format!("{:.1} s of {}", started.elapsed().as_secs_f64(), args[0]),
            }
            .into());
        }
        if !status.success() {
            use std::os::unix::process::ExitStatusExt;
            match status.signal() {
                Some(sig) => bail!("the trainer was killed by signal {sig}"),
                None => bail!("the trainer failed ({status}); its errors are in this worker's log"),
            }
        }
        Ok(stdout)
    }
}

/// The step a model folder's `state.json` (`bytes`) names.
fn step_of(bytes: &[u8]) -> Option<u64> {
    serde_json::from_slice::<serde_json::Value>(bytes).ok()?["step"].as_u64()
}

/// The trainer's checkpoint in `model` if it is new since `last` and not the
/// last one (`steps`: the job ends there, and its model is the output).
/// `state.json` is read first: the trainer writes it last, so the checkpoint
/// read after it is at least as new (a resume takes its step from there).
fn new_checkpoint(
    model: &Path,
    steps: u64,
    last: &std::sync::Mutex<Option<Vec<u8>>>,
) -> Option<Vec<Asset>> {
    let state = std::fs::read(model.join("state.json")).ok()?;
    let mut last = last.lock().ok()?;
    if last.as_ref() == Some(&state) || step_of(&state)? >= steps {
        return None;
    }
    let mut files = Vec::new();
    for name in CHECKPOINT_FILES {
        let bytes = if name == "state.json" {
            state.clone()
        } else {
            std::fs::read(model.join(name)).ok()?
        };
        files.push(Asset {
            path: name.to_string(),
            bytes,
        });
    }
    *last = Some(state);
    Some(files)
}

/// Puts the coordinator's checkpoint `files` into `model` unless the folder
/// already holds one as new (an earlier attempt on this machine).
fn adopt_checkpoint(model: &Path, files: &[Asset]) -> anyhow::Result<()> {
    let file = |name: &str| files.iter().find(|f| f.path == name);
    let sent_step = file("state.json").and_then(|f| step_of(&f.bytes));
    let local_step = std::fs::read(model.join("state.json"))
        .ok()
        .and_then(|b| step_of(&b))
        .filter(|_| model.join("checkpoint.safetensors").exists());
    let Some(sent_step) = sent_step else {
        bail!("the coordinator sent a checkpoint without a step");
    };
    if local_step.is_some_and(|local| local >= sent_step) {
        return Ok(());
    }
    leap_common::note!(
        "resuming from the checkpoint the coordinator kept (step {sent_step}): another worker wrote it"
    );
    // In the trainer's order, state.json last: a kill in between leaves a
    // folder whose state is older than its checkpoint, which a resume allows.
    for name in CHECKPOINT_FILES {
        let f =
            file(name).with_context(|| format!("the coordinator's checkpoint has no {name}"))?;
        write_inside(model, name, &f.bytes)?;
    }
    Ok(())
}

/// The job's output (the first file) and its extra files, with their report.
fn output(job: &Job, files: &[(&str, PathBuf)]) -> anyhow::Result<JobOutput> {
    let mut report = JobReport::empty(&job.id);
    let mut contents = Vec::new();
    for (path, local) in files {
        let bytes = std::fs::read(local)
            .with_context(|| format!("the trainer wrote no {}", local.display()))?;
        report.files.push(FileReport::of(path, &bytes));
        contents.push(Asset {
            path: path.to_string(),
            bytes,
        });
    }
    let mut contents = contents.into_iter();
    let main = contents.next().context("a job with no file")?;
    debug_assert_eq!(main.path, job.output);
    Ok(JobOutput {
        report,
        bytes: main.bytes,
        extra: contents.collect(),
    })
}

/// Writes `bytes` at the relative `path` under `root`, refusing paths that leave it.
fn write_inside(root: &Path, path: &str, bytes: &[u8]) -> anyhow::Result<()> {
    let rel = Path::new(path);
    if !rel.components().all(|c| matches!(c, Component::Normal(_))) {
        bail!("the coordinator sent a file at {path}, outside the work folder");
    }
    let full = root.join(rel);
    if let Some(parent) = full.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    leap_dataset::atomic::write_if_changed(&full, bytes)
        .with_context(|| format!("cannot write {}", full.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checkpoint(step: u64) -> Vec<Asset> {
        CHECKPOINT_FILES
            .iter()
            .map(|name| Asset {
                path: name.to_string(),
                bytes: if *name == "state.json" {
                    format!("{{\"step\": {step}}}").into_bytes()
                } else {
                    format!("{name} {step}").into_bytes()
                },
            })
            .collect()
    }

    fn write(model: &Path, files: &[Asset]) {
        std::fs::create_dir_all(model).expect("mkdir");
        for f in files {
            std::fs::write(model.join(&f.path), &f.bytes).expect("write");
        }
    }

    #[test]
    fn each_new_checkpoint_is_sent_once_but_not_the_last() {
        let dir = tempfile::tempdir().expect("temp dir");
        let last = std::sync::Mutex::new(None);
        assert!(new_checkpoint(dir.path(), 30, &last).is_none(), "none yet");
        write(dir.path(), &checkpoint(10));
        assert_eq!(new_checkpoint(dir.path(), 30, &last), Some(checkpoint(10)));
        assert!(
            new_checkpoint(dir.path(), 30, &last).is_none(),
            "sent already"
        );
        write(dir.path(), &checkpoint(20));
        assert_eq!(new_checkpoint(dir.path(), 30, &last), Some(checkpoint(20)));
        write(dir.path(), &checkpoint(30));
        assert!(
            new_checkpoint(dir.path(), 30, &last).is_none(),
            "the end is the output"
        );
    }

    #[test]
    fn the_newer_of_the_local_and_the_sent_checkpoint_is_resumed() {
        let dir = tempfile::tempdir().expect("temp dir");
        let model = dir.path().join("model");
        let state = || std::fs::read_to_string(model.join("state.json")).expect("state");
        adopt_checkpoint(&model, &checkpoint(20)).expect("adopted into an empty folder");
        assert_eq!(state(), "{\"step\": 20}");
        adopt_checkpoint(&model, &checkpoint(10)).expect("an older one is ignored");
        assert_eq!(state(), "{\"step\": 20}");
        adopt_checkpoint(&model, &checkpoint(25)).expect("a newer one replaces it");
        assert_eq!(state(), "{\"step\": 25}");
        assert_eq!(
            std::fs::read(model.join("checkpoint.safetensors")).expect("checkpoint"),
            b"checkpoint.safetensors 25"
        );
    }

    #[test]
    fn inputs_cannot_leave_the_work_folder() {
        let dir = tempfile::tempdir().expect("temp dir");
        write_inside(dir.path(), "data/a.parquet", b"x").expect("inside");
        assert_eq!(
            std::fs::read(dir.path().join("data/a.parquet")).expect("written"),
            b"x"
        );
        for bad in ["../x", "/etc/x", "a/../../x", ""] {
            assert!(write_inside(dir.path(), bad, b"x").is_err(), "{bad}");
        }
    }
}
