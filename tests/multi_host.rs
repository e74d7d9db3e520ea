//! A build across hosts: the coordinator in one network namespace, two workers
//! in two others, joined by veth pairs (each worker sees the coordinator only at
//! its address on its own link, and runs in an empty folder of its own). The
//! dataset equals the one built on one host. Needs root and iproute2 (`ip`);
//! where namespaces cannot be made the test says so and fails.

use std::path::Path;
use std::time::Duration;

use crate::support::hosts::Hosts;
use crate::support::{Watched, assert_same_files, repo, submit, summary};

const SMALL: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=1",
    "--set",
    "dataset.transitions_per_shard=30",
];

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

#[test]
fn a_build_across_three_hosts_equals_the_local_one() {
    let dir = tempfile::tempdir().expect("temp dir");
    let local = dir.path().join("local");
    summary(&submit(
        "jobs/river.toml",
        &local,
        &[SMALL, &["--workers", "2"]].concat(),
    ));

    let hosts = Hosts::new(2);
    let out = dir.path().join("across");
    let job = repo().join("jobs/river.toml");
    let mut cmd = hosts.command(0, env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", path(&job), "--json", "--out", path(&out)])
        .args(SMALL)
        .args([
            "--listen",
            "tcp/0.0.0.0:7447",
            "--workers",
            "0",
            "--insecure",
        ])
        .current_dir(dir.path());
    let mut coordinator = Watched::spawn(&mut cmd);
    coordinator.wait_for("serving build", Duration::from_secs(60));
    let mut workers: Vec<Watched> = (0..2)
        .map(|k| {
            // Each worker in an empty folder of its own: nothing shared but the network.
            let folder = dir.path().join(format!("host-{k}"));
            std::fs::create_dir_all(&folder).expect("folder");
            let mut cmd = hosts.command(k + 1, env!("CARGO_BIN_EXE_worker"));
            cmd.args(["--connect", &format!("tcp/10.231.{}.1:7447", k + 1)])
                .args(["--slots", "1", "--name", &format!("host-{k}")])
                .env("RUST_LOG", "info")
                .current_dir(&folder);
            Watched::spawn(&mut cmd)
        })
        .collect();
    let (status, stdout) = coordinator.finish(Duration::from_secs(300));
    assert!(status.success(), "{}", coordinator.stderr());
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("JSON");
    assert_eq!(v["workers_seen"], 2);
    for w in &mut workers {
        let (status, _) = w.finish(Duration::from_secs(60));
        assert!(status.success(), "{}", w.stderr());
        assert!(
            w.stderr().contains("running"),
            "every host ran jobs:\n{}",
            w.stderr()
        );
    }
    assert_same_files(&local, &out);
}
