//! A dataset build's steps, whichever host runs it (the one-shot `submit` or
//! the service): the checks before anything is written (and the one
//! `BuildPlan` a checked job gives), the settling check the worker program
//! runs for them, the jobs a machine expands into, the folder a build claims
//! and what it already holds, the one rule for an intact committed job, the
//! build's end (finishing a dataset from its committed reports, or why not),
//! the training step, the local worker processes, and the worker program run
//! for one answer. The distributed loop that serves the jobs is
//! [`crate::hub`].

pub mod check;
pub mod expand;
pub mod finalize;
pub mod finish;
pub mod folder;
pub mod intact;
pub mod local_workers;
pub mod resume;
pub mod settling;
pub mod training;
pub mod worker_call;
