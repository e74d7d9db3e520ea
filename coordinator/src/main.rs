//! `coordinator`: plans job files into SMSL state machines (see `coordinator --help`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    leap_protocol::logging::init();
    let cli = leap_coordinator::cli::Cli::parse();
    match leap_coordinator::cli::run(cli) {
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
            // Errors may quote a service's or a job file's text.
            let text = format!("{e:#}");
            leap_common::note!("error: {}", leap_common::printable::printable(&text));
            ExitCode::FAILURE
        }
    }
}
