//! What the simulator's integration tests share: the shipped tasks.

use std::path::{Path, PathBuf};

use leap_common::job_file::JobFile;
use leap_sim::runner::Simulator;

/// The shipped job file `jobs/NAME.toml`.
pub fn job_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../jobs/{name}.toml"))
}

/// The simulator of the shipped task `name`.
pub fn simulator(name: &str) -> Simulator {
    Simulator::new(&JobFile::load(&job_path(name), &[]).expect("job loads"))
        .expect("simulator builds")
}
