//! Command-line flags, each defined once with its help text, and the dispatch.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use leap_protocol::build_id::BuildId;

use crate::commands;

/// leap's worker: runs a coordinator's build jobs (`--connect`), or simulates
/// single transitions of a job file (subcommands).
#[derive(Debug, Parser)]
#[command(
    name = "worker",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
pub struct Cli {
    /// Serve builds of a coordinator.
    #[command(flatten)]
    pub serve: ServeArgs,
    /// Or do one thing.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// `worker --connect ENDPOINT`: a long-lived worker.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The coordinator's (or a zenohd router's) endpoint, e.g. tcp/10.0.0.5:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// Mutual TLS as this identity: a folder with ca.pem, cert.pem and key.pem
    /// from `coordinator certs issue --role worker` (the endpoint is then tls/HOST:PORT).
    #[arg(long, value_name = "FOLDER", env = "LEAP_TLS")]
    pub tls: Option<PathBuf>,
    /// Jobs to run at once (default: one per core).
    #[arg(long)]
    pub slots: Option<usize>,
    /// Name in the coordinator's logs (default: HOST-PID).
    #[arg(long)]
    pub name: Option<String>,
    /// Serve only this build id (as the coordinator logs it).
    #[arg(long, value_name = "ID")]
    pub build: Option<BuildId>,
    /// Seconds to look for a coordinator before giving up.
    #[arg(long, default_value_t = 60)]
    pub connect_timeout: u64,
    /// After a build finishes, wait for the next one instead of exiting.
    #[arg(long)]
    pub stay: bool,
    /// Offer only the `train` capability: run a build's train and eval jobs
    /// through the `trainer` program (one at a time unless --slots says more).
    #[arg(long)]
    pub train: bool,
    /// The `trainer` program (default: LEAP_TRAINER, else beside this program).
    #[arg(long, value_name = "PATH", requires = "train")]
    pub trainer: Option<PathBuf>,
    /// Work folder of training jobs: fetched datasets and checkpoints, kept so
    /// that a job run again here resumes (default: ~/.cache/leap/train).
    #[arg(long, value_name = "DIR", requires = "train")]
    pub train_dir: Option<PathBuf>,
    /// Exit when process PID (the coordinator that started this worker) exits.
    #[arg(long, value_name = "PID", hide = true)]
    pub exit_with_parent: Option<i32>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Execute one transition from a random scene of its source state.
    RunOne(RunOneArgs),
    /// Render a state's scene to PNG files (heightmap, colour map, camera views).
    Render(RenderArgs),
    /// Leave a scene of each state that puts an entity somewhere new alone
    /// and report what does not come to rest where it is placed (the part of
    /// `coordinator plan`'s and `submit`'s scene check that needs physics).
    Settle(SettleArgs),
    /// Write the generated URDF assets into a folder.
    Assets(AssetsArgs),
}

/// The job file and its overrides.
#[derive(Debug, Args)]
pub struct JobArgs {
    /// The job file (TOML), e.g. jobs/hanoi.toml.
    pub job: PathBuf,
    /// Override a job value, e.g. --set scene.tolerance.position_m=0.02 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// `worker run-one`.
#[derive(Debug, Args)]
pub struct RunOneArgs {
    /// The job file and overrides.
    #[command(flatten)]
    pub job: JobArgs,
    /// Transition id (see `coordinator plan --out`).
    #[arg(long)]
    pub transition: u32,
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Folder for the observation PNGs and the resulting pose dictionary.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also render the three RGB-D camera views (the heightmap is always rendered).
    #[arg(long)]
    pub cameras: bool,
}

/// `worker render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The job file and overrides.
    #[command(flatten)]
    pub job: JobArgs,
    /// State id (see `coordinator plan --out`); default: the initial state.
    #[arg(long)]
    pub state: Option<u32>,
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// `worker settle`.
#[derive(Debug, Args)]
pub struct SettleArgs {
    /// The job file and overrides; as the job file `-`, a coordinator's job
    /// file and assets on standard input (the protocol's `SceneFiles`).
    #[command(flatten)]
    pub job: JobArgs,
    /// Scene seed (default: the dataset's seed, as plan and submit use).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print what was found as one JSON array on stdout, not judged: the
    /// caller refuses or warns.
    #[arg(long)]
    pub json: bool,
}

/// `worker assets`.
#[derive(Debug, Args)]
pub struct AssetsArgs {
    /// Output folder (the repository keeps them in assets/).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    let Some(command) = cli.command else {
        return commands::serve::run(&cli.serve);
    };
    match command {
        Command::RunOne(args) => commands::run_one::run(&args),
        Command::Render(args) => commands::render::run(&args),
        Command::Settle(args) => commands::settle::run(&args),
        Command::Assets(args) => {
            commands::output_folder(&args.out)?;
            let n = leap_sim::assets::write_all(&args.out).map_err(|e| {
                anyhow::anyhow!("cannot write the assets to {}: {e}", args.out.display())
            })?;
            leap_common::say!("wrote {n} assets to {}", args.out.display())?;
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_one_flags_parse() {
        let cli = Cli::try_parse_from([
            "worker",
            "run-one",
            "jobs/hanoi.toml",
            "--transition",
            "3",
            "--seed",
            "7",
            "--json",
        ])
        .expect("parses");
        let Some(Command::RunOne(args)) = cli.command else {
            panic!("not run-one")
        };
        assert_eq!((args.transition, args.seed, args.json), (3, 7, true));
        assert!(
            Cli::try_parse_from(["worker", "run-one", "jobs/hanoi.toml"]).is_err(),
            "--transition is required"
        );
    }

    #[test]
    fn render_flags_parse() {
        let cli = Cli::try_parse_from([
            "worker",
            "render",
            "jobs/hanoi.toml",
            "--state",
            "4",
            "--out",
            "x",
        ])
        .expect("parses");
        let Some(Command::Render(args)) = cli.command else {
            panic!("not render")
        };
        assert_eq!((args.state, args.seed), (Some(4), 0));
    }

    #[test]
    fn settle_flags_parse() {
        let cli = Cli::try_parse_from(["worker", "settle", "-", "--json"]).expect("parses");
        let Some(Command::Settle(args)) = cli.command else {
            panic!("not settle")
        };
        assert_eq!(args.job.job, PathBuf::from("-"));
        assert_eq!((args.seed, args.json), (None, true));
    }

    #[test]
    fn serve_flags_parse_and_exclude_subcommands() {
        let cli = Cli::try_parse_from([
            "worker",
            "--connect",
            "tcp/10.0.0.5:7447",
            "--slots",
            "4",
            "--name",
            "gpu-7",
        ])
        .expect("parses");
        assert!(cli.command.is_none());
        assert_eq!(cli.serve.connect.as_deref(), Some("tcp/10.0.0.5:7447"));
        assert_eq!(
            (cli.serve.slots, cli.serve.name.as_deref()),
            (Some(4), Some("gpu-7"))
        );
        assert!(
            Cli::try_parse_from(["worker", "--connect", "tcp/x:1", "assets", "--out", "a"])
                .is_err()
        );
    }
}
