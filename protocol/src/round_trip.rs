//! Every message of the protocol and the control plane, every variant, through
//! both encodings: what one side encodes the other decodes to the same value.

use std::collections::BTreeMap;
use std::fmt::Debug;

use leap_common::jobs::{Job, JobId, JobKind};
use leap_dataset::manifest::{Artifact, Failure};
use leap_dataset::shard::ShardInfo;
use leap_dataset::stats::Moments;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::PROTOCOL_VERSION;
use crate::build_id::BuildId;
use crate::codec::{Encoding, decode_with, encode_with};
use crate::control::*;
use crate::messages::*;

fn round_trip<T: Serialize + DeserializeOwned + PartialEq + Debug>(message: T) {
    for encoding in [Encoding::Postcard, Encoding::Json] {
        let bytes = encode_with(encoding, PROTOCOL_VERSION, &message);
        assert_eq!(
            decode_with::<T>(encoding, &bytes).as_ref(),
            Ok(&message),
            "{encoding:?}"
        );
    }
}

fn asset() -> Asset {
    Asset {
        path: "assets/ur5.urdf".into(),
        bytes: vec![0, 1, 2, 255],
    }
}

fn job(kind: JobKind) -> Job {
    Job {
        id: JobId("abc123".into()),
        kind,
        inputs: vec![JobId("def456".into())],
        output: "data/chunk-000/file-000.parquet".into(),
    }
}

fn report() -> JobReport {
    let mut stats = BTreeMap::new();
    let mut moments = Moments::default();
    moments.add_vector(&[1.0, -2.5]);
    stats.insert("action".to_string(), moments);
    JobReport {
        job: JobId("abc123".into()),
        shard: Some(ShardInfo {
            path: "data/chunk-000/file-000.parquet".into(),
            rows: 12,
            bytes: 3456,
            sha256: "f".repeat(64),
        }),
        state_config: Some(Artifact {
            path: "states/seed-0.json".into(),
            sha256: "e".repeat(64),
        }),
        failures: vec![Failure {
            episode_index: 3,
            transition: 7,
            operation: "move".into(),
            seed: 1,
            reason: "the entity landed turned 40 degrees".into(),
        }],
        episode_stats: vec![stats.clone()],
        stats,
        demos_per_operation: BTreeMap::from([("move".to_string(), 11)]),
        episodes: vec![(0, "move the wolf".into())],
        frames: vec![41],
        files: vec![FileReport::of("model.safetensors", b"weights")],
    }
}

#[test]
fn every_worker_message_round_trips() {
    round_trip(Hello {
        leap_version: "0.1.0".into(),
        name: "w1".into(),
        host: "node-3".into(),
        pid: 4242,
        slots: 2,
        capabilities: vec![capability::SIM.into(), capability::TRAIN.into()],
        build: Some(BuildId::named("river-v3")),
    });
    round_trip(HelloReply::Welcome(Welcome {
        build: BuildId::version("river", 3),
        worker: 9,
        job_name: "river.toml".into(),
        job_text: "[task]\nname = \"river\"\n".into(),
        assets: vec![asset()],
        lease_ms: 30_000,
    }));
    round_trip(HelloReply::Refused("another build".into()));
    round_trip(Claim {
        worker: 7,
        max: 3,
        wait_ms: 1000,
    });
    let kinds = [
        JobKind::StateConfigs { seed: 4 },
        JobKind::Demos {
            seed: 4,
            first: 10,
            count: 30,
            file_index: 2,
            first_episode: 120,
        },
        JobKind::Train { steps: 500 },
        JobKind::Eval {
            episodes: 10,
            rollouts: 2,
        },
        JobKind::Noop { index: 5 },
    ];
    let assignments: Vec<Assignment> = kinds
        .into_iter()
        .enumerate()
        .map(|(i, kind)| Assignment {
            attempt: i as u64,
            try_number: 1,
            job: job(kind),
            inputs: vec![("states/seed-4.json".into(), "d".repeat(64))],
        })
        .collect();
    round_trip(ClaimReply::Jobs(assignments));
    for reply in [
        ClaimReply::Nothing,
        ClaimReply::Finished,
        ClaimReply::Unknown,
        ClaimReply::Moved,
    ] {
        round_trip(reply);
    }
    let mut output = JobOutput::new(report(), vec![1, 2, 3]);
    output.extra.push(asset());
    round_trip(Done {
        worker: 7,
        results: vec![
            JobResult {
                attempt: 1,
                outcome: Ok(output),
            },
            JobResult {
                attempt: 2,
                outcome: Err("the simulator panicked".into()),
            },
        ],
    });
    round_trip(DoneReply {
        accepted: vec![1],
        dropped: vec![(2, "the lease was lost".into())],
    });
    round_trip(Renew {
        worker: 7,
        attempts: vec![1, 2],
    });
    round_trip(RenewReply {
        lost: vec![2],
        known: true,
    });
    round_trip(Leave {
        worker: 7,
        holding: 2,
        handing_back: false,
    });
    round_trip(LeaveReply { known: true });
    round_trip(Fetch {
        worker: 7,
        path: "states/seed-4.json".into(),
    });
    round_trip(FetchReply::Bytes(vec![0; 300]));
    round_trip(FetchReply::Missing("not committed yet".into()));
    round_trip(JobReport::empty(&JobId("x".into())));
    round_trip(Checkpoint {
        worker: 7,
        attempt: 3,
        files: vec![asset()],
    });
    round_trip(CheckpointReply::Stored);
    round_trip(CheckpointReply::Refused("not this worker's attempt".into()));
}

#[test]
fn every_control_message_round_trips() {
    let submission = Submission {
        job_name: "river.toml".into(),
        job_text: "[task]\nname = \"river\"\n".into(),
        assets: vec![asset()],
        priority: 2,
    };
    for request in [
        Control::Submit(submission.clone()),
        Control::Status { build: None },
        Control::Status {
            build: Some(BuildId::named("river-v3")),
        },
        Control::Cancel {
            build: BuildId::version("river", 3),
        },
        Control::Logs {
            build: BuildId::version("river", 3),
        },
        Control::ScheduleAdd {
            submission,
            replace: true,
        },
        Control::ScheduleList,
        Control::ScheduleRemove {
            name: "river".into(),
        },
    ] {
        round_trip(request);
    }
    let schedule = ScheduleStatus {
        name: "river".into(),
        cron: "0 2 * * *".into(),
        timezone: "UTC".into(),
        job_name: "river.toml".into(),
        next_ms: Some(1_800_000_000_000),
        last_fired_ms: None,
        owner: "alice".into(),
    };
    let status = ServiceStatus {
        builds: vec![BuildStatus {
            id: BuildId::version("river", 3),
            task: "river".into(),
            version: 3,
            state: BuildState::Running,
            priority: 1,
            origin: "submit".into(),
            dir: "/data/river/v3".into(),
            submitted_ms: 1,
            finished_ms: None,
            jobs: 10,
            jobs_done: 4,
            jobs_reused: 1,
            jobs_run: 3,
            demos: 184,
            demos_done: 60,
            demos_per_s: 12.5,
            eta_s: Some(9.8),
            workers: 2,
            failures: vec![JobFailureStatus {
                job: "abc123".into(),
                output: "data/chunk-000/file-001.parquet".into(),
                tries: 3,
                error: "the simulator panicked".into(),
            }],
            error: None,
            mean_success: Some(0.97),
        }],
        workers: vec![WorkerStatus {
            name: "w1".into(),
            host: "node-3".into(),
            slots: 2,
            build: Some(BuildId::named("river-v3")),
            running: 1,
            jobs_done: 4,
            demos_done: 60,
            demos_per_s: 6.0,
            last_seen_ms: 2,
            connected: true,
        }],
        schedules: vec![schedule.clone()],
    };
    for reply in [
        ControlReply::Submitted {
            build: BuildId::version("river", 3),
            dir: "/data/river/v3".into(),
        },
        ControlReply::Status(status),
        ControlReply::Cancelled {
            build: BuildId::version("river", 3),
        },
        ControlReply::Logs(vec![Event {
            at_ms: 5,
            kind: "submitted".into(),
            message: "by submit".into(),
        }]),
        ControlReply::ScheduleAdded(schedule.clone()),
        ControlReply::Schedules(vec![schedule]),
        ControlReply::ScheduleRemoved {
            name: "river".into(),
        },
        ControlReply::Refused("no such build".into()),
    ] {
        round_trip(reply);
    }
}
