//! The coordinator: reads a job file, plans its SMSL state machine and (as the
//! roadmap lands) expands it into jobs for workers. The binary in `main.rs` only
//! parses flags and calls [`cli::run`].

pub mod atomic_file;
pub mod cli;
pub mod commands;
