//! The hub: a dataset build's distributed core (named apart from "build",
//! which already means a dataset build, its id and `cargo build`). The plan
//! expanded into jobs ([`expand`]), served over Zenoh to worker processes
//! ([`server`]: the loop of builds, each a [`build_run`]; its Zenoh glue in
//! [`transport`], the request rules in [`handlers`], who runs what in
//! [`dispatch`], the workers seen in [`roster`], what `status` shows in
//! [`views`] and [`events`]; [`local_workers`] for the embedded default), recorded in the job journal ([`journal`], behind
//! [`job_table`]; a running train job's last checkpoint in [`checkpoints`]) and finished into LeRobot metadata and the manifest
//! ([`finalize`]), in a folder claimed by one build of one job file ([`folder`]).

pub mod build_run;
pub mod checkpoints;
pub mod commit;
pub mod dispatch;
pub mod events;
pub mod expand;
pub mod finalize;
pub mod folder;
pub mod handlers;
pub mod job_table;
pub mod journal;
pub mod local_workers;
pub mod one_build;
pub mod progress;
pub mod roster;
pub mod server;
pub mod training;
pub mod transitions;
pub mod transport;
pub mod views;
