//! `worker`: executes transitions in the simulator (see `worker --help`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .without_time()
        // Colour codes only where a person reads them.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        // A closed stderr loses log lines; reporting that would panic.
        .log_internal_errors(false)
        .init();
    let cli = leap_worker::cli::Cli::parse();
    match leap_worker::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed stdout (`| head`) is not a failure.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            leap_common::note!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
