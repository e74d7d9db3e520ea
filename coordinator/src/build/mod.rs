//! Dataset builds: the plan expanded into jobs ([`expand`]), run by an
//! [`executor::Executor`], recorded in the job table ([`table`]) and finished into
//! LeRobot metadata and the manifest ([`finalize`]).

pub mod executor;
pub mod expand;
pub mod finalize;
pub mod table;
