//! The service's control plane: what `coordinator submit --to`, `status`,
//! `cancel`, `logs` and `schedule` send to a long-lived `coordinator serve`
//! (key [`crate::keys::CONTROL`]). One request, one reply, like the worker
//! messages, and through the same versioned codec.

use serde::{Deserialize, Serialize};

use crate::build_id::BuildId;
use crate::messages::Asset;

/// A job file on its way to the service: it needs no shared filesystem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    /// The job file's name, for messages (e.g. `river.toml`).
    pub job_name: String,
    /// The effective job file text (after `--set` overrides).
    pub job_text: String,
    /// Every asset the scene names.
    pub assets: Vec<Asset>,
    /// Share of the workers against other builds (1 = normal; 2 = twice).
    pub priority: u32,
}

/// A request to the service.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Control {
    /// Start a build of this job file (a new dataset version).
    Submit(Submission),
    /// Builds, workers, schedules; one build only when named.
    Status {
        /// A build id (`river-v3`), or all.
        build: Option<BuildId>,
    },
    /// Stop a queued or running build; its version never becomes `latest`.
    Cancel {
        /// The build id.
        build: BuildId,
    },
    /// A build's events: failures, workers, versions.
    Logs {
        /// The build id.
        build: BuildId,
    },
    /// Build this job file at the times its `[schedule]` gives.
    ScheduleAdd {
        /// The job file.
        submission: Submission,
        /// Replace a schedule of the same name (its owner's only).
        replace: bool,
    },
    /// The schedules.
    ScheduleList,
    /// Forget a schedule (by task name).
    ScheduleRemove {
        /// Its name.
        name: String,
    },
}

impl Control {
    /// Whether it changes the service (an operator's request) rather than
    /// reading it (a client's): it travels on the operator's own key.
    pub fn changes(&self) -> bool {
        match self {
            Control::Submit(_)
            | Control::Cancel { .. }
            | Control::ScheduleAdd { .. }
            | Control::ScheduleRemove { .. } => true,
            Control::Status { .. } | Control::Logs { .. } | Control::ScheduleList => false,
        }
    }

    /// Its name, as the command line says it.
    pub fn name(&self) -> &'static str {
        match self {
            Control::Submit(_) => "submit",
            Control::Status { .. } => "status",
            Control::Cancel { .. } => "cancel",
            Control::Logs { .. } => "logs",
            Control::ScheduleAdd { .. } => "schedule add",
            Control::ScheduleList => "schedule list",
            Control::ScheduleRemove { .. } => "schedule remove",
        }
    }
}

/// The service's answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ControlReply {
    /// The build was accepted.
    Submitted {
        /// Its id, e.g. `river-v3`.
        build: BuildId,
        /// Its dataset version's folder on the service's machine.
        dir: String,
    },
    /// What `status` shows.
    Status(ServiceStatus),
    /// The build was cancelled.
    Cancelled {
        /// Its id.
        build: BuildId,
    },
    /// A build's events, oldest first.
    Logs(Vec<Event>),
    /// The schedule was added (or replaced).
    ScheduleAdded(ScheduleStatus),
    /// Every schedule.
    Schedules(Vec<ScheduleStatus>),
    /// The schedule was removed.
    ScheduleRemoved {
        /// Its name.
        name: String,
    },
    /// Refused: why, and what to do.
    Refused(String),
}

/// Where a service's build is in its life. Stored, shown and printed as its
/// lower-case name (`status --json` says `"state": "running"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BuildState {
    /// Its job file is being checked and planned.
    Preparing,
    /// Its jobs are being built.
    Running,
    /// Its dataset is built; its `[train]` step runs.
    Training,
    /// Finished: its version is `latest` of its task.
    Done,
    /// Stopped by an error.
    Failed,
    /// Stopped by a user.
    Cancelled,
    /// Ended, and its folder deleted since: its schedule keeps only the last
    /// versions (`[schedule] keep_last`).
    Removed,
}

impl BuildState {
    /// Every state, in the order of a build's life.
    pub const ALL: [BuildState; 7] = [
        BuildState::Preparing,
        BuildState::Running,
        BuildState::Training,
        BuildState::Done,
        BuildState::Failed,
        BuildState::Cancelled,
        BuildState::Removed,
    ];

    /// Its lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            BuildState::Preparing => "preparing",
            BuildState::Running => "running",
            BuildState::Training => "training",
            BuildState::Done => "done",
            BuildState::Failed => "failed",
            BuildState::Cancelled => "cancelled",
            BuildState::Removed => "removed",
        }
    }

    /// The state of a name (from [`BuildState::name`]).
    pub fn parse(name: &str) -> Option<BuildState> {
        BuildState::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Whether it has ended (done, failed, cancelled or removed since).
    pub fn has_ended(self) -> bool {
        matches!(
            self,
            BuildState::Done | BuildState::Failed | BuildState::Cancelled | BuildState::Removed
        )
    }
}

impl std::fmt::Display for BuildState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The service at one moment: what `status --json` prints and `/api/status` serves.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServiceStatus {
    /// Builds, newest first.
    pub builds: Vec<BuildStatus>,
    /// Workers seen, connected ones first.
    pub workers: Vec<WorkerStatus>,
    /// Schedules by name.
    pub schedules: Vec<ScheduleStatus>,
}

/// One build.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BuildStatus {
    /// `<task>-v<version>`.
    pub id: BuildId,
    /// The task.
    pub task: String,
    /// Its dataset version number.
    pub version: u32,
    /// Where it is in its life.
    pub state: BuildState,
    /// Its share of the workers.
    pub priority: u32,
    /// `submit` or `schedule <name>`.
    pub origin: String,
    /// Its version's folder.
    pub dir: String,
    /// Milliseconds since the Unix epoch.
    pub submitted_ms: u64,
    /// When it finished, if it has.
    pub finished_ms: Option<u64>,
    /// Jobs in all.
    pub jobs: u64,
    /// Jobs committed (run or reused).
    pub jobs_done: u64,
    /// Jobs whose output an earlier version already had (no job ran).
    pub jobs_reused: u64,
    /// Jobs that ran and were committed by this build.
    pub jobs_run: u64,
    /// Demos in all.
    pub demos: u64,
    /// Demos committed.
    pub demos_done: u64,
    /// Demos per second over the last while (running builds).
    pub demos_per_s: f64,
    /// Seconds left at that rate.
    pub eta_s: Option<f64>,
    /// Workers serving it now.
    pub workers: u32,
    /// Jobs that failed for good, with why.
    pub failures: Vec<JobFailureStatus>,
    /// Why the build failed, if it did.
    pub error: Option<String>,
    /// The mean success of the version's trained policy (`[train]`), once evaluated.
    #[serde(default)]
    pub mean_success: Option<f64>,
}

/// A job that failed for good.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobFailureStatus {
    /// The job id.
    pub job: String,
    /// Its output file.
    pub output: String,
    /// Tries made.
    pub tries: u32,
    /// The last error.
    pub error: String,
}

/// One worker the service has seen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerStatus {
    /// Its name.
    pub name: String,
    /// Its host.
    pub host: String,
    /// Jobs it runs at once.
    pub slots: u32,
    /// The build it serves now.
    pub build: Option<BuildId>,
    /// Jobs it holds now.
    pub running: u32,
    /// Jobs it finished (all builds, since it was first seen).
    pub jobs_done: u64,
    /// Demos it recorded.
    pub demos_done: u64,
    /// Its demos per second while connected.
    pub demos_per_s: f64,
    /// Milliseconds since the Unix epoch.
    pub last_seen_ms: u64,
    /// Whether its liveliness token is up.
    pub connected: bool,
}

/// One schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScheduleStatus {
    /// Its name (the task's).
    pub name: String,
    /// The cron expression.
    pub cron: String,
    /// The time zone it is read in.
    pub timezone: String,
    /// The job file's name.
    pub job_name: String,
    /// When it fires next, ms since the Unix epoch.
    pub next_ms: Option<u64>,
    /// When it last fired.
    pub last_fired_ms: Option<u64>,
    /// Who added it (`alice`, `root (unverified)`; empty before owners).
    pub owner: String,
}

/// Something that happened to a build.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Milliseconds since the Unix epoch.
    pub at_ms: u64,
    /// An [`EventKind`]'s name (`submitted`, `reused`, `worker`, ...): text,
    /// so a newer service's kinds still reach an older client.
    pub kind: String,
    /// What happened, in words.
    pub message: String,
}

/// What kind of thing happened to a build (or to the service). Stored in
/// SQLite and sent as its kebab-case name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// A client or a schedule submitted it.
    Submitted,
    /// Jobs of earlier versions were linked in instead of run.
    Reused,
    /// The service restarted and took it up again.
    Resumed,
    /// A worker joined, left or moved.
    Worker,
    /// One attempt of a job failed; the job runs again.
    AttemptFailed,
    /// A job failed for good.
    JobFailed,
    /// Its dataset is built; its training step runs.
    Training,
    /// It finished.
    Done,
    /// It stopped on an error.
    Failed,
    /// A user cancelled it.
    Cancelled,
    /// A schedule could not start its build (an event of the service).
    ScheduleFailed,
    /// An old version's folder was deleted (`[schedule] keep_last`).
    Removed,
}

impl EventKind {
    /// Every kind.
    pub const ALL: [EventKind; 12] = [
        EventKind::Submitted,
        EventKind::Reused,
        EventKind::Resumed,
        EventKind::Worker,
        EventKind::AttemptFailed,
        EventKind::JobFailed,
        EventKind::Training,
        EventKind::Done,
        EventKind::Failed,
        EventKind::Cancelled,
        EventKind::ScheduleFailed,
        EventKind::Removed,
    ];

    /// Its name, as stored and shown by `coordinator logs`.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Submitted => "submitted",
            EventKind::Reused => "reused",
            EventKind::Resumed => "resumed",
            EventKind::Worker => "worker",
            EventKind::AttemptFailed => "attempt-failed",
            EventKind::JobFailed => "job-failed",
            EventKind::Training => "training",
            EventKind::Done => "done",
            EventKind::Failed => "failed",
            EventKind::Cancelled => "cancelled",
            EventKind::ScheduleFailed => "schedule-failed",
            EventKind::Removed => "removed",
        }
    }

    /// The kind of a name (from [`EventKind::name`]).
    pub fn parse(name: &str) -> Option<EventKind> {
        EventKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec;

    #[test]
    fn control_messages_round_trip() {
        let request = Control::Submit(Submission {
            job_name: "river.toml".into(),
            job_text: "[task]\nname = \"river\"\n".into(),
            assets: vec![Asset {
                path: "ur5.urdf".into(),
                bytes: vec![0, 1, 2],
            }],
            priority: 2,
        });
        let bytes = codec::encode(&request);
        assert_eq!(codec::decode::<Control>(&bytes).expect("decodes"), request);
        let reply = ControlReply::Status(ServiceStatus::default());
        let bytes = codec::encode(&reply);
        assert_eq!(
            codec::decode::<ControlReply>(&bytes).expect("decodes"),
            reply
        );
    }

    #[test]
    fn event_kinds_keep_their_names() {
        for kind in EventKind::ALL {
            assert_eq!(EventKind::parse(kind.name()), Some(kind));
        }
        let names: std::collections::HashSet<_> = EventKind::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(names.len(), EventKind::ALL.len());
        assert_eq!(EventKind::AttemptFailed.name(), "attempt-failed");
    }

    #[test]
    fn build_states_keep_their_names() {
        for state in BuildState::ALL {
            assert_eq!(BuildState::parse(state.name()), Some(state));
            assert_eq!(
                serde_json::to_string(&state).expect("json"),
                format!("\"{state}\"")
            );
        }
        assert_eq!(BuildState::parse("Running"), None);
        let ended: Vec<_> = BuildState::ALL
            .into_iter()
            .filter(|s| s.has_ended())
            .collect();
        assert_eq!(
            ended,
            [
                BuildState::Done,
                BuildState::Failed,
                BuildState::Cancelled,
                BuildState::Removed
            ]
        );
    }
}
