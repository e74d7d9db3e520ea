//! Distribution over Zenoh, end to end with real processes: the coordinator,
//! `worker --connect` processes (each in its own empty folder: no shared
//! filesystem), real Zenoh on loopback. Same bytes whatever the workers, and
//! faults (killed, stopped and late workers, a killed coordinator, a job that
//! kills its worker, damaged outputs) ending in the uninterrupted build's bytes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use nix::sys::signal::Signal;

use crate::support::{
    Watched, assert_same_files, files, free_port, raw_client, repo, submit, summary,
};

// The thread executor the benchmarks keep: the build's jobs on threads of this
// process through `run_job`, the bytes the protocol build must equal.
#[path = "../benches/support/mod.rs"]
#[allow(dead_code)]
mod threads;

/// River, two seeds, 30 transitions a shard: 2 stage-1 jobs and 8 shards.
const SMALL: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=2",
    "--set",
    "dataset.transitions_per_shard=30",
];

const LONG: Duration = Duration::from_secs(240);

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

/// The embedded default's build of [`SMALL`] (2 local workers), made once.
fn reference() -> &'static Path {
    static REFERENCE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, out) = REFERENCE.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let out = dir.path().join("reference");
        let mut args = SMALL.to_vec();
        args.extend(["--workers", "2"]);
        let s = summary(&submit("jobs/river.toml", &out, &args));
        assert_eq!(s["demos"], 184);
        (dir, out)
    });
    out
}

/// `coordinator submit jobs/river.toml SMALL --listen tcp/127.0.0.1:PORT --workers 0 ...`.
fn listening_coordinator(out: &Path, port: u16, extra: &[&str]) -> Watched {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", "jobs/river.toml", "--json", "--out", path(out)])
        .args(SMALL)
        .args(["--listen", &endpoint, "--workers", "0"])
        .args(extra)
        .current_dir(repo());
    Watched::spawn(&mut cmd)
}

/// `worker --connect ENDPOINT` from an empty folder of its own.
fn remote_worker(endpoint: &str, name: &str, folder: &Path) -> Watched {
    std::fs::create_dir_all(folder).expect("worker folder");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_worker"));
    cmd.args(["--connect", endpoint, "--slots", "1", "--name", name])
        .args(["--connect-timeout", "60"])
        .current_dir(folder)
        .env("RUST_LOG", "info");
    Watched::spawn(&mut cmd)
}

/// The embedded default (2 local workers) on [`SMALL`], with `env` set.
fn embedded_coordinator(out: &Path, env: &[(&str, &str)]) -> Watched {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", "jobs/river.toml", "--json", "--out", path(out)])
        .args(["--workers", "2"])
        .args(SMALL)
        .current_dir(repo())
        .envs(env.iter().copied());
    Watched::spawn(&mut cmd)
}

fn finished_ok(coordinator: &mut Watched) -> serde_json::Value {
    let (status, stdout) = coordinator.finish(LONG);
    assert!(
        status.success(),
        "coordinator failed:\n{}",
        coordinator.stderr()
    );
    serde_json::from_str(&stdout).expect("one JSON object")
}

#[test]
fn one_or_three_workers_give_the_thread_builds_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (one, three) = (dir.path().join("one"), dir.path().join("three"));
    let a = summary(&submit(
        "jobs/river.toml",
        &one,
        &[SMALL, &["--workers", "1"]].concat(),
    ));
    let b = summary(&submit(
        "jobs/river.toml",
        &three,
        &[SMALL, &["--workers", "3"]].concat(),
    ));
    assert_eq!(
        (a["demos"].clone(), a["jobs_run"].clone()),
        (184.into(), 10.into())
    );
    assert_eq!(b["workers_seen"], 3);
    assert_same_files(&one, &three);
    assert_same_files(&one, reference());
    // The same jobs on threads of this process: every output byte-identical.
    let thread = dir.path().join("thread");
    let overrides: Vec<String> = SMALL.chunks(2).map(|pair| pair[1].to_string()).collect();
    let job = leap_common::job_file::JobFile::load(&repo().join("jobs/river.toml"), &overrides)
        .expect("river");
    let identity = leap_sim::assets::identity(&job).expect("identity");
    let smsl = leap_common::smsl::plan(&job.compile().expect("compiles")).expect("plans");
    let jobs = leap_coordinator::pipeline::expand::expand(&identity.jobs, &smsl, &job.spec.dataset);
    let sim = leap_sim::runner::Simulator::new(&job).expect("simulator");
    threads::thread_build(&sim, &job, &jobs, 2, &thread);
    let outputs = files(&thread);
    assert_eq!(outputs.len(), jobs.len(), "one output per job");
    let built = files(&one);
    for (name, bytes) in &outputs {
        assert!(
            built.get(name) == Some(bytes),
            "{name} differs between the thread build and the protocol build"
        );
    }
    // The SHA-256 of each file, kept in tests/golden, so a change of any output
    // byte is seen in review: `LEAP_BLESS=1` rewrites it, and the diff goes in
    // the commit that explains why.
    let golden_path = repo().join("tests/golden/river-thread-build.sha256");
    let ours: Vec<String> = files(&one)
        .into_iter()
        .map(|(name, bytes)| format!("{}  {name}", leap_dataset::shard::sha256_hex(&bytes)))
        .collect();
    if std::env::var_os("LEAP_BLESS").is_some() {
        std::fs::write(&golden_path, ours.join("\n") + "\n").expect("bless");
    }
    let golden = std::fs::read_to_string(&golden_path).expect("golden hashes");
    assert_eq!(
        ours.join("\n"),
        golden.trim_end(),
        "the bytes changed since the thread build"
    );
}

#[test]
fn a_worker_killed_mid_job_costs_nothing_but_time() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut coordinator = listening_coordinator(&out, port, &[]);
    coordinator.wait_for("serving build", LONG);
    let a = remote_worker(&endpoint, "a", &dir.path().join("a"));
    let _b = remote_worker(&endpoint, "b", &dir.path().join("b"));
    a.wait_for("running", LONG);
    a.signal(Signal::SIGKILL);
    let s = finished_ok(&mut coordinator);
    assert_eq!(s["demos"], 184);
    assert!(
        coordinator.stderr().contains("worker gone"),
        "{}",
        coordinator.stderr()
    );
    assert_same_files(&out, reference());
}

#[test]
fn a_stopped_worker_loses_its_lease_and_its_late_result_is_dropped() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut coordinator = listening_coordinator(&out, port, &["--lease-ms", "1500"]);
    coordinator.wait_for("serving build", LONG);
    let a = remote_worker(&endpoint, "a", &dir.path().join("a"));
    // a alone takes the first job; stop it while it holds it.
    a.wait_for("running", LONG);
    a.signal(Signal::SIGSTOP);
    let _b = remote_worker(&endpoint, "b", &dir.path().join("b"));
    coordinator.wait_for("lease expired", LONG);
    a.signal(Signal::SIGCONT);
    let s = finished_ok(&mut coordinator);
    assert_eq!(s["demos"], 184);
    // Dropped by the coordinator, or (when a's renewal came first) by a itself:
    // told the lease is lost, it stops the job and sends nothing.
    let log = coordinator.stderr();
    let worker_log = a.stderr();
    assert!(
        log.contains("result dropped") || worker_log.contains("lease lost"),
        "the late result was not dropped:\n{log}\nworker a:\n{worker_log}"
    );
    assert_same_files(&out, reference());
}

#[test]
fn a_worker_whose_coordinator_vanishes_stops_asking_and_exits() {
    let dir = tempfile::tempdir().expect("temp dir");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut coordinator = listening_coordinator(&dir.path().join("out"), port, &[]);
    coordinator.wait_for("serving build", LONG);
    std::fs::create_dir_all(dir.path().join("w")).expect("worker folder");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_worker"));
    cmd.args(["--connect", &endpoint, "--slots", "1", "--name", "w"])
        .args(["--connect-timeout", "2"])
        .current_dir(dir.path().join("w"))
        .env("RUST_LOG", "info");
    let mut worker = Watched::spawn(&mut cmd);
    worker.wait_for("serving build", LONG);
    coordinator.signal(Signal::SIGKILL);
    let _ = coordinator.finish(LONG);
    // No busy loop of unanswered claims for ever: after a while the worker
    // says hello again, finds no coordinator, and exits with why.
    let (status, _) = worker.finish(Duration::from_secs(120));
    assert!(!status.success());
    let log = worker.stderr();
    assert!(log.contains("no answer to claims"), "{log}");
    assert!(log.contains("no coordinator answered hello"), "{log}");
}

/// A worker that claims only after the build ended still hears that it is
/// over (else it would wait out its silence and then look for a coordinator
/// for its whole connect timeout): the coordinator stays while a worker of
/// the build holds its token, and leaves once none does.
#[test]
fn a_worker_that_claims_after_the_end_hears_the_build_is_over() {
    use leap_protocol::messages::{Claim, ClaimReply, HelloReply};
    use leap_protocol::{codec, keys, rpc};

    let dir = tempfile::tempdir().expect("temp dir");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut coordinator = listening_coordinator(&dir.path().join("out"), port, &[]);
    coordinator.wait_for("serving build", LONG);
    let runtime = leap_protocol::rpc::runtime().expect("runtime");
    // A worker of the build that says hello, holds its token and claims nothing yet.
    let (late, welcome, token) = runtime.block_on(async {
        let s = raw_client::open(&endpoint).await;
        let hello = codec::encode(&raw_client::hello(env!("CARGO_PKG_VERSION"), "late"));
        let reply = raw_client::ask_answered(&s, keys::HELLO, hello, LONG).await;
        let welcome = match codec::decode::<HelloReply>(&reply).expect("a hello reply") {
            HelloReply::Welcome(w) => w,
            HelloReply::Refused(why) => panic!("refused: {why}"),
        };
        let token = s
            .liveliness()
            .declare_token(keys::worker_token(welcome.build.as_str(), welcome.worker))
            .await
            .expect("token");
        (s, welcome, token)
    });
    // Another runs every job and leaves when it hears the build is over.
    let mut busy = remote_worker(&endpoint, "busy", &dir.path().join("busy"));
    let (status, _) = busy.finish(LONG);
    assert!(status.success(), "{}", busy.stderr());
    assert!(
        busy.stderr().contains("the build is finished"),
        "{}",
        busy.stderr()
    );
    let claim = codec::encode(&Claim {
        worker: welcome.worker,
        max: 1,
        wait_ms: 0,
    });
    let key = keys::build_key(welcome.build.as_str(), keys::Request::Claim);
    let reply = runtime
        .block_on(rpc::ask(&late, &key, claim, Duration::from_secs(10)))
        .expect("asks")
        .expect("an answer from the coordinator, still there");
    assert_eq!(
        codec::decode::<ClaimReply>(&reply).expect("a claim reply"),
        ClaimReply::Finished
    );
    // With no worker of the build left, the coordinator leaves.
    runtime.block_on(async {
        drop(token);
        let _ = late.close().await;
    });
    let (status, _) = coordinator.finish(LONG);
    assert!(status.success(), "{}", coordinator.stderr());
}

#[test]
fn a_killed_coordinator_resumes_without_redoing_anything() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut first = listening_coordinator(&out, port, &[]);
    first.wait_for("serving build", LONG);
    let _a = remote_worker(&endpoint, "a", &dir.path().join("a"));
    let _b = remote_worker(&endpoint, "b", &dir.path().join("b"));
    // A progress line with a rate comes after demos were committed.
    first.wait_for("/184 demos (", LONG);
    first.signal(Signal::SIGKILL);
    let _ = first.finish(LONG);
    // What the journal holds now is done; the restart must not run it again.
    let journal = std::fs::read_to_string(out.join(".leap/journal")).unwrap_or_default();
    let committed = journal.lines().filter(|l| l.ends_with('}')).count();
    assert!(committed > 0, "nothing was committed before the kill");
    let mut second = listening_coordinator(&out, port, &[]);
    let s = finished_ok(&mut second);
    assert_eq!(s["demos"], 184);
    assert_eq!(
        s["jobs_run"].as_u64(),
        Some(10 - committed as u64),
        "jobs committed before the kill ran again (or some are missing)"
    );
    assert_same_files(&out, reference());
}

#[test]
fn a_worker_may_join_late_and_others_wait_for_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let port = free_port();
    let mut coordinator = listening_coordinator(&out, port, &[]);
    coordinator.wait_for("waiting for workers", LONG);
    let _late = remote_worker(
        &format!("tcp/127.0.0.1:{port}"),
        "late",
        &dir.path().join("w"),
    );
    let s = finished_ok(&mut coordinator);
    assert_eq!(s["workers_seen"], 1);
    assert_same_files(&out, reference());
}

#[test]
fn a_job_that_kills_every_worker_fails_alone() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let mut coordinator = embedded_coordinator(&out, &[("LEAP_FAULT_ABORT_JOB", "file-005")]);
    let (status, _) = coordinator.finish(LONG);
    let log = coordinator.stderr();
    assert_eq!(status.code(), Some(1), "{log}");
    assert!(
        log.contains("1 of 10 jobs failed")
            && log.contains("data/chunk-000/file-005.parquet) after 3 tries"),
        "{log}"
    );
    assert!(log.contains("died while running it"), "{log}");
    assert!(
        !out.join("manifest.json").exists(),
        "no manifest for an incomplete dataset"
    );
    // The rest is committed: a run without the fault finishes with the one job.
    let again = summary(&submit(
        "jobs/river.toml",
        &out,
        &[SMALL, &["--workers", "2"]].concat(),
    ));
    assert_eq!(again["jobs_run"], 1);
    assert_same_files(&out, reference());
}

#[test]
fn a_damaged_output_is_never_committed_and_runs_again() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let mut coordinator = embedded_coordinator(
        &out,
        &[
            ("LEAP_FAULT_CORRUPT_ONCE", "file-003"),
            ("LEAP_FAULT_TRUNCATE_ONCE", "file-006"),
        ],
    );
    let s = finished_ok(&mut coordinator);
    assert_eq!(s["jobs_run"], 10);
    let log = coordinator.stderr();
    assert!(
        log.contains("output refused, the job runs again: the output's SHA-256 differs")
            && log.contains("its report says")
            && log.contains("(truncated?)"),
        "{log}"
    );
    assert_same_files(&out, reference());
}

#[test]
fn a_terminated_worker_finishes_its_job_first() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut coordinator = listening_coordinator(&out, port, &[]);
    coordinator.wait_for("serving build", LONG);
    // SIGTERM: a finishes the job it runs, delivers it, and exits cleanly.
    let mut a = remote_worker(&endpoint, "a", &dir.path().join("a"));
    a.wait_for("running", LONG);
    a.signal(Signal::SIGTERM);
    let (status, _) = a.finish(LONG);
    assert!(status.success(), "{}", a.stderr());
    assert!(a.stderr().contains("finished in"), "{}", a.stderr());
    let _b = remote_worker(&endpoint, "b", &dir.path().join("b"));
    let s = finished_ok(&mut coordinator);
    assert_eq!(s["demos"], 184);
    let log = coordinator.stderr();
    assert!(
        !log.contains("lease expired") && !log.contains("died while"),
        "{log}"
    );
    // Said as leaving on both sides, at the default level (after a
    // `scancel` it read like a crash: "worker gone").
    assert!(
        log.contains("worker a is leaving (stopped by a signal)")
            && log.contains("finishes them first")
            && log.contains("worker left")
            && !log.contains("liveliness token vanished"),
        "{log}"
    );
    assert!(
        a.stderr().contains("worker: stopping on a signal"),
        "{}",
        a.stderr()
    );
    assert_same_files(&out, reference());
}

#[test]
fn a_second_signal_hands_the_job_back_at_once() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("out");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    // Hanoi, one seed, one shard of 78 demos: a job that runs for seconds.
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", "jobs/hanoi.toml", "--json", "--out", path(&out)])
        .args([
            "--set",
            "dataset.demos_per_transition=1",
            "--set",
            "dataset.transitions_per_shard=78",
        ])
        .args(["--listen", &endpoint, "--workers", "0"])
        .current_dir(repo());
    let mut coordinator = Watched::spawn(&mut cmd);
    coordinator.wait_for("serving build", LONG);
    let mut a = remote_worker(&endpoint, "a", &dir.path().join("a"));
    a.wait_for(
        "output=data/chunk-000/file-000.parquet try_number=1}: leap_worker::serve::execute: running",
        LONG,
    );
    a.signal(Signal::SIGTERM);
    a.wait_for("stopping", LONG);
    a.signal(Signal::SIGTERM);
    assert!(a.finish(LONG).0.success(), "{}", a.stderr());
    assert!(a.stderr().contains("handing back 1 jobs"), "{}", a.stderr());
    let b = remote_worker(&endpoint, "b", &dir.path().join("b"));
    let s = finished_ok(&mut coordinator);
    assert_eq!(s["demos"], 78);
    // Handed back, not failed: the job's next run is still its first try.
    assert!(
        b.stderr().contains("file-000.parquet try_number=1}"),
        "{}",
        b.stderr()
    );
}
