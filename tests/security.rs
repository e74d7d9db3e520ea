//! Who may join: mutual TLS under the cluster's CA (`coordinator certs`) and
//! access control by role, with real processes and real Zenoh. A build over
//! TLS across network namespaces equals the local build; a worker without a
//! certificate, with another CA's, an expired or a denied one never joins and
//! the build is unharmed; a worker identity cannot submit or cancel, a client
//! identity cannot claim jobs or send results; listening beyond loopback in
//! clear text needs `--insecure`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use leap_coordinator::certs::{self, IssueRequest};
use leap_protocol::codec;
use leap_protocol::keys::{self, Request};
use leap_protocol::messages::Claim;
use leap_protocol::rpc;
use leap_protocol::security::{Role, Security};
use leap_protocol::session;

use crate::support::hosts::Hosts;
use crate::support::{
    RIVER_SMALL, Watched, assert_same_files, coordinator, free_port, repo, submit, summary,
};

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

/// A CA in `dir/ca` and the identities named, each `(name, role, hosts)`.
fn cluster(dir: &Path, identities: &[(&str, Role, &[&str])]) -> PathBuf {
    let ca = dir.join("ca");
    certs::init(&ca, 30).expect("a CA");
    for (name, role, hosts) in identities {
        issue(&ca, name, *role, hosts, 0, 30);
    }
    ca
}

fn issue(ca: &Path, name: &str, role: Role, hosts: &[&str], from_days: i64, days: i64) -> PathBuf {
    certs::issue(
        ca,
        &IssueRequest {
            name: name.into(),
            role,
            hosts: hosts.iter().map(|h| h.to_string()).collect(),
            from_days,
            days,
        },
    )
    .expect("issued")
}

/// `worker --connect ENDPOINT` in host `k` as `tls` (plain when `None`), a
/// short connect timeout: an intruder gives up, it never joins.
fn worker_in(hosts: &Hosts, k: usize, endpoint: &str, tls: Option<&Path>, name: &str) -> Watched {
    let mut cmd = hosts.command(k, env!("CARGO_BIN_EXE_worker"));
    cmd.args(["--connect", endpoint, "--slots", "1", "--name", name])
        .args(["--connect-timeout", "8"])
        .env_remove("LEAP_TLS")
        .env("RUST_LOG", "info")
        .current_dir(repo());
    if let Some(folder) = tls {
        cmd.args(["--tls", path(folder)]);
    }
    Watched::spawn(&mut cmd)
}

#[test]
fn a_build_over_mutual_tls_across_hosts_equals_the_local_one_and_intruders_never_join() {
    let dir = tempfile::tempdir().expect("temp dir");
    let local = dir.path().join("local");
    summary(&submit(
        "jobs/river.toml",
        &local,
        &[RIVER_SMALL, &["--workers", "2"]].concat(),
    ));

    let ca = cluster(
        dir.path(),
        &[
            ("coord", Role::Coordinator, &["10.231.1.1", "10.231.2.1"]),
            ("w0", Role::Worker, &[]),
            ("w1", Role::Worker, &[]),
            ("denied", Role::Worker, &[]),
        ],
    );
    certs::deny(&ca, "denied").expect("deny");
    let expired = issue(&ca, "expired", Role::Worker, &[], -10, -1);
    let other_ca = cluster(&dir.path().join("other"), &[("w0", Role::Worker, &[])]);

    let hosts = Hosts::new(2);
    let out = dir.path().join("across");
    let job = repo().join("jobs/river.toml");
    let mut cmd = hosts.command(0, env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", path(&job), "--json", "--out", path(&out)])
        .args(RIVER_SMALL)
        .args(["--listen", "tls/0.0.0.0:7447", "--workers", "0"])
        .args(["--tls", path(&ca.join("coord"))])
        .env("RUST_LOG", "info")
        .current_dir(dir.path());
    let mut coordinator = Watched::spawn(&mut cmd);
    coordinator.wait_for("serving build", Duration::from_secs(60));

    // Intruders first, on host 1: none may join or see a job.
    let at = "tls/10.231.1.1:7447";
    // Each says why: refused at the transport (no certificate, another CA's,
    // an expired one), or let in to a session where nothing answers (denied).
    let intruders = [
        (
            worker_in(&hosts, 1, "tcp/10.231.1.1:7447", None, "no-certificate"),
            "closes clear-text links",
        ),
        (
            worker_in(&hosts, 1, at, Some(&other_ca.join("w0")), "other-ca"),
            "BadSignature",
        ),
        (
            worker_in(&hosts, 1, at, Some(&expired), "expired"),
            "CertificateExpired",
        ),
        (
            worker_in(&hosts, 1, at, Some(&ca.join("denied")), "denied"),
            "does its roster admit denied",
        ),
    ];
    for (mut w, why) in intruders {
        let (status, _) = w.finish(Duration::from_secs(60));
        let said = w.stderr();
        assert!(!status.success(), "an intruder ran: {said}");
        assert!(said.contains(why), "it says {why:?}: {said}");
    }
    let mut workers: Vec<Watched> = (0..2)
        .map(|k| {
            let folder = ca.join(format!("w{k}"));
            worker_in(
                &hosts,
                k + 1,
                &format!("tls/10.231.{}.1:7447", k + 1),
                Some(&folder),
                &format!("host-{k}"),
            )
        })
        .collect();
    let (status, stdout) = coordinator.finish(Duration::from_secs(300));
    assert!(status.success(), "{}", coordinator.stderr());
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("JSON");
    assert_eq!(v["workers_seen"], 2, "only the two admitted workers: {v}");
    // The coordinator's side of each refusal, from Zenoh's log (RUST_LOG=info).
    let log = coordinator.stderr();
    for why in [
        "certificate expired",
        "did not match any configured ACL subject",
        // Another CA's client: said as what it is (it read "Hint: increase
        // the system open file limit").
        "refused a TLS connection from 10.231.1.2",
    ] {
        assert!(log.contains(why), "the coordinator logs {why:?}:\n{log}");
    }
    assert!(!log.contains("open file limit"), "{log}");
    for w in &mut workers {
        let (status, _) = w.finish(Duration::from_secs(60));
        assert!(status.success(), "{}", w.stderr());
    }
    assert_same_files(&local, &out);
}

/// A service over TLS on loopback, its local worker under its own name.
struct SecureService {
    process: Watched,
    to: String,
    ca: PathBuf,
}

impl SecureService {
    fn start(dir: &Path) -> SecureService {
        let ca = cluster(
            dir,
            &[
                ("coord", Role::Coordinator, &[]),
                ("alice", Role::Operator, &[]),
                ("reader", Role::Client, &[]),
                ("w0", Role::Worker, &[]),
            ],
        );
        let to = format!("tls/127.0.0.1:{}", free_port());
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
        cmd.args(["serve", "--listen", &to, "--workers", "1"])
            .args(["--state", path(&dir.join("state"))])
            .args(["--data", path(&dir.join("data"))])
            .args(["--tls", path(&ca.join("coord"))])
            .env_remove("LEAP_TLS")
            .current_dir(repo());
        let process = Watched::spawn(&mut cmd);
        process.wait_for("serving:", Duration::from_secs(60));
        SecureService { process, to, ca }
    }

    /// Waits until `build` is done (as a reader sees it).
    fn wait_done(&self, build: &str) {
        let deadline = Instant::now() + Duration::from_secs(300);
        loop {
            let out = self.as_identity("reader", &["status", build, "--json"]);
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
            match v["builds"][0]["state"].as_str() {
                Some("done") => return,
                Some("failed" | "cancelled") => {
                    panic!("{build} ended: {v}\nservice:\n{}", self.process.stderr())
                }
                _ => {}
            }
            assert!(Instant::now() < deadline, "{build} not done: {v}");
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// `coordinator ARGS --to SERVICE --tls CA/NAME`.
    fn as_identity(&self, name: &str, args: &[&str]) -> std::process::Output {
        ask_as(&self.to, &self.ca, name, args)
    }
}

/// `coordinator ARGS --to TO --tls CA/NAME`.
fn ask_as(to: &str, ca: &Path, name: &str, args: &[&str]) -> std::process::Output {
    let tls = ca.join(name);
    coordinator(&[args, &["--to", to, "--tls", path(&tls)]].concat())
}

#[test]
fn each_role_does_only_what_it_may_and_logs_name_who_asked() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = SecureService::start(dir.path());
    let river = repo().join("jobs/river.toml");
    let small = ["--set", "dataset.demos_per_transition=1"];

    // An operator submits; a reader reads.
    let out = service.as_identity("alice", &[&["submit", path(&river)][..], &small].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let build = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let status = service.as_identity("reader", &["status", "--json"]);
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(String::from_utf8_lossy(&status.stdout).contains(&build));

    let nightly = dir.path().join("jobs/nightly.toml");
    std::fs::create_dir_all(nightly.parent().expect("jobs")).expect("mkdir");
    std::os::unix::fs::symlink(repo().join("assets"), dir.path().join("assets")).expect("link");
    let text = std::fs::read_to_string(&river).expect("river");
    std::fs::write(
        &nightly,
        format!("{text}\n[schedule]\ncron = \"0 2 * * *\"\n"),
    )
    .expect("write");

    // A worker's and a reader's identity may not change anything: each
    // refused, in parallel (a dropped request costs the client its wait).
    let attempts: Vec<(&str, Vec<String>)> = vec![
        ("w0", vec!["submit".into(), path(&river).into()]),
        ("w0", vec!["cancel".into(), build.clone()]),
        (
            "w0",
            vec!["schedule".into(), "add".into(), path(&nightly).into()],
        ),
        ("reader", vec!["cancel".into(), build.clone()]),
        ("reader", vec!["submit".into(), path(&river).into()]),
    ];
    std::thread::scope(|s| {
        let handles: Vec<_> = attempts
            .iter()
            .map(|(who, args)| {
                let (to, ca) = (service.to.as_str(), service.ca.as_path());
                std::thread::Builder::new()
                    .name(format!("{who}-{}", args[0]))
                    .spawn_scoped(s, move || {
                        let args: Vec<&str> = args.iter().map(String::as_str).collect();
                        (who, args.join(" "), ask_as(to, ca, who, &args))
                    })
                    .expect("a thread")
            })
            .collect();
        for h in handles {
            let (who, what, out) = h.join().expect("joined");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{who} could `{what}`: {stderr}");
            assert!(stderr.contains("does not let"), "{who} `{what}`: {stderr}");
        }
    });

    // A client identity cannot claim jobs or send a result: its queries on a
    // build's keys are dropped by access control, unanswered.
    let reader = Security::connecting(Some(&service.ca.join("reader"))).expect("identity");
    rpc::runtime().expect("runtime").block_on(async {
        let s = session::open(
            session::Role::Worker,
            &[],
            std::slice::from_ref(&service.to),
            &reader,
        )
        .await
        .expect("connects: TLS itself accepts any identity of the CA");
        let claim = codec::encode(&Claim {
            worker: 1,
            max: 8,
            wait_ms: 0,
        });
        for request in [Request::Claim, Request::Done] {
            let key = keys::build_key(&build, request);
            let deadline = Instant::now() + Duration::from_secs(3);
            while Instant::now() < deadline {
                let reply = rpc::ask(&s, &key, claim.clone(), Duration::from_millis(500))
                    .await
                    .expect("sent");
                assert_eq!(reply, None, "a client got an answer on {key}");
            }
        }
        let _ = s.close().await;
    });

    // The build went on to its end; a second one, cancelled by the operator:
    // the logs name who submitted and who cancelled.
    service.wait_done(&build);
    let logs = service.as_identity("reader", &["logs", &build]);
    let text = String::from_utf8_lossy(&logs.stdout);
    assert!(text.contains("submit by alice"), "{text}");
    // Large enough to be still running when the cancel comes.
    let large = ["--set", "dataset.demos_per_transition=40"];
    let out = service.as_identity("alice", &[&["submit", path(&river)][..], &large].concat());
    let second = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let cancel = service.as_identity("alice", &["cancel", &second]);
    assert!(
        cancel.status.success(),
        "{}",
        String::from_utf8_lossy(&cancel.stderr)
    );
    let logs = service.as_identity("reader", &["logs", &second]);
    let text = String::from_utf8_lossy(&logs.stdout);
    assert!(text.contains("cancel asked by alice"), "{text}");
}

/// Found on a real Slurm: a client identity given to a worker waited the
/// whole 300 s connect timeout before it was refused. It says so at once. And
/// a coordinator whose certificate lacks the dialed host showed only "Unable
/// to connect to any of ...".
#[test]
fn a_client_identity_cannot_start_a_worker() {
    let dir = tempfile::tempdir().expect("temp dir");
    let ca = cluster(
        dir.path(),
        &[
            ("reader", Role::Client, &[]),
            ("op", Role::Operator, &[]),
            ("w", Role::Worker, &[]),
        ],
    );
    for name in ["reader", "op"] {
        let started = std::time::Instant::now();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_worker"))
            .args([
                "--connect",
                "tls/127.0.0.1:1",
                "--connect-timeout",
                "300",
                "--tls",
            ])
            .arg(ca.join(name))
            .output()
            .expect("worker runs");
        let why = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name} started a worker");
        assert!(why.contains("--role worker"), "{name}: {why}");
        assert!(
            started.elapsed() < std::time::Duration::from_secs(60),
            "not at once"
        );
    }
    // A worker's identity is let start; where no TLS coordinator answers, it
    // says what a TLS dial most often lacks (Zenoh says "Unable to connect").
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_worker"))
        .args([
            "--connect",
            "tls/127.0.0.1:1",
            "--connect-timeout",
            "1",
            "--tls",
        ])
        .arg(ca.join("w"))
        .env_remove("LEAP_TLS")
        .output()
        .expect("worker runs");
    let why = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(why.contains("certificate names 127.0.0.1"), "{why}");
}

#[test]
fn listening_beyond_loopback_in_clear_text_needs_insecure() {
    let dir = tempfile::tempdir().expect("temp dir");
    let open = format!("tcp/0.0.0.0:{}", free_port());
    let state = dir.path().join("state");
    let serve = [
        "serve",
        "--listen",
        &open,
        "--state",
        path(&state),
        "--workers",
        "0",
    ];
    let out = coordinator(&serve);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--tls FOLDER") && stderr.contains("--insecure"),
        "{stderr}"
    );
    assert!(!state.join("leap.sqlite").exists(), "nothing was started");

    let out = submit(
        "jobs/river.toml",
        &dir.path().join("d"),
        &["--listen", &open, "--workers", "0"],
    );
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(serve).arg("--insecure").current_dir(repo());
    let service = Watched::spawn(&mut cmd);
    service.wait_for("serving:", Duration::from_secs(60));
    assert!(
        service.stderr().contains("--insecure: "),
        "it warns: {}",
        service.stderr()
    );
}
