//! `worker`: executes transitions in the simulator (see `worker --help`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    leap_protocol::logging::init();
    let cli = leap_worker::cli::Cli::parse();
    leap_common::exit::exit_code(leap_worker::cli::run(cli))
}
