//! The point of it all: a policy trained for a few minutes on a CPU scores
//! clearly above random picks and places on Hanoi, closed-loop, on seeds it
//! never saw.

use crate::support::{hanoi, json, path, trainer};

#[test]
fn a_few_minutes_of_training_beat_random_on_hanoi() {
    let data = hanoi(12);
    let dir = tempfile::tempdir().expect("temp dir");
    let model = dir.path().join("m");
    let started = std::time::Instant::now();
    json(&trainer(&[
        "train",
        "--dataset",
        path(data),
        "--out",
        path(&model),
        "--steps",
        "300",
        "--json",
    ]));
    eprintln!("trained in {:.0?}", started.elapsed());
    let plot = dir.path().join("hanoi.png");
    let learned = json(&trainer(&[
        "eval",
        "--model",
        path(&model),
        "--job",
        "jobs/hanoi.toml",
        "--episodes",
        "5",
        "--json",
        "--plot",
        path(&plot),
    ]));
    let random = json(&trainer(&[
        "eval",
        "--job",
        "jobs/hanoi.toml",
        "--policy",
        "random",
        "--episodes",
        "5",
        "--json",
    ]));
    let (l, r) = (
        learned["mean_success"].as_f64().expect("a score"),
        random["mean_success"].as_f64().expect("a score"),
    );
    eprintln!("learned {l:.3}, random {r:.3}");
    assert!(
        l >= 0.5 && l >= r + 0.4,
        "learned {l} is not clearly above random {r}"
    );
    assert_eq!(&std::fs::read(&plot).expect("plot")[1..4], b"PNG");
}
