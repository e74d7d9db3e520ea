//! Training as a step of a build (`[train]` in the job file): once the dataset
//! is committed and finalized, a `train` job and then an `eval` job run on a
//! worker with the `train` capability (`worker --train`, which drives the
//! `trainer` program). The step is a build of its own on the same protocol,
//! recorded in the same folder journal, so a killed coordinator resumes it and
//! an unchanged dataset and `[train]` section train nothing again.

use std::path::Path;

use anyhow::{Context, bail};
use leap_common::jobs::{EVAL_JSON, Job, JobKind, MODEL_WEIGHTS};
use leap_common::training::TrainSpec;
use leap_dataset::manifest::Manifest;
use leap_dataset::shard::sha256_hex;
use leap_protocol::build_id::BuildId;
use leap_protocol::messages::{Asset, JobReport};
use serde::Serialize;

use crate::hub::build_run::BuildPlan;
use crate::hub::journal::Journal;
use crate::hub::one_build;
use crate::hub::server::HubOptions;
use crate::pipeline::intact::intact;

/// The two jobs of the training step. A train job's id hashes what the model
/// depends on: the jobs basis, the `[train]` section and the bytes of the
/// dataset it reads (shards and plan), so an unchanged dataset and section
/// reuse the model, and a changed goal or seed trains again.
pub fn jobs(basis: &str, spec: &TrainSpec, manifest: &Manifest) -> Vec<Job> {
    #[derive(Serialize)]
    struct TrainContent<'a> {
        set: &'a std::collections::BTreeMap<String, serde_json::Value>,
        batch: usize,
        data: Vec<&'a str>,
    }
    let data = manifest
        .shards
        .iter()
        .map(|s| s.sha256.as_str())
        .chain(manifest.plan_files.iter().map(|a| a.sha256.as_str()))
        .collect();
    let content = serde_json::to_string(&TrainContent {
        set: &spec.set,
        batch: spec.batch,
        data,
    })
    .unwrap_or_default();
    let train = Job::new(
        basis,
        JobKind::Train { steps: spec.steps },
        Vec::new(),
        MODEL_WEIGHTS.into(),
        &content,
    );
    let eval = Job::new(
        basis,
        JobKind::Eval {
            episodes: spec.episodes,
            rollouts: spec.rollouts,
        },
        vec![train.id.clone()],
        EVAL_JSON.into(),
        "",
    );
    vec![train, eval]
}

/// The dataset files a train job reads, with their SHA-256: the manifest, the
/// plan files and every shard.
pub fn inputs(dir: &Path, manifest: &Manifest) -> anyhow::Result<Vec<(String, String)>> {
    let path = dir.join("manifest.json");
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = vec![("manifest.json".to_string(), sha256_hex(&bytes))];
    out.extend(
        manifest
            .plan_files
            .iter()
            .map(|a| (a.path.clone(), a.sha256.clone())),
    );
    out.extend(
        manifest
            .shards
            .iter()
            .map(|s| (s.path.clone(), s.sha256.clone())),
    );
    Ok(out)
}

/// What the step gave.
pub struct Trained {
    /// The evaluation's JSON (`model/eval.json`).
    pub eval: serde_json::Value,
    /// Jobs run now (0: the model and its evaluation were up to date).
    pub jobs_run: u64,
}

/// What the training step needs of the build.
pub struct Step<'a> {
    /// The dataset build's id (the step is its [`BuildId::training_step`]).
    pub build: &'a BuildId,
    /// The job file's name.
    pub job_name: String,
    /// Its effective text.
    pub job_text: &'a str,
    /// The scene's assets (an evaluation simulates).
    pub assets: Vec<Asset>,
    /// The jobs basis of the identity.
    pub basis: &'a str,
    /// `[train]`.
    pub spec: &'a TrainSpec,
}

/// The step as a build to serve; `done(job)` is the report of a job already
/// committed, whose files are checked here before it counts.
pub fn plan(
    step: Step<'_>,
    dir: &Path,
    manifest: &Manifest,
    done: impl Fn(&Job) -> Option<JobReport>,
) -> anyhow::Result<BuildPlan> {
    let jobs = jobs(step.basis, step.spec, manifest);
    let done = jobs
        .iter()
        .map(|j| done(j).filter(|r| intact(dir, &j.output, r)))
        .collect();
    Ok(BuildPlan {
        build: step.build.training_step(),
        job_name: step.job_name,
        job_text: step.job_text.to_string(),
        assets: step.assets,
        units: vec![0; jobs.len()],
        unit: "jobs",
        capability: leap_protocol::messages::capability::TRAIN,
        train_inputs: inputs(dir, manifest)?,
        jobs,
        done,
        priority: 1,
    })
}

/// `options` for a training step's local workers: at most one `worker --train`
/// (training takes every core), with its work folder `work`, running the
/// `trainer` program (`LEAP_TRAINER`, else beside the worker program). When
/// that program is missing, no local worker, and the path looked for.
pub fn local_trainer(
    options: &HubOptions,
    work: &Path,
) -> (HubOptions, Option<std::path::PathBuf>) {
    let program = std::env::var_os("LEAP_TRAINER")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| options.worker_bin.with_file_name("trainer"));
    let mut trainer = options.clone();
    trainer.local_workers = options.local_workers.min(1);
    if trainer.local_workers > 0 && !program.exists() {
        trainer.local_workers = 0;
        return (trainer, Some(program));
    }
    // Keeps `--tls FOLDER`, if any, from the workers' flags.
    trainer.local_args.extend([
        "--train".into(),
        "--trainer".into(),
        program.display().to_string(),
        "--train-dir".into(),
        work.display().to_string(),
    ]);
    (trainer, None)
}

/// The evaluation a finished step left in `dir`.
pub fn evaluation(dir: &Path) -> anyhow::Result<serde_json::Value> {
    let path = dir.join(EVAL_JSON);
    serde_json::from_slice(
        &std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?,
    )
    .with_context(|| format!("{} is not the evaluation's JSON", path.display()))
}

/// Runs the training step of `coordinator submit` on the committed dataset in
/// `dir`, recorded in its journal.
pub fn run(
    step: Step<'_>,
    dir: &Path,
    manifest: &Manifest,
    options: &HubOptions,
) -> anyhow::Result<Trained> {
    let journal = Journal::open(dir)?;
    let plan = plan(step, dir, manifest, |j| journal.done(dir, j))?;
    let mut jobs_run = 0;
    if plan.done.iter().any(Option::is_none) {
        let (options, missing) = local_trainer(options, &dir.join(".leap/train"));
        if let Some(program) = missing {
            bail!(
                "[train] needs the trainer program {} (build it: cargo build -p leap-trainer), or LEAP_TRAINER set to it; the dataset in {} is complete",
                program.display(),
                dir.display()
            );
        }
        let served = one_build::serve(plan, &options, dir, journal)?;
        if let Some(fatal) = served.fatal {
            bail!("{fatal}; run the same submit again to go on");
        }
        if let Some(why) = failure(&served) {
            bail!(
                "{why}\nthe dataset in {} is complete; run the same submit again to retry training",
                dir.display()
            );
        }
        jobs_run = served.jobs_run;
    }
    Ok(Trained {
        eval: evaluation(dir)?,
        jobs_run,
    })
}

/// Why a served step failed, naming the job and its error.
pub fn failure(served: &crate::hub::build_run::BuildOutcome) -> Option<String> {
    let (job, f) = served.failures.first()?;
    Some(format!(
        "the training step failed: job {} ({}) after {} tries: {}",
        job.id, job.output, f.tries, f.error
    ))
}
