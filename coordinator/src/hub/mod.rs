//! The hub: a dataset build's distributed core (named apart from "build",
//! which already means a dataset build, its id and `cargo build`). Jobs
//! ([`crate::pipeline::expand`]) are served over Zenoh to worker processes
//! ([`server`]: the loop of builds, each a [`build_run`]; its Zenoh glue in
//! [`transport`], the request rules in [`handlers`], who runs what in
//! [`dispatch`], the workers seen in [`roster`], what `status` shows in
//! [`views`] and [`events`]), committed ([`commit`]) and recorded in the job
//! journal ([`journal`], behind [`job_table`]; a running train job's last
//! checkpoint in [`checkpoints`]). The steps around the loop, the same for
//! both hosts, are [`crate::pipeline`].

pub mod build_run;
pub mod checkpoints;
pub mod commit;
pub mod dispatch;
pub mod events;
pub mod handlers;
pub mod job_table;
pub mod journal;
pub mod one_build;
pub mod progress;
pub mod roster;
pub mod server;
pub mod transitions;
pub mod transport;
pub mod views;
