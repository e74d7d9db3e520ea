//! The coordinator: reads a job file, plans its SMSL state machine, expands it into
//! jobs, runs them on workers and finishes the dataset. The binary in `main.rs`
//! only parses flags and calls [`cli::run`].

pub mod graph;
pub mod hub;
/// `println!` that returns an `io::Result` instead of panicking when stdout is
/// closed early (`coordinator inspect DIR | head`).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
    }};
}

pub mod cli;
pub mod commands;
pub mod service;
