//! `coordinator submit` end to end: deterministic bytes whatever the worker count,
//! no-op re-runs, and builds killed at various moments that resume without losing
//! or duplicating anything.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use crate::support::{assert_same_files, files, repo, submit, summary};

const RIVER: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=2",
    "--set",
    "dataset.transitions_per_shard=30",
];

#[test]
fn same_job_same_bytes_whatever_the_worker_count() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    let a = summary(&submit(
        "jobs/river.toml",
        &one,
        &[RIVER, &["--workers", "1"]].concat(),
    ));
    let b = summary(&submit(
        "jobs/river.toml",
        &two,
        &[RIVER, &["--workers", "2"]].concat(),
    ));
    assert_eq!(a["demos"], 184);
    assert_eq!(
        (a["demos"].clone(), a["shards"].clone()),
        (b["demos"].clone(), b["shards"].clone())
    );
    assert!(a["bytes"].as_u64().expect("bytes") > 0);
    assert_same_files(&one, &two);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.join("manifest.json")).expect("manifest"))
            .expect("JSON");
    assert_eq!(manifest["shards"].as_array().expect("shards").len(), 8);
    assert_eq!(manifest["counts"]["demos"], 184);
}

#[test]
fn rerunning_a_complete_dataset_is_a_noop() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("river");
    let first = summary(&submit("jobs/river.toml", &out, RIVER));
    assert_eq!(first["up_to_date"], false);
    let before = files(&out);
    let modified = std::fs::metadata(out.join("manifest.json"))
        .and_then(|m| m.modified())
        .expect("mtime");
    let again = summary(&submit("jobs/river.toml", &out, RIVER));
    assert_eq!(again["up_to_date"], true);
    assert_eq!(again["demos"], first["demos"]);
    assert_eq!(files(&out), before);
    let after = std::fs::metadata(out.join("manifest.json"))
        .and_then(|m| m.modified())
        .expect("mtime");
    assert_eq!(modified, after, "the manifest was not rewritten");
}

#[test]
fn another_job_file_cannot_write_into_a_dataset() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("river");
    summary(&submit("jobs/river.toml", &out, RIVER));
    let other = submit(
        "jobs/river.toml",
        &out,
        &["--set", "dataset.demos_per_transition=3"],
    );
    assert_eq!(other.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&other.stderr).contains("holds a dataset of another job file"));
}

/// Starts `coordinator submit jobs/hanoi.toml` in the background.
fn start_build(out: &Path, args: &[&str], stderr: Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args([
            "submit",
            "jobs/hanoi.toml",
            "--out",
            out.to_str().expect("utf-8"),
        ])
        .args(args)
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .expect("coordinator starts")
}

/// Kills the build (SIGKILL) after its `lines`-th progress line, then lets it finish.
fn killed_then_resumed(out: &Path, args: &[&str], lines: usize) {
    let mut child = start_build(out, args, Stdio::piped());
    let stderr = child.stderr.take().expect("piped");
    let mut seen = 0;
    for line in BufReader::new(stderr).lines() {
        if line.expect("utf-8").starts_with("progress:") {
            seen += 1;
            if seen == lines {
                child.kill().expect("kill");
                break;
            }
        }
    }
    child.wait().expect("reaped");
    let resumed = summary(&submit("jobs/hanoi.toml", out, args));
    assert_eq!(resumed["up_to_date"], false);
}

#[test]
fn killed_builds_resume_without_loss_or_duplicates() {
    let args = [
        "--set",
        "dataset.demos_per_transition=3",
        "--set",
        "dataset.transitions_per_shard=8",
        "--workers",
        "2",
    ];
    let dir = tempfile::tempdir().expect("temp dir");
    let reference = dir.path().join("reference");
    let started = std::time::Instant::now();
    let full = summary(&submit("jobs/hanoi.toml", &reference, &args));
    let build_time = started.elapsed();
    assert_eq!(full["demos"], 3 * 78);
    // At fixed points of the progress (during stage 2) ...
    for lines in [1, 4, 8] {
        let out = dir.path().join(format!("killed-{lines}"));
        killed_then_resumed(&out, &args, lines);
        assert_same_files(&reference, &out);
    }
    // ... and at pseudo-random moments of the wall time (start-up, stage 1, stage 2).
    let mut x = 0x9e37_79b9_7f4a_7c15_u64 ^ u64::from(std::process::id());
    for k in 0..3 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let fraction = (x % 1000) as f64 / 1000.0 * 0.9;
        let delay = build_time.mul_f64(fraction);
        eprintln!("kill {k}: after {delay:?} of a {build_time:?} build");
        let out = dir.path().join(format!("killed-at-{k}"));
        killed_after(&out, &args, delay);
        assert_same_files(&reference, &out);
    }
}

/// Kills the build (SIGKILL) after `delay` of wall time, then lets it finish.
fn killed_after(out: &Path, args: &[&str], delay: std::time::Duration) {
    let mut child = start_build(out, args, Stdio::null());
    // The kill moment itself is what is being varied; nothing waits on it.
    std::thread::sleep(delay);
    let _ = child.kill();
    child.wait().expect("reaped");
    summary(&submit("jobs/hanoi.toml", out, args));
}

#[test]
fn random_placement_matches_demos_per_operation() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (smsl, random) = (dir.path().join("smsl"), dir.path().join("random"));
    let built = submit(
        "jobs/chess.toml",
        &smsl,
        &["--set", "dataset.demos_per_transition=1"],
    );
    summary(&built);
    // Chess as the paper counts it: states the initial one never reaches are
    // built too, and the build says so (it said nothing).
    let said = String::from_utf8_lossy(&built.stderr);
    assert!(
        said.contains("note: 48 of 90 states are unreachable from the initial state (")
            && said.contains("their demos are recorded too"),
        "{said}"
    );
    let r = summary(&submit(
        "jobs/chess.toml",
        &random,
        &[
            "--set",
            "dataset.demos_per_transition=1",
            "--set",
            "dataset.mode=random-placement",
        ],
    ));
    assert_eq!(r["mode"], "random-placement");
    let per_op = |d: &Path| {
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("manifest.json")).expect("manifest"))
                .expect("JSON");
        m["demos_per_operation"].clone()
    };
    assert_eq!(per_op(&smsl), per_op(&random));
    assert!(
        !random.join("states").exists(),
        "random placement has no stage 1"
    );
}

/// A dry run sends a real build's jobs through the coordinator and its
/// workers, none of which simulates: a job file without `[scene]` runs, and
/// the dataset it writes holds no shard and verifies.
#[test]
fn a_dry_run_runs_every_job_and_simulates_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("dry");
    let seeds_and_chunks = [
        "--set",
        "dataset.demos_per_transition=3",
        "--set",
        "dataset.transitions_per_shard=10",
        "--set",
        "dataset.mode=dry-run",
    ];
    let r = summary(&submit("jobs/river.toml", &out, &seeds_and_chunks));
    // 3 seeds x ceil(92 / 10) chunks, no stage 1.
    assert_eq!(r["jobs_run"], 30, "{r}");
    assert_eq!(r["mode"], "dry-run");
    assert_eq!(r["demos"], 0, "{r}");
    assert!(!out.join("data").exists() && !out.join("states").exists());
    let verify = crate::support::coordinator(&["verify", out.to_str().expect("utf-8")]);
    assert!(
        verify.status.success(),
        "{}",
        String::from_utf8_lossy(&verify.stderr)
    );
    // No [scene] needed.
    let text = std::fs::read_to_string(repo().join("jobs/river.toml")).expect("river");
    let sceneless = text[..text.find("[scene]").expect("a scene")].to_string();
    let job = dir.path().join("sceneless.toml");
    std::fs::write(&job, sceneless).expect("write");
    let r = summary(&submit(
        job.to_str().expect("utf-8"),
        &dir.path().join("sceneless"),
        &seeds_and_chunks,
    ));
    assert_eq!(r["jobs_run"], 30, "{r}");
}

#[test]
fn inspect_summarises_and_draws_a_contact_sheet() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("river");
    summary(&submit("jobs/river.toml", &out, RIVER));
    let sheet = dir.path().join("sheet.png");
    let inspect = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args([
            "inspect",
            out.to_str().expect("utf-8"),
            "--json",
            "--contact-sheet",
            sheet.to_str().expect("utf-8"),
        ])
        .output()
        .expect("runs");
    let v = summary(&inspect);
    assert_eq!(v["demos"], 184);
    assert_eq!(v["demos_per_operation"].as_object().expect("map").len(), 16);
    assert!(v["bytes_per_demo"].as_f64().expect("number") > 0.0);
    let png = std::fs::read(&sheet).expect("contact sheet written");
    assert_eq!(&png[1..4], b"PNG");
    // `inspect ... --contact-sheet F | head`: a reader gone before the
    // summary is printed wrote no sheet and said nothing. The sheet comes first.
    let headed = dir.path().join("headed.png");
    let mut child = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["inspect", out.to_str().expect("utf-8"), "--contact-sheet"])
        .arg(&headed)
        .stdout(Stdio::piped())
        .spawn()
        .expect("runs");
    drop(child.stdout.take());
    assert!(
        child.wait().expect("ends").success(),
        "a closed stdout is no failure"
    );
    assert_eq!(std::fs::read(&headed).expect("written anyway"), png);
    let missing = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["inspect", dir.path().to_str().expect("utf-8")])
        .output()
        .expect("runs");
    assert_eq!(missing.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("has no manifest.json"));
}

#[test]
fn a_second_build_into_the_same_folder_is_refused_while_one_runs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("hanoi");
    let args = ["--set", "dataset.demos_per_transition=3", "--workers", "1"];
    let mut first = start_build(&out, &args, Stdio::piped());
    // Once the first build reports progress it holds the lock.
    let mut lines = BufReader::new(first.stderr.take().expect("piped")).lines();
    assert!(
        lines.any(|l| l.expect("utf-8").starts_with("progress:")),
        "the first build never progressed"
    );
    let second = submit("jobs/hanoi.toml", &out, &args);
    first.kill().expect("kill");
    first.wait().expect("reaped");
    assert_eq!(second.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&second.stderr)
            .contains("another `coordinator submit` is building")
    );
}
