//! A dataset build's steps, whichever host runs it (the one-shot `submit` or
//! the service): the jobs a machine expands into, the folder a build claims,
//! finishing a dataset from its committed reports, the training step, and
//! the local worker processes. The distributed loop that serves the jobs is
//! [`crate::hub`].

pub mod expand;
pub mod finalize;
pub mod folder;
pub mod local_workers;
pub mod training;
