//! What happens to a build while it is served, for a service's `logs`: typed
//! here, stored as an [`EventKind`]'s name and a sentence.

use leap_common::jobs::JobId;
use leap_protocol::control::EventKind;

/// Something that happened to a build being served.
#[derive(Clone, Debug, PartialEq)]
pub enum BuildEvent {
    /// A worker said hello and joined.
    WorkerJoined {
        /// Its name.
        name: String,
        /// Its host.
        host: String,
        /// Its slots.
        slots: u32,
    },
    /// A worker's liveliness token vanished.
    WorkerGone {
        /// Its name.
        name: String,
    },
    /// A worker stopping on a signal said it is leaving.
    WorkerLeaving {
        /// Its name.
        name: String,
        /// The attempts it held.
        holding: u32,
        /// Whether it hands them back instead of finishing them.
        handing_back: bool,
    },
    /// A worker that said it was leaving is gone.
    WorkerLeft {
        /// Its name.
        name: String,
    },
    /// A worker that held nothing left for a build that needs it more.
    WorkerMoved {
        /// Its name (`?` if it was unknown).
        name: String,
    },
    /// One attempt failed; the job runs again.
    AttemptFailed {
        /// The job.
        job: JobId,
        /// Its output.
        output: String,
        /// Where and why (`failed on w1: ...`, `output refused: ...`).
        why: String,
    },
    /// A job failed for good.
    JobFailed {
        /// The job.
        job: JobId,
        /// Its output.
        output: String,
        /// Attempts it had.
        tries: u32,
        /// The last attempt's error.
        error: String,
    },
}

impl BuildEvent {
    /// Its kind, as stored.
    pub fn kind(&self) -> EventKind {
        match self {
            BuildEvent::WorkerJoined { .. }
            | BuildEvent::WorkerGone { .. }
            | BuildEvent::WorkerLeaving { .. }
            | BuildEvent::WorkerLeft { .. }
            | BuildEvent::WorkerMoved { .. } => EventKind::Worker,
            BuildEvent::AttemptFailed { .. } => EventKind::AttemptFailed,
            BuildEvent::JobFailed { .. } => EventKind::JobFailed,
        }
    }

    /// It in words, as `coordinator logs` shows it.
    pub fn message(&self) -> String {
        match self {
            BuildEvent::WorkerJoined { name, host, slots } => {
                format!("worker {name} on {host} joined ({slots} slots)")
            }
            BuildEvent::WorkerGone { name } => {
                format!("worker {name} gone (its liveliness token vanished)")
            }
            BuildEvent::WorkerLeaving {
                name,
                holding,
                handing_back,
            } => {
                let what = if *handing_back {
                    "hands them back"
                } else {
                    "finishes them first"
                };
                format!(
                    "worker {name} is leaving (stopped by a signal): it holds {holding} jobs and {what}"
                )
            }
            BuildEvent::WorkerLeft { name } => format!("worker {name} left"),
            BuildEvent::WorkerMoved { name } => {
                format!("worker {name} moved to a build that needs it more")
            }
            BuildEvent::AttemptFailed { job, output, why } => format!("job {job} ({output}) {why}"),
            BuildEvent::JobFailed {
                job,
                output,
                tries,
                error,
            } => format!("job {job} ({output}) failed for good after {tries} tries: {error}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sentences `logs` showed before the events were typed.
    #[test]
    fn events_read_as_they_did() {
        let job = JobId("t0000-abc".into());
        let failed = BuildEvent::AttemptFailed {
            job: job.clone(),
            output: "data/t0000.parquet".into(),
            why: "failed on w1: boom".into(),
        };
        assert_eq!(failed.kind().name(), "attempt-failed");
        assert_eq!(
            failed.message(),
            "job t0000-abc (data/t0000.parquet) failed on w1: boom"
        );
        let gone = BuildEvent::JobFailed {
            job,
            output: "data/t0000.parquet".into(),
            tries: 3,
            error: "boom".into(),
        };
        assert_eq!(gone.kind().name(), "job-failed");
        assert_eq!(
            gone.message(),
            "job t0000-abc (data/t0000.parquet) failed for good after 3 tries: boom"
        );
        let joined = BuildEvent::WorkerJoined {
            name: "w1".into(),
            host: "node-3".into(),
            slots: 2,
        };
        assert_eq!(joined.kind().name(), "worker");
        assert_eq!(joined.message(), "worker w1 on node-3 joined (2 slots)");
    }
}
