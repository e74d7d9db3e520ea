//! Command-line flags, each defined once with its help text, and the dispatch.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::commands;

/// leap's coordinator: turns job files into SMSL state machines and datasets.
#[derive(Debug, Parser)]
#[command(name = "coordinator", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Plan a job file: enumerate states, transitions and coverage paths (SMSL).
    Plan(PlanArgs),
}

/// Flags every subcommand that reads a job file shares.
#[derive(Debug, Args)]
pub struct JobArgs {
    /// The job file (TOML), e.g. jobs/river.toml.
    pub job: PathBuf,
    /// Override a job value, e.g. --set dataset.demos_per_transition=2 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// `coordinator plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The job file and overrides.
    #[command(flatten)]
    pub job: JobArgs,
    /// Write the SMSL state machine as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Print one JSON summary object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Plan(args) => commands::plan::run(&args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_flags_parse() {
        let cli = Cli::try_parse_from([
            "coordinator",
            "plan",
            "jobs/river.toml",
            "--out",
            "s.json",
            "--json",
            "--set",
            "dataset.demos_per_transition=2",
            "--set",
            "plan.search_steps=9",
        ])
        .expect("parses");
        let Command::Plan(args) = cli.command;
        assert_eq!(args.job.job, PathBuf::from("jobs/river.toml"));
        assert_eq!(args.out, Some(PathBuf::from("s.json")));
        assert!(args.json);
        assert_eq!(args.job.overrides.len(), 2);
    }

    #[test]
    fn plan_needs_a_job() {
        assert!(Cli::try_parse_from(["coordinator", "plan"]).is_err());
    }
}
