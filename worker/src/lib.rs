//! The worker: executes transition jobs through the simulator (`leap-sim`) and
//! reports what happened. Today it runs single transitions and renders scenes for
//! people to look at; the job loop over Zenoh and the Parquet writer come next.

/// `println!` that returns an `io::Result` instead of panicking when stdout is
/// closed early (`coordinator inspect DIR | head`).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
    }};
}

pub mod cli;
pub mod commands;
pub mod run_job;
