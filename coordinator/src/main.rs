//! `coordinator`: plans job files into SMSL state machines (see `coordinator --help`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    leap_protocol::logging::init();
    let cli = leap_coordinator::cli::Cli::parse();
    leap_common::exit::exit_code(leap_coordinator::cli::run(cli))
}
