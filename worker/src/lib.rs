//! The worker: runs a coordinator's build jobs through the simulator
//! (`leap-sim`) over the protocol (`leap-protocol`, [`serve`]), each job into its
//! output bytes and report ([`run_job`]); and, for people, single transitions
//! and scene renders (`run-one`, `render`).

pub mod camera_encoding;
pub mod cli;
pub mod commands;
pub mod run_job;
pub mod serve;
pub mod train_job;
pub mod trajectory_job;
