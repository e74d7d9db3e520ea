//! Which encoding the protocol's bodies use: postcard against JSON on the two
//! messages that dominate dispatch (a claim's batch of assignments, a batch of
//! results carrying a shard). Prints ns per round trip (encode + decode) and
//! bytes; `docs/BENCHMARKS.md` keeps the figures.

use std::time::Instant;

use leap_common::jobs::{Job, JobKind};
use leap_dataset::shard::ShardInfo;
use leap_protocol::PROTOCOL_VERSION;
use leap_protocol::codec::{Encoding, decode_with, encode_with};
use leap_protocol::messages::{Assignment, ClaimReply, Done, JobOutput, JobReport, JobResult};

fn batch() -> ClaimReply {
    let jobs = (0..64u32)
        .map(|k| {
            let job = Job::new(
                "0123456789abcdef",
                JobKind::Demos {
                    seed: 3,
                    first: k * 64,
                    count: 64,
                    file_index: k,
                    first_episode: u64::from(k) * 64,
                },
                vec![leap_common::jobs::JobId("00ff00ff00ff00ff".into())],
                format!("data/chunk-000/file-{k:03}.parquet"),
                "",
            );
            Assignment {
                attempt: (7u64 << 32) | u64::from(k),
                try_number: 1,
                job,
                inputs: vec![("states/seed-000003.json".into(), "ab".repeat(32))],
            }
        })
        .collect();
    ClaimReply::Jobs(jobs)
}

fn results() -> Done {
    let mut report = JobReport::empty(&leap_common::jobs::JobId("0123456789abcdef".into()));
    let bytes: Vec<u8> = (0..200_000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    report.shard = Some(ShardInfo {
        path: "data/chunk-000/file-000.parquet".into(),
        rows: 64,
        bytes: bytes.len() as u64,
        sha256: "cd".repeat(32),
    });
    report.episodes = (0..64)
        .map(|i| (i, "move the gray ring to the blue stand".into()))
        .collect();
    Done {
        worker: 1,
        results: vec![JobResult {
            attempt: 1,
            outcome: Ok(JobOutput::new(report, bytes)),
        }],
    }
}

fn measure<T>(name: &str, message: &T, rounds: u32)
where
    T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
{
    for encoding in [Encoding::Postcard, Encoding::Json] {
        let bytes = encode_with(encoding, PROTOCOL_VERSION, message);
        let back: T = decode_with(encoding, &bytes).expect("decodes");
        assert_eq!(&back, message);
        let started = Instant::now();
        for _ in 0..rounds {
            let bytes = encode_with(encoding, PROTOCOL_VERSION, message);
            let back: T = decode_with(encoding, &bytes).expect("decodes");
            std::hint::black_box(back);
        }
        let per = started.elapsed().as_nanos() as f64 / f64::from(rounds);
        println!(
            "{name:<28} {:<9} {:>10.0} ns per encode+decode  {:>9} bytes",
            format!("{encoding:?}"),
            per,
            bytes.len()
        );
    }
}

fn main() {
    measure("claim reply, 64 jobs", &batch(), 2_000);
    measure("done, one 200 kB shard", &results(), 200);
}
