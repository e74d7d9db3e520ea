//! The training job: a language-conditioned Transporter (CLIPort's recipe at a
//! settable scale) on tch, trained on a leap dataset's shards ([`data`],
//! [`model`], [`train`]), and a closed-loop evaluation that runs policies in
//! the simulator and scores them per operation ([`eval`]).

pub mod cli;
pub mod config;
pub mod data;
pub mod eval;
pub mod memory;
pub mod model;
pub mod plot;
pub mod train;
pub mod vocab;
