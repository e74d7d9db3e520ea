//! Dataset builds: the plan expanded into jobs ([`expand`]), run by an
//! [`executor::Executor`], recorded in the job table ([`table`]) and finished into
//! LeRobot metadata and the manifest ([`finalize`]), in a folder claimed by one
//! build of one job file ([`folder`]).

pub mod executor;
pub mod expand;
pub mod finalize;
pub mod folder;
pub mod table;
