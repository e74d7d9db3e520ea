//! Command-line flags, each defined once with its help text, and the dispatch.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use leap_protocol::build_id::BuildId;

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
    /// Build the dataset of a job file on worker processes (resumes a partial build).
    Submit(SubmitArgs),
    /// Summarise a built dataset; optionally write a contact sheet of observations.
    Inspect(InspectArgs),
    /// Write a dataset in another project's layout (Ravens / CLIPort episodes).
    Export(ExportArgs),
    /// Check every file a dataset's manifest lists (sizes, SHA-256, Parquet rows).
    Verify(VerifyArgs),
    /// Print the job file's JSON Schema (for TOML editors and drafting clients).
    Schema(SchemaArgs),
    /// Draft a job file from a description with a language model, checked by
    /// the loader, the planner and the simulator until it passes.
    Draft(DraftArgs),
    /// Measure the protocol: no-op jobs through real worker processes.
    BenchDispatch(BenchDispatchArgs),
    /// Run a long-lived coordinator service: builds from anywhere, schedules, versions.
    Serve(ServeArgs),
    /// Show a service's builds, workers and schedules.
    Status(StatusArgs),
    /// Cancel a service's preparing or running build.
    Cancel(BuildArgs),
    /// Show a build's events: failures, reuse, workers, its end.
    Logs(BuildArgs),
    /// Manage a service's schedules (`[schedule]` in a job file).
    #[command(subcommand)]
    Schedule(ScheduleCommand),
    /// The cluster's certificate authority: identities for mutual TLS and their roles.
    #[command(subcommand)]
    Certs(CertsCommand),
}

/// `coordinator certs ...`.
#[derive(Debug, Subcommand)]
pub enum CertsCommand {
    /// Create a certificate authority in DIR (ca.pem, ca.key, roster.toml).
    Init(CertsInitArgs),
    /// Issue an identity: DIR/NAME/ holds ca.pem, cert.pem and key.pem to mount on its machine.
    Issue(CertsIssueArgs),
    /// Let an identity in nowhere, from each coordinator's next start on.
    Deny(CertsDenyArgs),
    /// List the issued identities, their roles, expiry and the denied.
    List(CertsListArgs),
}

/// `coordinator certs init`.
#[derive(Debug, Args)]
pub struct CertsInitArgs {
    /// The CA's folder (created; keep it on one trusted machine).
    pub dir: PathBuf,
    /// Days the CA is valid.
    #[arg(long, default_value_t = 3650, value_parser = clap::value_parser!(u32).range(1..=36500))]
    pub days: u32,
}

/// `coordinator certs issue`.
#[derive(Debug, Args)]
pub struct CertsIssueArgs {
    /// The CA's folder.
    pub dir: PathBuf,
    /// The identity's name (its certificate's common name), e.g. node07.
    pub name: String,
    /// worker, client (status, logs), operator (submit, cancel, schedules) or coordinator.
    #[arg(long)]
    pub role: leap_protocol::security::Role,
    /// A host name or address it is reached at (repeatable; a coordinator's
    /// must name what workers dial; localhost and 127.0.0.1 are added).
    #[arg(long = "host", value_name = "HOST")]
    pub hosts: Vec<String>,
    /// Days the certificate is valid.
    #[arg(long, default_value_t = 365, value_parser = clap::value_parser!(u32).range(1..=36500))]
    pub days: u32,
}

/// `coordinator certs deny`.
#[derive(Debug, Args)]
pub struct CertsDenyArgs {
    /// The CA's folder.
    pub dir: PathBuf,
    /// The identity's name.
    pub name: String,
}

/// `coordinator certs list`.
#[derive(Debug, Args)]
pub struct CertsListArgs {
    /// The CA's folder.
    pub dir: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Folder of the durable state (SQLite store); created if missing.
    #[arg(long, value_name = "DIR")]
    pub state: PathBuf,
    /// Where dataset versions go: DATA/<task>/v<N>/ and DATA/<task>/latest.
    #[arg(long, value_name = "DIR", default_value = "datasets")]
    pub data: PathBuf,
    /// Local worker processes (default: one per core when listening on
    /// loopback only, none when listening beyond it).
    #[arg(long, value_parser = local_workers)]
    pub workers: Option<usize>,
    /// Serve a read-only status page (and /api/status) here: a port binds
    /// loopback (8080 is 127.0.0.1:8080); 0.0.0.0:8080 every interface (it
    /// has no authentication).
    #[arg(long, value_name = "ADDR")]
    pub http: Option<String>,
    /// The shortest time between two runs of a schedule, in seconds: a
    /// schedule that fires more often is refused.
    #[arg(long, value_name = "SECONDS", default_value_t = 60)]
    pub min_schedule_interval: u64,
    /// The most states a submitted job file may plan (its own plan.max_states
    /// applies only below this).
    #[arg(long, value_name = "N", default_value_t = 1_000_000)]
    pub max_states: u64,
    /// The most transitions a submitted job file may plan.
    #[arg(long, value_name = "N", default_value_t = 10_000_000)]
    pub max_transitions: u64,
    /// The most candidate states a submitted job file's enumeration may visit.
    #[arg(long, value_name = "N", default_value_t = 10_000_000)]
    pub max_candidates: u64,
    /// Endpoints, leases and attempts (default --listen: tcp/127.0.0.1:7447).
    #[command(flatten)]
    pub cluster: ClusterArgs,
}

/// Where a service is, and who asks.
#[derive(Debug, Args)]
pub struct ToArgs {
    /// The service's endpoint (tls/HOST:PORT with --tls).
    #[arg(long, value_name = "ENDPOINT", default_value = crate::service::client::DEFAULT_SERVICE)]
    pub to: String,
    /// This identity's folder (ca.pem, cert.pem, key.pem from `coordinator
    /// certs issue`), for a service that takes mutual TLS.
    #[arg(long, value_name = "FOLDER", env = "LEAP_TLS")]
    pub tls: Option<PathBuf>,
}

/// `coordinator status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// One build (e.g. river-v3); default all.
    pub build: Option<BuildId>,
    /// The service.
    #[command(flatten)]
    pub to: ToArgs,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator cancel` and `coordinator logs`.
#[derive(Debug, Args)]
pub struct BuildArgs {
    /// The build, e.g. river-v3.
    pub build: BuildId,
    /// The service.
    #[command(flatten)]
    pub to: ToArgs,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator schedule ...`.
#[derive(Debug, Subcommand)]
pub enum ScheduleCommand {
    /// Build a job file at the times its [schedule] gives (one schedule per task).
    Add(ScheduleAddArgs),
    /// List the schedules with their next times.
    List(ScheduleListArgs),
    /// Remove a schedule (by task name).
    Remove(ScheduleRemoveArgs),
}

/// `coordinator schedule add`.
#[derive(Debug, Args)]
pub struct ScheduleAddArgs {
    /// The job file and overrides.
    #[command(flatten)]
    pub job: JobArgs,
    /// Share of the workers its builds get (1 = normal).
    #[arg(long, default_value_t = 1)]
    pub priority: u32,
    /// Replace the task's schedule if it has one (yours only).
    #[arg(long)]
    pub replace: bool,
    /// The service.
    #[command(flatten)]
    pub to: ToArgs,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator schedule list`.
#[derive(Debug, Args)]
pub struct ScheduleListArgs {
    /// The service.
    #[command(flatten)]
    pub to: ToArgs,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator schedule remove`.
#[derive(Debug, Args)]
pub struct ScheduleRemoveArgs {
    /// The schedule's name (its task's).
    pub name: String,
    /// The service.
    #[command(flatten)]
    pub to: ToArgs,
}

/// `coordinator bench-dispatch`.
#[derive(Debug, Args)]
pub struct BenchDispatchArgs {
    /// No-op jobs to dispatch.
    #[arg(long, default_value_t = 100_000)]
    pub jobs: u64,
    /// Worker processes.
    #[arg(long, default_value_t = 2, value_parser = workers)]
    pub workers: usize,
    /// Slots per worker (jobs claimed per request).
    #[arg(long, default_value_t = 64)]
    pub slots: usize,
    /// Record committed jobs in a service's SQLite store (what `serve` does)
    /// instead of the dataset folder's journal (what `submit` does).
    #[arg(long)]
    pub store: bool,
    /// Over mutual TLS as this coordinator identity (its local workers under
    /// the same name), to measure what TLS costs.
    #[arg(long, value_name = "FOLDER")]
    pub tls: Option<PathBuf>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Where the coordinator meets its workers, and how it treats their jobs.
#[derive(Clone, Debug, Args)]
pub struct ClusterArgs {
    /// Also accept workers here, e.g. tcp/0.0.0.0:7447 (repeatable; default: a
    /// free loopback port for the local workers only).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Meet workers through a zenohd router, e.g. tcp/router:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Mutual TLS as this coordinator identity (a folder from `coordinator
    /// certs issue --role coordinator`, with its roster.toml); every endpoint
    /// is then tls/HOST:PORT and each peer may do what its role allows.
    #[arg(long, value_name = "FOLDER", env = "LEAP_TLS")]
    pub tls: Option<PathBuf>,
    /// Listen beyond loopback without TLS: anyone who reaches the port may
    /// submit, cancel, claim jobs and send results. Only on a network you trust.
    #[arg(long)]
    pub insecure: bool,
    /// Milliseconds a worker holds a job without renewing its lease.
    #[arg(long, default_value_t = 10_000)]
    pub lease_ms: u64,
    /// Tries of a job before it fails the build.
    #[arg(long, default_value_t = 3)]
    pub max_attempts: u32,
}

/// `coordinator verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The dataset folder.
    pub dir: PathBuf,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Local worker processes per core, at most: more only queue for the cores
/// (and a process limit ends them all at once).
const LOCAL_WORKERS_PER_CORE: usize = 4;

/// `--workers` of `bench-dispatch`: a count of at least one.
fn workers(text: &str) -> Result<usize, String> {
    match local_workers(text)? {
        0 => Err("0 workers would run nothing; give 1 or more".into()),
        n => Ok(n),
    }
}

/// `--workers` of `submit` and `serve`: local worker processes, at most
/// [`LOCAL_WORKERS_PER_CORE`] per core of this machine.
fn local_workers(text: &str) -> Result<usize, String> {
    let n = text
        .parse::<usize>()
        .map_err(|e| format!("`{text}` is not a count: {e}"))?;
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let most = cores * LOCAL_WORKERS_PER_CORE;
    if n > most {
        return Err(format!(
            "{n} local workers on {cores} cores: at most {most} ({LOCAL_WORKERS_PER_CORE} per core); for more, start `worker --connect ENDPOINT` on other machines"
        ));
    }
    Ok(n)
}

/// `coordinator submit`.
#[derive(Debug, Args)]
pub struct SubmitArgs {
    /// The job file and overrides.
    #[command(flatten)]
    pub job: JobArgs,
    /// Dataset folder (default: datasets/<task>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Local worker processes (default: one per core; 0 with --listen or
    /// --connect: only workers on other machines).
    #[arg(long, value_parser = local_workers)]
    pub workers: Option<usize>,
    /// Endpoints, leases and attempts.
    #[command(flatten)]
    pub cluster: ClusterArgs,
    /// Send the build to a long-lived `coordinator serve` at this endpoint
    /// instead of building here; prints the build id.
    #[arg(long, value_name = "ENDPOINT")]
    pub to: Option<String>,
    /// With --to: follow the build to its end and exit with its status.
    #[arg(long, requires = "to")]
    pub wait: bool,
    /// With --to: the build's share of the workers (1 = normal, 2 = twice).
    #[arg(long, default_value_t = 1, requires = "to")]
    pub priority: u32,
    /// Print one JSON summary object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The dataset folder.
    pub dir: PathBuf,
    /// Write a PNG contact sheet of sample observations with their goals.
    #[arg(long, value_name = "FILE")]
    pub contact_sheet: Option<PathBuf>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The dataset folder (built with `dataset.cameras = true`).
    pub dir: PathBuf,
    /// The layout to write.
    #[arg(long, value_enum, default_value = "ravens")]
    pub format: ExportFormat,
    /// The folder to write into; the episodes go to OUT/NAME-SPLIT/.
    #[arg(long)]
    pub out: PathBuf,
    /// The task name of the folder (default: the dataset's task).
    #[arg(long)]
    pub name: Option<String>,
    /// The split of the folder: CLIPort's train.py reads NAME-train and NAME-val.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Export the first N successful demos only.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Layouts `coordinator export` writes.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ExportFormat {
    /// Ravens / CLIPort: color, depth, action, reward, info pickles per episode.
    Ravens,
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

/// `coordinator schema`.
#[derive(Debug, Args)]
pub struct SchemaArgs {
    /// Write it to this file instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// `coordinator draft`.
#[derive(Debug, Args)]
pub struct DraftArgs {
    /// The task in words, e.g. "Towers of Hanoi with four rings".
    pub description: String,
    /// The job file to write (only once a draft passes every check).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// An OpenAI-compatible API's base URL (a hosted API, vLLM, llama.cpp's
    /// server, Ollama): chat completions are posted to URL/chat/completions.
    #[arg(
        long,
        env = "LEAP_DRAFT_ENDPOINT",
        default_value = "http://127.0.0.1:8000/v1"
    )]
    pub endpoint: String,
    /// The model's name as the endpoint knows it.
    #[arg(long, env = "LEAP_DRAFT_MODEL")]
    pub model: String,
    /// The environment variable holding the API key (sent as a bearer token;
    /// never logged). Unset: no key is sent (local servers).
    #[arg(long, value_name = "VAR", default_value = "LEAP_DRAFT_API_KEY")]
    pub api_key_env: String,
    /// Drafts the model may write before giving up.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=50))]
    pub rounds: u32,
    /// Job files shown to the model as examples (comma-separated; default:
    /// the shipped Hanoi and River).
    #[arg(long, value_delimiter = ',', value_name = "FILES")]
    pub examples: Vec<PathBuf>,
    /// The assets folder the job may name (default: ../assets from the output's
    /// folder, as `scene.assets` defaults).
    #[arg(long, value_name = "DIR")]
    pub assets: Option<PathBuf>,
    /// Every request and answer as JSON lines, the key redacted (default:
    /// beside the output, NAME.transcript.jsonl).
    #[arg(long, value_name = "FILE")]
    pub transcript: Option<PathBuf>,
    /// When no draft passes, write the last one to NAME.failed.toml for a person to finish.
    #[arg(long)]
    pub keep_failed: bool,
    /// Transitions the expert runs per draft (spread over the plan).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub sample: u32,
    /// Seeds (scenes) per sampled transition.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub seeds: u32,
    /// Seconds one request may take.
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(1..=3600))]
    pub timeout: u64,
    /// Tries after a request fails (a timeout, 429, 5xx), with backoff.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(0..=20))]
    pub retries: u32,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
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
    /// Draw the state machine as SVG to this file (states in layers by distance
    /// from the initial state; at most 400 are drawn).
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Print one JSON summary object on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Plan(args) => commands::plan::run(&args),
        Command::Submit(args) if args.to.is_some() => commands::remote::submit(&args),
        Command::Submit(args) => commands::submit::run(&args),
        Command::Inspect(args) => commands::inspect::run(&args),
        Command::Export(args) => commands::export::run(&args),
        Command::Verify(args) => commands::verify::run(&args),
        Command::Schema(args) => commands::schema::run(&args),
        Command::Draft(args) => crate::draft::run(&args),
        Command::BenchDispatch(args) => commands::bench_dispatch::run(&args),
        Command::Serve(args) => commands::serve::run(&args),
        Command::Status(args) => commands::remote::status(&args),
        Command::Cancel(args) => commands::remote::cancel(&args),
        Command::Logs(args) => commands::remote::logs(&args),
        Command::Schedule(cmd) => commands::remote::schedule(&cmd),
        Command::Certs(cmd) => commands::certs::run(&cmd),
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
        let Command::Plan(args) = cli.command else {
            panic!("not plan")
        };
        assert_eq!(args.job.job, PathBuf::from("jobs/river.toml"));
        assert_eq!(args.out, Some(PathBuf::from("s.json")));
        assert!(args.json);
        assert_eq!(args.job.overrides.len(), 2);
        assert_eq!(args.svg, None);
    }

    #[test]
    fn plan_svg_flag_parses() {
        let cli = Cli::try_parse_from([
            "coordinator",
            "plan",
            "jobs/river.toml",
            "--svg",
            "river.svg",
            "--out",
            "s.json",
        ])
        .expect("parses");
        let Command::Plan(args) = cli.command else {
            panic!("not plan")
        };
        assert_eq!(args.svg, Some(PathBuf::from("river.svg")));
        assert_eq!(args.out, Some(PathBuf::from("s.json")));
        assert!(Cli::try_parse_from(["coordinator", "plan", "jobs/river.toml", "--svg"]).is_err());
    }

    #[test]
    fn submit_and_inspect_flags_parse() {
        let cli = Cli::try_parse_from([
            "coordinator",
            "submit",
            "jobs/river.toml",
            "--out",
            "d",
            "--workers",
            "3",
            "--json",
            "--set",
            "dataset.demos_per_transition=2",
        ])
        .expect("parses");
        let Command::Submit(args) = cli.command else {
            panic!("not submit")
        };
        assert_eq!((args.workers, args.json), (Some(3), true));
        let cli = Cli::try_parse_from(["coordinator", "inspect", "d", "--contact-sheet", "s.png"])
            .expect("parses");
        let Command::Inspect(args) = cli.command else {
            panic!("not inspect")
        };
        assert_eq!(args.contact_sheet, Some(PathBuf::from("s.png")));
    }

    #[test]
    fn plan_needs_a_job() {
        assert!(Cli::try_parse_from(["coordinator", "plan"]).is_err());
    }
}
