//! Fault injection for the fault tests (documented in docs/protocol.md): a job
//! whose output path contains `LEAP_FAULT_ABORT_JOB` kills this process; one
//! that contains `LEAP_FAULT_CORRUPT_ONCE` (`LEAP_FAULT_TRUNCATE_ONCE`) sends a
//! flipped (truncated) output on its first try; one that contains
//! `LEAP_FAULT_SLOW_JOB` takes a fifth of a second more per demo (a long job to
//! cancel).

pub(super) struct Faults {
    pub(super) abort: Option<String>,
    pub(super) corrupt_once: Option<String>,
    pub(super) truncate_once: Option<String>,
    pub(super) slow: Option<String>,
}

impl Faults {
    pub(super) fn from_env() -> Faults {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        Faults {
            abort: var("LEAP_FAULT_ABORT_JOB"),
            corrupt_once: var("LEAP_FAULT_CORRUPT_ONCE"),
            truncate_once: var("LEAP_FAULT_TRUNCATE_ONCE"),
            slow: var("LEAP_FAULT_SLOW_JOB"),
        }
    }
}
