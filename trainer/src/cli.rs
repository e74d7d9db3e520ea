//! Command-line flags and dispatch.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::config::{ModelConfig, TrainConfig, apply_settings};
use crate::eval::PolicyKind;

/// leap's trainer: a language-conditioned Transporter on a leap dataset, and its
/// closed-loop evaluation in the simulator.
#[derive(Debug, Parser)]
#[command(name = "trainer", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
    /// Exit when standard input closes: a `worker --train` that runs this
    /// process holds a pipe to it, so a killed worker leaves no trainer behind.
    #[arg(long, global = true, hide = true)]
    pub exit_on_stdin_close: bool,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a policy on a dataset's successful demos (resumable).
    Train(TrainFlags),
    /// Score a policy closed-loop in the simulator, per operation.
    Eval(EvalFlags),
}

/// Where and how the network runs.
#[derive(Debug, Args)]
pub struct DeviceFlags {
    /// auto (CUDA when present), cpu or cuda.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// CPU threads libtorch uses (default: its own choice).
    #[arg(long)]
    pub threads: Option<i32>,
}

/// `trainer train`.
#[derive(Debug, Args)]
pub struct TrainFlags {
    /// The dataset folder (built by `coordinator submit`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The model folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Optimiser steps (overrides train.steps).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Samples per step (overrides train.batch).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Continue the model in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Model and training settings, e.g. model.width=32, train.lr=0.0005 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub settings: Vec<String>,
    /// Print one JSON object on stdout at the end.
    #[arg(long)]
    pub json: bool,
    /// Device and threads.
    #[command(flatten)]
    pub device: DeviceFlags,
}

/// `trainer eval`.
#[derive(Debug, Args)]
pub struct EvalFlags {
    /// The model folder (for --policy model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The job file whose task is evaluated.
    #[arg(long)]
    pub job: PathBuf,
    /// Override a job value (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Episodes per operation.
    #[arg(long, default_value_t = 10)]
    pub episodes: u32,
    /// First evaluation seed (default: beyond every seed the model trained on).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Who acts: the trained model, the scripted expert, or random picks and places.
    #[arg(long, value_enum, default_value = "model")]
    pub policy: PolicyKind,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write a bar chart of success per operation to this PNG.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Also roll the policy out over N whole puzzles (the shortest solution from
    /// the initial state to the job file's [goal], or without one to the
    /// farthest state; each step from the last one's scene).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub rollouts: u32,
    /// Device and threads.
    #[command(flatten)]
    pub device: DeviceFlags,
}

fn device(flags: &DeviceFlags) -> anyhow::Result<tch::Device> {
    if let Some(n) = flags.threads {
        anyhow::ensure!(n > 0, "--threads must be at least 1");
        tch::set_num_threads(n);
    }
    crate::model::device(&flags.device)
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    if cli.exit_on_stdin_close {
        exit_when_stdin_closes();
    }
    match cli.command {
        Command::Train(f) => {
            let (mut model, mut train) = (ModelConfig::default(), TrainConfig::default());
            apply_settings(&mut model, &mut train, &f.settings)?;
            if let Some(s) = f.steps {
                train.steps = s;
            }
            if let Some(b) = f.batch {
                train.batch = b;
            }
            crate::train::run(&crate::train::TrainArgs {
                dataset: f.dataset,
                out: f.out,
                model,
                train,
                resume: f.resume,
                device: device(&f.device)?,
                json: f.json,
            })
        }
        Command::Eval(f) => crate::eval::run(&crate::eval::EvalArgs {
            model: f.model,
            job: f.job,
            overrides: f.overrides,
            episodes: f.episodes,
            seed: f.seed,
            rollouts: f.rollouts,
            policy: f.policy,
            json: f.json,
            plot: f.plot,
            device: device(&f.device)?,
        }),
    }
}

/// Exits (status 143, as a SIGTERM would) once standard input reaches its end.
fn exit_when_stdin_closes() {
    let watch = std::thread::Builder::new()
        .name("stdin-watch".into())
        .spawn(|| {
            use std::io::Read;
            let mut sink = [0u8; 64];
            let mut stdin = std::io::stdin();
            while matches!(stdin.read(&mut sink), Ok(n) if n > 0) {}
            leap_common::note!("trainer: the worker that started this process is gone; exiting");
            std::process::exit(143);
        });
    if let Err(e) = watch {
        leap_common::note!(
            "trainer: cannot watch standard input ({e}); it will not exit with its worker"
        );
    }
}
