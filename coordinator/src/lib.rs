//! The coordinator: reads a job file, plans its SMSL state machine, expands it into
//! jobs, runs them on workers and finishes the dataset. The binary in `main.rs`
//! only parses flags and calls [`cli::run`].

pub mod certs;
pub mod draft;
pub mod graph;
pub mod hub;
pub mod images;
pub mod pipeline;
pub mod sheet;

pub mod cli;
pub mod commands;
pub mod service;
