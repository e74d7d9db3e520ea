//! A build across hosts: the coordinator in one network namespace, two workers
//! in two others, joined by veth pairs (each worker sees the coordinator only at
//! its address on its own link, and runs in an empty folder of its own). The
//! dataset equals the one built on one host. Needs root and iproute2 (`ip`);
//! where namespaces cannot be made the test says so and fails.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::support::{Watched, assert_same_files, repo, submit, summary};

const SMALL: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=1",
    "--set",
    "dataset.transitions_per_shard=30",
];

/// Network namespaces, removed (with their links) when dropped.
struct Hosts {
    names: Vec<String>,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().unwrap_or_else(|e| {
        panic!("cannot run `ip` ({e}): this test needs iproute2 (Debian package iproute2)")
    });
    assert!(
        out.status.success(),
        "`ip {}` failed: {}; this test needs root to create network namespaces",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Hosts {
    /// `coordinator` plus `workers`, worker k linked to the coordinator at
    /// 10.231.k.1 (coordinator side) / 10.231.k.2 (worker side).
    fn new(workers: usize) -> Hosts {
        let id = std::process::id() % 100_000;
        let mut names = vec![format!("leapc{id}")];
        names.extend((0..workers).map(|k| format!("leapw{k}x{id}")));
        let hosts = Hosts { names };
        for n in &hosts.names {
            ip(&["netns", "add", n]);
            ip(&["-n", n, "link", "set", "lo", "up"]);
        }
        for k in 0..workers {
            let (c_end, w_end) = (format!("lc{k}x{id}"), format!("lw{k}x{id}"));
            ip(&[
                "link", "add", &c_end, "type", "veth", "peer", "name", &w_end,
            ]);
            ip(&["link", "set", &c_end, "netns", &hosts.names[0]]);
            ip(&["link", "set", &w_end, "netns", &hosts.names[k + 1]]);
            let net = k + 1;
            ip(&[
                "-n",
                &hosts.names[0],
                "addr",
                "add",
                &format!("10.231.{net}.1/24"),
                "dev",
                &c_end,
            ]);
            ip(&[
                "-n",
                &hosts.names[k + 1],
                "addr",
                "add",
                &format!("10.231.{net}.2/24"),
                "dev",
                &w_end,
            ]);
            ip(&["-n", &hosts.names[0], "link", "set", &c_end, "up"]);
            ip(&["-n", &hosts.names[k + 1], "link", "set", &w_end, "up"]);
        }
        hosts
    }

    /// `program args` inside host `k` (0: the coordinator's).
    fn command(&self, k: usize, program: &str) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.names[k], program]);
        cmd
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).output();
        }
    }
}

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
        .args(["--listen", "tcp/0.0.0.0:7447", "--workers", "0"])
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
