//! Every message of the protocol. Requests are Zenoh queries; each has one reply.
//!
//! | request (key)            | reply                  | purpose |
//! |--------------------------|------------------------|---------|
//! | [`Hello`] (`hello`)      | [`HelloReply`]         | a worker introduces itself and receives the job file and assets |
//! | [`Claim`] (`claim`)      | [`ClaimReply`]         | up to `max` jobs, held as a long poll until some are ready |
//! | [`Done`] (`done`)        | [`DoneReply`]          | finished jobs: outputs and reports, or errors |
//! | [`Renew`] (`renew`)      | [`RenewReply`]         | extend the leases of the jobs a worker holds |
//! | [`Release`] (`release`)  | [`RenewReply`]         | hand jobs back unstarted (a worker stopping) |
//! | [`Fetch`] (`input`)      | [`FetchReply`]         | a job's input file (a seed's stage-1 state configurations, a dataset to train on, a model to evaluate) |
//! | [`Checkpoint`] (`checkpoint`) | [`CheckpointReply`] | a running train job's last checkpoint, kept so the job resumes from it on any worker |

use std::collections::BTreeMap;

use leap_common::jobs::{Job, JobId};
use leap_dataset::manifest::{Artifact, Failure};
use leap_dataset::shard::ShardInfo;
use leap_dataset::stats::Moments;
use serde::{Deserialize, Serialize};

use crate::build_id::BuildId;

/// What a finished job produced, besides its output bytes: what the coordinator
/// records in its job table and merges into the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobReport {
    /// The job.
    pub job: JobId,
    /// A shard (stage 2).
    pub shard: Option<ShardInfo>,
    /// A state configuration file (stage 1).
    pub state_config: Option<Artifact>,
    /// Demos that failed verification.
    pub failures: Vec<Failure>,
    /// Per-feature moments of the shard's demos.
    pub stats: BTreeMap<String, Moments>,
    /// Demos per operation name.
    pub demos_per_operation: BTreeMap<String, u64>,
    /// (episode index, goal) of every demo, in row order.
    pub episodes: Vec<(i64, String)>,
    /// Frames of every demo, in row order, when the shard holds trajectories
    /// (empty for one-frame demos).
    #[serde(default)]
    pub frames: Vec<u64>,
    /// Per-feature moments of every trajectory demo, in row order (what
    /// leaving failed demos out of a dataset's statistics needs).
    #[serde(default)]
    pub episode_stats: Vec<BTreeMap<String, Moments>>,
    /// Files of a train or eval job: the first is the job's output, the
    /// others travel in [`JobOutput::extra`].
    #[serde(default)]
    pub files: Vec<FileReport>,
}

/// A file a job wrote, as its report vouches for it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileReport {
    /// Path inside the dataset folder.
    pub path: String,
    /// SHA-256, hex.
    pub sha256: String,
    /// Size.
    pub bytes: u64,
}

impl FileReport {
    /// The report of `bytes` written at `path`.
    pub fn of(path: &str, bytes: &[u8]) -> FileReport {
        FileReport {
            path: path.to_string(),
            sha256: leap_dataset::shard::sha256_hex(bytes),
            bytes: bytes.len() as u64,
        }
    }
}

impl JobReport {
    /// An empty report of `job` (a no-op job's, or one being filled).
    pub fn empty(job: &JobId) -> JobReport {
        JobReport {
            job: job.clone(),
            shard: None,
            state_config: None,
            failures: Vec::new(),
            stats: BTreeMap::new(),
            demos_per_operation: BTreeMap::new(),
            episodes: Vec::new(),
            frames: Vec::new(),
            episode_stats: Vec::new(),
            files: Vec::new(),
        }
    }

    /// The files this report vouches for, as (path, SHA-256): the job's output
    /// (written at `output`), then the extra files of a train or eval job.
    pub fn written(&self, output: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        if let Some((sha, _)) = self.expected_output() {
            out.push((output.to_string(), sha.to_string()));
        }
        out.extend(
            self.files
                .iter()
                .skip(1)
                .map(|f| (f.path.clone(), f.sha256.clone())),
        );
        out
    }

    /// The SHA-256 and size the output must have, if the job has an output file.
    pub fn expected_output(&self) -> Option<(&str, Option<u64>)> {
        match (&self.shard, &self.state_config, self.files.first()) {
            (Some(s), _, _) => Some((&s.sha256, Some(s.bytes))),
            (None, Some(a), _) => Some((&a.sha256, None)),
            (None, None, Some(f)) => Some((&f.sha256, Some(f.bytes))),
            (None, None, None) => None,
        }
    }
}

/// A job's report with its output file's bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobOutput {
    /// The report.
    pub report: JobReport,
    /// The bytes of the output file (`Job::output`); empty for a no-op job.
    #[serde(with = "serde_bytes")]
    pub bytes: Vec<u8>,
    /// The other files its report lists (`JobReport::files[1..]`), in order.
    #[serde(default)]
    pub extra: Vec<Asset>,
}

impl JobOutput {
    /// An output without extra files.
    pub fn new(report: JobReport, bytes: Vec<u8>) -> JobOutput {
        JobOutput {
            report,
            bytes,
            extra: Vec::new(),
        }
    }
}

/// What a worker can run.
pub mod capability {
    /// Stage-1 walks and stage-2 demos without camera views.
    pub const SIM: &str = "sim";
    /// Also the three RGB-D camera views.
    pub const CAMERAS: &str = "sim+cameras";
    /// Train and evaluate policies (`worker --train`, which drives `trainer`).
    pub const TRAIN: &str = "train";

    /// What a worker needs to build a dataset of `spec`.
    pub fn of_dataset(spec: &leap_common::job_file::DatasetSpec) -> &'static str {
        if spec.renders_cameras() { CAMERAS } else { SIM }
    }
}

/// A worker introduces itself (key `leap/hello`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// leap's version on the worker.
    pub leap_version: String,
    /// The name it was given (`--name`, default `host-pid`).
    pub name: String,
    /// Its host name.
    pub host: String,
    /// Its process id.
    pub pid: u32,
    /// Jobs it runs at once.
    pub slots: u32,
    /// What it can run ([`capability`]).
    pub capabilities: Vec<String>,
    /// The only build it will serve (`worker --build`), if pinned.
    pub build: Option<BuildId>,
}

/// The coordinator's answer to a [`Hello`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum HelloReply {
    /// Serve this build.
    Welcome(Welcome),
    /// Not this worker; why.
    Refused(String),
}

/// Everything a worker needs to run a build's jobs: no shared filesystem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Welcome {
    /// The build's id.
    pub build: BuildId,
    /// The id this worker goes by in this coordinator's run.
    pub worker: u64,
    /// The job file's name, for messages (e.g. `river.toml`).
    pub job_name: String,
    /// The effective job file text (after `--set` overrides).
    pub job_text: String,
    /// Every asset the scene names: path inside the assets folder -> bytes.
    pub assets: Vec<Asset>,
    /// How long a claimed job is held without a renewal, milliseconds.
    pub lease_ms: u64,
}

/// An asset file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Asset {
    /// Path inside the assets folder.
    pub path: String,
    /// Its bytes.
    #[serde(with = "serde_bytes")]
    pub bytes: Vec<u8>,
}

/// A job file and the files its scene reads, as a coordinator hands them to
/// `worker settle -` on its standard input: the scene check's part that
/// needs physics runs in the worker program, which links the simulator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneFiles {
    /// The job file's name, for messages (e.g. `river.toml`).
    pub job_name: String,
    /// The effective job file text (after `--set` overrides).
    pub job_text: String,
    /// Every asset the scene names.
    pub assets: Vec<Asset>,
}

/// Ask for up to `max` jobs (key `leap/build/<id>/claim`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// The worker's id from its [`Welcome`].
    pub worker: u64,
    /// Free slots.
    pub max: u32,
    /// How long the coordinator may hold the query when nothing is ready, ms.
    pub wait_ms: u64,
}

/// A job handed to a worker, under a lease.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assignment {
    /// This attempt's id: results quote it; one that is no longer current is dropped.
    pub attempt: u64,
    /// 1 for the first attempt of the job, 2 for its first retry, ...
    pub try_number: u32,
    /// The job.
    pub job: Job,
    /// Its input files: (path, SHA-256), fetched with [`Fetch`] and cached.
    pub inputs: Vec<(String, String)>,
}

/// The answer to a [`Claim`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ClaimReply {
    /// Run these.
    Jobs(Vec<Assignment>),
    /// Nothing ready within the wait; ask again.
    Nothing,
    /// The build is over: every job is done or failed.
    Finished,
    /// The coordinator does not know this worker (it restarted): say hello again.
    Unknown,
    /// Another build needs this worker more (a service sharing its workers):
    /// say hello again, whatever `--stay` says.
    Moved,
}

/// One finished attempt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// The attempt from the [`Assignment`].
    pub attempt: u64,
    /// Its output, or why it failed.
    pub outcome: Result<JobOutput, String>,
}

/// Finished jobs (key `leap/build/<id>/done`), batched.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Done {
    /// The worker.
    pub worker: u64,
    /// Results, in completion order.
    pub results: Vec<JobResult>,
}

/// The answer to a [`Done`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DoneReply {
    /// Attempts taken for commit.
    pub accepted: Vec<u64>,
    /// Attempts dropped, with the reason (late: the lease expired; a duplicate).
    pub dropped: Vec<(u64, String)>,
}

/// Extend the leases of held attempts (key `leap/build/<id>/renew`), or hand
/// them back unstarted (key `leap/build/<id>/release`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Renew {
    /// The worker.
    pub worker: u64,
    /// The attempts it holds.
    pub attempts: Vec<u64>,
}

/// The answer to a [`Renew`] or a release.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenewReply {
    /// Attempts the worker no longer holds (expired and handed to another); their
    /// results will be dropped.
    pub lost: Vec<u64>,
    /// Whether the coordinator knows the worker at all.
    pub known: bool,
}

/// A worker stopping on a signal (key `leap/build/<id>/leave`, protocol 9):
/// its coordinator logs a leaving worker as leaving, not as one that died.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Leave {
    /// The worker.
    pub worker: u64,
    /// The attempts it holds: finished first, unless `handing_back`.
    pub holding: u32,
    /// Whether it hands them back (a second signal, or a training worker)
    /// instead of finishing them.
    pub handing_back: bool,
}

/// The answer to a [`Leave`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeaveReply {
    /// Whether the coordinator knows the worker.
    pub known: bool,
}

/// Ask for a job's input file (key `leap/build/<id>/input`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fetch {
    /// The worker.
    pub worker: u64,
    /// Path inside the dataset folder.
    pub path: String,
}

/// The answer to a [`Fetch`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum FetchReply {
    /// The file's bytes.
    Bytes(#[serde(with = "serde_bytes")] Vec<u8>),
    /// Not available; why.
    Missing(String),
}

/// A running train job's last checkpoint (key `leap/build/<id>/checkpoint`):
/// the coordinator keeps it beside the dataset and lists it as the job's
/// inputs, so whichever worker runs the job next resumes from it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The worker.
    pub worker: u64,
    /// The attempt it holds.
    pub attempt: u64,
    /// The trainer's files, by name ([`leap_common::jobs::CHECKPOINT_FILES`]).
    pub files: Vec<Asset>,
}

/// The answer to a [`Checkpoint`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CheckpointReply {
    /// Kept: the next attempt starts from it.
    Stored,
    /// Not kept; why (the attempt is not the worker's, not a train job's, ...).
    Refused(String),
}
