//! Command-line flags, each defined once with its help text, and the dispatch.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::commands;

/// leap's worker: simulates transitions of a job file's state machine.
#[derive(Debug, Parser)]
#[command(name = "worker", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Execute one transition from a random scene of its source state.
    RunOne(RunOneArgs),
    /// Render a state's scene to PNG files (heightmap, colour map, camera views).
    Render(RenderArgs),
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

/// `worker assets`.
#[derive(Debug, Args)]
pub struct AssetsArgs {
    /// Output folder (the repository keeps them in assets/).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::RunOne(args) => commands::run_one::run(&args),
        Command::Render(args) => commands::render::run(&args),
        Command::Assets(args) => {
            commands::output_folder(&args.out)?;
            let n = leap_sim::assets::write_all(&args.out).map_err(|e| {
                anyhow::anyhow!("cannot write the assets to {}: {e}", args.out.display())
            })?;
            crate::say!("wrote {n} assets to {}", args.out.display())?;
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
        let Command::RunOne(args) = cli.command else {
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
        let Command::Render(args) = cli.command else {
            panic!("not render")
        };
        assert_eq!((args.state, args.seed), (Some(4), 0));
    }
}
