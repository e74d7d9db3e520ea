//! `trainer`: trains a language-conditioned Transporter on a leap dataset and
//! evaluates policies closed-loop in the simulator (see `trainer --help`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    leap_trainer::memory::retain_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .without_time()
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        // A closed stderr loses log lines; reporting that would panic.
        .log_internal_errors(false)
        .init();
    let cli = leap_trainer::cli::Cli::parse();
    leap_common::exit::exit_code(leap_trainer::cli::run(cli))
}
