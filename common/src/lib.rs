//! leap's shared vocabulary: the job-file model, the constraint language, the SMSL
//! planner and its coverage paths, and id types. Its only I/O is reading files.
//!
//! ```
//! use leap_common::{job_file::JobFile, smsl};
//! let job = JobFile::load("../jobs/hanoi.toml".as_ref(), &[]).unwrap();
//! let machine = smsl::plan(&job.compile().unwrap()).unwrap();
//! assert_eq!((machine.states.len(), machine.transitions.len()), (27, 78));
//! ```

/// `println!` that returns an `io::Result` instead of panicking when stdout is
/// closed early (`coordinator inspect DIR | head`): what every leap program
/// prints its results with.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
    }};
}

/// `eprintln!` that never panics: a line for the person watching (progress,
/// where a service listens, the final error). A closed stderr (`2>&-`, a
/// reader gone) loses the line instead of ending the program with a panic.
#[macro_export]
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

pub mod coverage;
pub mod exit;
pub mod expr;
pub mod identity;
pub mod ids;
pub mod job_file;
pub mod jobs;
pub mod printable;
pub mod robot;
pub mod schema;
pub mod smsl;
pub mod task;
pub mod template;
pub mod training;
pub mod validate;
