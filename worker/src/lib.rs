//! The worker: executes transition jobs through the simulator (`leap-sim`) and
//! reports what happened. Today it runs single transitions and renders scenes for
//! people to look at; the job loop over Zenoh and the Parquet writer come next.

pub mod cli;
pub mod commands;
pub mod run_job;
