//! The long-lived coordinator service end to end: `coordinator serve` with its
//! SQLite store and local worker processes on real Zenoh (loopback), driven by
//! `submit --to`, `status --json`, `cancel`, `logs` and `schedule` from other
//! processes, as a user's laptop would.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use leap_protocol::codec;
use leap_protocol::control::{Control, ControlReply, Submission};
use leap_protocol::keys;
use leap_protocol::messages::Asset;
use leap_protocol::rpc;
use leap_protocol::security::Security;
use leap_protocol::session::{self, Role};
use nix::sys::signal::Signal;

use crate::support::{
    BALL_URDF, ROLLING_BALL, Watched, assert_same_files, coordinator, files, free_port, repo,
    submit, summary,
};
use leap_fixtures::river;
use leap_fixtures::workspace::copy_of_the_tasks;

const LONG: Duration = Duration::from_secs(300);

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

/// A running `coordinator serve` and where it keeps things.
struct ServiceProcess {
    process: Watched,
    to: String,
    state: PathBuf,
    data: PathBuf,
}

impl ServiceProcess {
    fn start(dir: &Path, port: u16, workers: usize) -> ServiceProcess {
        ServiceProcess::start_with(dir, port, workers, &[])
    }

    fn start_with(dir: &Path, port: u16, workers: usize, extra: &[&str]) -> ServiceProcess {
        ServiceProcess::start_with_env(dir, port, workers, extra, &[])
    }

    /// With `env` set for the service (and so its local workers).
    fn start_with_env(
        dir: &Path,
        port: u16,
        workers: usize,
        extra: &[&str],
        env: &[(&str, &str)],
    ) -> ServiceProcess {
        let to = format!("tcp/127.0.0.1:{port}");
        let (state, data) = (dir.join("state"), dir.join("data"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
        cmd.args(["serve", "--listen", &to, "--state", path(&state), "--data"])
            .arg(&data)
            .args(["--workers", &workers.to_string()])
            .args(extra)
            .envs(env.iter().copied())
            .current_dir(repo());
        let process = Watched::spawn(&mut cmd);
        process.wait_for("serving:", Duration::from_secs(60));
        ServiceProcess {
            process,
            to,
            state,
            data,
        }
    }

    /// `coordinator ARGS --to THIS`, which must succeed; its stdout.
    fn ask(&self, args: &[&str]) -> String {
        let mut all = args.to_vec();
        all.extend(["--to", &self.to]);
        let out = coordinator(&all);
        assert!(
            out.status.success(),
            "coordinator {all:?} failed:\n{}\nservice:\n{}",
            String::from_utf8_lossy(&out.stderr),
            self.process.stderr()
        );
        String::from_utf8(out.stdout).expect("utf-8")
    }

    /// `coordinator ARGS --to THIS`, which must fail; its stderr.
    fn refused(&self, args: &[&str]) -> String {
        let mut all = args.to_vec();
        all.extend(["--to", &self.to]);
        let out = coordinator(&all);
        assert!(!out.status.success(), "coordinator {all:?} succeeded");
        String::from_utf8(out.stderr).expect("utf-8")
    }

    fn submit(&self, job: &str, extra: &[&str]) -> String {
        let mut args = vec!["submit", job];
        args.extend(extra);
        self.ask(&args).trim().to_string()
    }

    fn status(&self) -> serde_json::Value {
        serde_json::from_str(&self.ask(&["status", "--json"])).expect("status JSON")
    }

    fn build(&self, id: &str) -> serde_json::Value {
        let s = self.status();
        s["builds"]
            .as_array()
            .expect("builds")
            .iter()
            .find(|b| b["id"] == id)
            .cloned()
            .unwrap_or_else(|| panic!("no build {id} in {s}"))
    }

    /// Polls until every named build has ended; their last status.
    fn wait_all(&self, ids: &[&str]) -> Vec<serde_json::Value> {
        let deadline = Instant::now() + LONG;
        loop {
            let builds: Vec<serde_json::Value> = ids.iter().map(|id| self.build(id)).collect();
            if builds.iter().all(|b| {
                ["done", "failed", "cancelled", "removed"]
                    .contains(&b["state"].as_str().unwrap_or(""))
            }) {
                return builds;
            }
            assert!(
                Instant::now() < deadline,
                "builds {ids:?} still running: {builds:?}\n{}",
                self.process.stderr()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

/// River, two seeds, ten transitions a shard: 2 stage-1 jobs and 20 shards.
const RIVER: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=2",
    "--set",
    "dataset.transitions_per_shard=10",
];

fn ended_ok(b: &serde_json::Value) {
    assert_eq!(b["state"], "done", "{b}");
}

#[test]
fn builds_submitted_from_elsewhere_share_the_workers_and_equal_the_embedded_build() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 2);
    let river = service.submit("jobs/river.toml", RIVER);
    let hanoi = service.submit(
        "jobs/hanoi.toml",
        &[
            "--set",
            "dataset.demos_per_transition=2",
            "--set",
            "dataset.transitions_per_shard=8",
        ],
    );
    assert_eq!((river.as_str(), hanoi.as_str()), ("river-v1", "hanoi-v1"));
    // Both builds are served at once: some snapshot shows each with a worker.
    let deadline = Instant::now() + LONG;
    let mut shared = false;
    loop {
        let s = service.status();
        let builds = s["builds"].as_array().expect("builds").clone();
        let serving = |id: &str| {
            builds.iter().any(|b| {
                b["id"] == id && b["state"] == "running" && b["workers"].as_u64() >= Some(1)
            })
        };
        shared |= serving(&river) && serving(&hanoi);
        if builds
            .iter()
            .all(|b| b["state"] == "done" || b["state"] == "failed")
        {
            break;
        }
        assert!(Instant::now() < deadline, "still running: {s}");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(shared, "the two builds never ran side by side");
    // Their logs say which workers served them.
    for id in [&river, &hanoi] {
        let logs = service.ask(&["logs", id]);
        assert!(
            logs.contains("worker local-") && logs.contains("joined"),
            "{logs}"
        );
    }
    for b in service.wait_all(&[&river, &hanoi]) {
        ended_ok(&b);
        assert_eq!(b["jobs_run"], b["jobs"], "a first version runs every job");
    }
    let s = service.status();
    let workers = s["workers"].as_array().expect("workers");
    assert_eq!(workers.len(), 2, "{s}");
    assert!(
        workers.iter().all(|w| w["jobs_done"].as_u64() > Some(0)),
        "{s}"
    );

    // The version equals what the embedded default builds from the same file.
    let embedded = dir.path().join("embedded");
    let mut args = RIVER.to_vec();
    args.extend(["--workers", "2"]);
    summary(&submit("jobs/river.toml", &embedded, &args));
    let version = service.data.join("river/v1");
    assert_same_files(&version, &embedded);
    let latest = std::fs::read_link(service.data.join("river/latest")).expect("latest");
    assert_eq!(latest, Path::new("v1"));
}

#[test]
fn a_killed_service_resumes_its_build_and_keeps_its_history() {
    let dir = tempfile::tempdir().expect("temp dir");
    let port = free_port();
    let mut service = ServiceProcess::start(dir.path(), port, 1);
    let first = service.submit(
        "jobs/river.toml",
        &["--set", "dataset.demos_per_transition=1"],
    );
    ended_ok(&service.wait_all(&[&first])[0]);
    let second = service.submit("jobs/river.toml", RIVER);
    // Kill it once some, not all, of the second build's jobs are committed.
    let deadline = Instant::now() + LONG;
    loop {
        let b = service.build(&second);
        let done = b["jobs_done"].as_u64().unwrap_or(0);
        if b["state"] == "running" && done > b["jobs_reused"].as_u64().unwrap_or(0) + 2 {
            break;
        }
        assert_ne!(
            b["state"], "done",
            "the build ended before it could be killed"
        );
        assert!(Instant::now() < deadline, "no progress: {b}");
        std::thread::sleep(Duration::from_millis(50));
    }
    service.process.signal(Signal::SIGKILL);
    // The state folder's lock goes with the process: restart only once it is
    // reaped, or the new service can find the folder still locked.
    let _ = service.process.finish(LONG);
    // Its local workers die with it, mid-job or not: none lingers to deliver
    // to nobody, or to join the restarted service as a second `local-0`.
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let deadline = Instant::now() + Duration::from_secs(3);
    while !processes_with(&endpoint).is_empty() {
        assert!(
            Instant::now() < deadline,
            "local workers outlived their killed service: {:?}",
            processes_with(&endpoint)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let (state, data) = (service.state.clone(), service.data.clone());
    drop(service);
    // `latest` still names the complete first version.
    assert_eq!(
        std::fs::read_link(data.join("river/latest")).expect("latest"),
        Path::new("v1")
    );
    assert!(!data.join("river/v2/manifest.json").exists());
    // A write the kill cut short (planted, so that the test does not depend
    // on where the kill lands): the resumed build must not ship it.
    let torn = data.join("river/v2/data/chunk-000/.file-000.parquet.leap-tmp-999999");
    std::fs::create_dir_all(torn.parent().expect("parent")).expect("mkdir");
    std::fs::write(&torn, b"half a shard").expect("plant");

    let service = ServiceProcess::start(dir.path(), port, 1);
    assert_eq!((service.state.clone(), service.data.clone()), (state, data));
    let b = &service.wait_all(&[&second])[0];
    ended_ok(b);
    // Nothing lost or run twice: every job is committed once, run or reused.
    assert_eq!(b["jobs_done"], b["jobs"], "{b}");
    assert_eq!(
        b["jobs_run"].as_u64().unwrap_or(0) + b["jobs_reused"].as_u64().unwrap_or(0),
        b["jobs"].as_u64().unwrap_or(0),
        "{b}"
    );
    let history = service.build(&first);
    ended_ok(&history);
    let logs = service.ask(&["logs", &second]);
    assert!(logs.contains("resumed"), "{logs}");
    let embedded = dir.path().join("embedded");
    summary(&submit("jobs/river.toml", &embedded, RIVER));
    assert_same_files(&service.data.join("river/v2"), &embedded);
    assert_eq!(
        std::fs::read_link(service.data.join("river/latest")).expect("latest"),
        Path::new("v2")
    );
}

/// The pids of `worker` processes whose command line contains `text`.
fn processes_with(text: &str) -> Vec<i32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let pid: i32 = e.file_name().to_str()?.parse().ok()?;
            let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
            let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            (cmdline.contains(text) && cmdline.contains("worker")).then_some(pid)
        })
        .collect()
}

/// A copy of river.toml with `extra` appended, beside a link to the assets.
fn river_with(dir: &Path, name: &str, text: &str) -> PathBuf {
    let jobs = dir.join("jobs");
    std::fs::create_dir_all(&jobs).expect("mkdir");
    let assets = dir.join("assets");
    if !assets.exists() {
        std::os::unix::fs::symlink(repo().join("assets"), &assets).expect("link");
    }
    let file = jobs.join(name);
    std::fs::write(&file, text).expect("write");
    file
}

fn river_text() -> String {
    std::fs::read_to_string(repo().join("jobs/river.toml")).expect("river")
}

#[test]
fn a_schedule_fires_twice_and_its_second_version_runs_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Every two seconds: below the default minimum interval of 60 s.
    let service = ServiceProcess::start_with(
        dir.path(),
        free_port(),
        2,
        &["--min-schedule-interval", "1"],
    );
    let text = format!(
        "{}\n[schedule]\ncron = \"*/2 * * * * *\"\ntimezone = \"UTC\"\n",
        river_text()
    );
    let job = river_with(dir.path(), "nightly.toml", &text);
    let mut args = vec!["schedule", "add", path(&job)];
    args.extend(RIVER);
    let added = service.ask(&args);
    assert!(added.contains("scheduled river"), "{added}");
    let listed = service.ask(&["schedule", "list"]);
    assert!(listed.contains("*/2 * * * * *"), "{listed}");
    // It is its adder's: adding again needs --replace, and only they may.
    let again = service.refused(&args);
    assert!(again.contains("give --replace"), "{again}");
    let owner = listed
        .split(" by ")
        .nth(1)
        .expect("an owner")
        .trim()
        .to_string();
    let mut theirs = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    theirs
        .args(&args)
        .args(["--replace", "--to", &service.to])
        .env("USER", "mallory")
        .current_dir(repo());
    let out = theirs.output().expect("runs");
    let why = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "another user replaced it");
    assert!(why.contains(&format!("is {owner}'s")), "{why}");
    // Two versions, one after the other.
    let deadline = Instant::now() + LONG;
    while service.status()["builds"].as_array().map_or(0, |b| b.len()) < 2 {
        assert!(Instant::now() < deadline, "{}", service.process.stderr());
        std::thread::sleep(Duration::from_millis(200));
    }
    service.ask(&["schedule", "remove", "river"]);
    // On a loaded machine the schedule may fire once more before the removal
    // lands: every version it started must end well, and the newest is latest.
    let ids: Vec<String> = service.status()["builds"]
        .as_array()
        .expect("builds")
        .iter()
        .filter_map(|b| b["id"].as_str().map(str::to_string))
        .collect();
    let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
    let all = service.wait_all(&ids);
    all.iter().for_each(ended_ok);
    let newest = all
        .iter()
        .filter_map(|b| b["version"].as_u64())
        .max()
        .expect("versions");
    let builds = service.wait_all(&["river-v1", "river-v2"]);
    let (first, second) = (&builds[0], &builds[1]);
    assert_eq!(second["origin"], format!("schedule river of {owner}"));
    assert_eq!(
        second["jobs_run"], 0,
        "an unchanged rebuild runs no job: {second}"
    );
    assert_eq!(second["jobs_reused"], second["jobs"]);
    let took = |b: &serde_json::Value| {
        (b["finished_ms"].as_u64().expect("finished")
            - b["submitted_ms"].as_u64().expect("submitted")) as f64
    };
    let ratio = took(second) / took(first);
    assert!(
        ratio < 0.5,
        "the unchanged rebuild took {ratio:.2} of the first's time"
    );
    assert_same_files(
        &service.data.join("river/v1"),
        &service.data.join("river/v2"),
    );
    assert_eq!(
        std::fs::read_link(service.data.join("river/latest")).expect("latest"),
        Path::new(&format!("v{newest}"))
    );
    assert!(service.ask(&["schedule", "list"]).contains("no schedules"));
}

/// Found by a tester: a cancelled build's worker went on computing its job
/// for 30 s and more, holding its slot. It now stops before its next demo.
#[test]
fn a_cancelled_build_stops_the_jobs_its_workers_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    // One shard of all 92 transitions, each demo 0.2 s slower: 18 s at least.
    let service = ServiceProcess::start_with_env(
        dir.path(),
        free_port(),
        1,
        &[],
        &[
            ("LEAP_FAULT_SLOW_JOB", "file-000"),
            ("RUST_LOG", "warn,leap_worker=info"),
        ],
    );
    let id = service.submit(
        "jobs/river.toml",
        &[
            "--set",
            "dataset.demos_per_transition=1",
            "--set",
            "dataset.transitions_per_shard=1000",
        ],
    );
    service
        .process
        .wait_for("output=data/chunk-000/file-000.parquet", LONG);
    let cancelled = service.ask(&["cancel", &id]);
    assert!(cancelled.contains("cancel"), "{cancelled}");
    let line = service
        .process
        .wait_for("abandoned after", Duration::from_secs(120));
    let done: u64 = line
        .split("abandoned after ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(
        done < 92 && line.contains("of 92 demos") && line.contains("file-000.parquet"),
        "{line}"
    );
    assert_eq!(service.wait_all(&[&id])[0]["state"], "cancelled");
    let folder = service.data.join("river/v1");
    assert!(!folder.join("data/chunk-000/file-000.parquet").exists());
}

/// Found by a tester: `cron = "* * * * * *"` made 18 versions in 15 s and
/// nothing ever deleted one. `[schedule] keep_last` bounds the folders, of
/// the versions from the same submitter or schedule only.
#[test]
fn a_job_file_keeps_its_last_versions_and_the_older_ones_are_deleted() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 2);
    let schedule = |keep: u32| {
        format!(
            "{}\n[schedule]\ncron = \"0 2 * * *\"\nkeep_last = {keep}\n",
            river_text()
        )
    };
    let zero = river_with(dir.path(), "zero.toml", &schedule(0));
    let why = service.refused(&["submit", path(&zero)]);
    assert!(
        why.contains("schedule.keep_last = 0 would delete every version"),
        "{why}"
    );
    let job = river_with(dir.path(), "kept.toml", &schedule(2));
    // Another user's version of the same task, first: a tester's keep_last
    // deleted everyone's versions; it keeps only its own origin's.
    let mut theirs = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    theirs
        .args(["submit", "jobs/river.toml", "--to", &service.to])
        .args(RIVER_SMALL_ARGS)
        .env("USER", "someone-else")
        .current_dir(repo());
    let out = theirs.output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let other = String::from_utf8(out.stdout)
        .expect("utf-8")
        .trim()
        .to_string();
    ended_ok(&service.wait_all(&[&other])[0]);
    let mut versions = Vec::new();
    // The third with another seed count: a changed version beside reused ones.
    for seeds in ["1", "1", "2"] {
        let mut args = RIVER_SMALL_ARGS.to_vec();
        let set = format!("dataset.demos_per_transition={seeds}");
        args.extend(["--set", &set]);
        let id = service.submit(path(&job), &args);
        ended_ok(&service.wait_all(&[&id])[0]);
        versions.push(id);
    }
    let v = |n: u32| service.data.join(format!("river/v{n}"));
    assert!(!v(2).exists(), "v2 is beyond the last 2 and still there");
    assert!(v(3).join("manifest.json").exists() && v(4).join("manifest.json").exists());
    assert_eq!(
        service.build(&other)["state"],
        "done",
        "someone else's version"
    );
    assert!(v(1).join("manifest.json").exists(), "someone else's folder");
    let first = service.build(&versions[0]);
    assert_eq!(first["state"], "removed", "{first}");
    let logs = service.ask(&["logs", &versions[0]]);
    assert!(
        logs.contains("deleted: its job file keeps the last 2 done versions of submit by"),
        "{logs}"
    );
    for id in &versions[1..] {
        assert_eq!(service.build(id)["state"], "done");
    }
    assert_eq!(
        std::fs::read_link(service.data.join("river/latest")).expect("latest"),
        Path::new("v4")
    );
    // What is kept still verifies: its reused shards are its own hard links.
    for n in [1, 3, 4] {
        let out = coordinator(&["verify", path(&v(n))]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

const RIVER_SMALL_ARGS: &[&str] = &["--set", "dataset.transitions_per_shard=40"];

/// River with its operation block split in two; `landing` words the second's goal.
fn two_blocks(landing: &str) -> String {
    river::two_operation_blocks(&river_text(), landing)
}

#[test]
fn more_seeds_run_only_the_new_jobs_and_a_reworded_goal_only_its_shards() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 2);
    let v1 = service.submit("jobs/river.toml", RIVER);
    let v1 = &service.wait_all(&[&v1])[0];
    ended_ok(v1);
    let three = [
        "--set",
        "dataset.demos_per_transition=3",
        "--set",
        "dataset.transitions_per_shard=10",
    ];
    let v2 = service.submit("jobs/river.toml", &three);
    let v2 = &service.wait_all(&[&v2])[0];
    ended_ok(v2);
    let per_seed = v1["jobs"].as_u64().expect("jobs") / 2;
    assert_eq!(v2["jobs"].as_u64(), Some(3 * per_seed));
    assert_eq!(
        v2["jobs_run"].as_u64(),
        Some(per_seed),
        "only the new seed runs: {v2}"
    );

    // One transition a shard, so that shards without a landing exist.
    let one = [
        "--set",
        "dataset.demos_per_transition=2",
        "--set",
        "dataset.transitions_per_shard=1",
    ];
    let before = river_with(dir.path(), "two.toml", &two_blocks(river::LANDING));
    let mut args = vec![path(&before)];
    args.extend(one);
    let v3 = service.submit(args[0], &args[1..]);
    ended_ok(&service.wait_all(&[&v3])[0]);
    let after = river_with(
        dir.path(),
        "two-reworded.toml",
        &two_blocks("carry the {entity} off the boat to the {to}"),
    );
    let mut args = vec![path(&after)];
    args.extend(one);
    let v4 = service.submit(args[0], &args[1..]);
    let v4 = &service.wait_all(&[&v4])[0];
    ended_ok(v4);
    // The shards holding a landing transition, from the plan itself.
    let job = leap_common::job_file::JobFile::load(&after, &[]).expect("loads");
    let smsl = leap_common::smsl::plan(&job.compile().expect("compiles")).expect("plans");
    let landing: Vec<bool> = smsl
        .transitions
        .iter()
        .map(|t| {
            smsl.operations[t.operation.0 as usize]
                .name
                .starts_with("land_")
        })
        .collect();
    let holding = landing.iter().filter(|l| **l).count() as u64;
    assert!(holding > 0 && holding < landing.len() as u64);
    assert_eq!(
        v4["jobs_run"].as_u64(),
        Some(2 * holding),
        "two seeds' shards with landings: {v4}"
    );
    // The rows that changed say so.
    let old = files(&service.data.join("river/v3"));
    let new = files(&service.data.join("river/v4"));
    let changed = old
        .iter()
        .filter(|(k, v)| k.starts_with("data/") && new.get(*k) != Some(v))
        .count() as u64;
    assert_eq!(changed, 2 * holding);
}

#[test]
fn bad_requests_are_refused_clearly_and_create_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 1);
    let broken = river_with(
        dir.path(),
        "broken.toml",
        &river_text().replacen(
            "demos_per_transition = 10",
            "demos_per_transition = \"many\"",
            1,
        ),
    );
    let why = service.refused(&["submit", path(&broken)]);
    let line = 1 + river_text()
        .lines()
        .position(|l| l.starts_with("demos_per_transition"))
        .expect("the line");
    assert!(
        why.contains(&format!("broken.toml:{line}:")) && why.contains("expected u32"),
        "{why}"
    );
    assert!(
        service.status()["builds"]
            .as_array()
            .expect("builds")
            .is_empty()
    );
    assert!(!service.data.join("river").exists(), "nothing is created");

    let why = service.refused(&["status", "river-v9"]);
    assert!(why.contains("no build river-v9"), "{why}");
    let why = service.refused(&["logs", "river-v9"]);
    assert!(why.contains("no build river-v9"), "{why}");

    let id = service.submit(
        "jobs/river.toml",
        &["--set", "dataset.demos_per_transition=1"],
    );
    ended_ok(&service.wait_all(&[&id])[0]);
    let why = service.refused(&["cancel", &id]);
    assert!(why.contains("is done already"), "{why}");

    let bad_cron = river_with(
        dir.path(),
        "cron.toml",
        &format!("{}\n[schedule]\ncron = \"0 25 * * *\"\n", river_text()),
    );
    let why = service.refused(&["schedule", "add", path(&bad_cron)]);
    let line = river_text().lines().count() + 3;
    assert!(
        why.contains(&format!("cron.toml:{line}")) && why.contains("does not parse"),
        "{why}"
    );
    // A tester's `* * * * * *` made 18 versions in 15 s.
    let every_second = river_with(
        dir.path(),
        "often.toml",
        &format!("{}\n[schedule]\ncron = \"* * * * * *\"\n", river_text()),
    );
    let why = service.refused(&["schedule", "add", path(&every_second)]);
    assert!(
        why.contains("fires every 1 s") && why.contains("at most every 60 s"),
        "{why}"
    );
    let no_schedule = service.refused(&["schedule", "add", "jobs/river.toml"]);
    assert!(
        no_schedule.contains("no [schedule] section"),
        "{no_schedule}"
    );

    // A build can be cancelled while it prepares, and while it runs; neither
    // becomes latest, and the workers go on to the next build.
    let preparing = service.submit("jobs/river.toml", RIVER);
    service.ask(&["cancel", &preparing]);
    assert_eq!(service.wait_all(&[&preparing])[0]["state"], "cancelled");
    let running = service.submit(
        "jobs/river.toml",
        &[
            "--set",
            "dataset.demos_per_transition=6",
            "--set",
            "dataset.transitions_per_shard=4",
        ],
    );
    let deadline = Instant::now() + LONG;
    loop {
        let b = service.build(&running);
        if b["state"] == "running" && b["jobs_run"].as_u64() > Some(0) {
            break;
        }
        assert_ne!(
            b["state"], "done",
            "the build ended before it could be cancelled"
        );
        assert!(Instant::now() < deadline, "no progress: {b}");
        std::thread::sleep(Duration::from_millis(50));
    }
    service.ask(&["cancel", &running]);
    let b = &service.wait_all(&[&running])[0];
    assert_eq!(b["state"], "cancelled");
    assert!(b["jobs_done"].as_u64() < b["jobs"].as_u64(), "{b}");
    assert_eq!(
        std::fs::read_link(service.data.join("river/latest")).expect("latest"),
        Path::new("v1"),
        "a cancelled version never becomes latest"
    );
    // `submit --wait` follows a build to its end and exits with its status.
    let waited = service.ask(&[
        "submit",
        "jobs/river.toml",
        "--set",
        "dataset.demos_per_transition=1",
        "--wait",
        "--json",
    ]);
    let waited: serde_json::Value = serde_json::from_str(&waited).expect("the build's JSON");
    ended_ok(&waited);
    let after = waited["id"].as_str().expect("an id").to_string();
    assert_eq!(
        std::fs::read_link(service.data.join("river/latest")).expect("latest"),
        Path::new(&format!("v{}", after.trim_start_matches("river-v")))
    );
}

/// A submission of `job` named `name` with the files its scene reads, as
/// `submit --to` would send it.
fn submission_of(job: &Path, name: &str) -> Submission {
    let file = leap_common::job_file::JobFile::load(job, &[]).expect("loads");
    Submission {
        job_name: name.into(),
        job_text: std::fs::read_to_string(job).expect("text"),
        assets: leap_sim::assets::read_assets(&file)
            .expect("assets")
            .into_iter()
            .map(|(path, bytes)| Asset { path, bytes })
            .collect(),
        priority: 1,
    }
}

/// The service's refusal of `submission`, sent as [`raw_submit`] sends it.
fn refused_raw(to: &str, submission: Submission) -> String {
    let reply = raw_submit(to, Control::Submit(submission))
        .join()
        .expect("the client");
    let ControlReply::Refused(why) = reply else {
        panic!("not refused: {reply:?}");
    };
    why
}

/// Sends `submission` as a client that checks nothing itself would (`submit
/// --to` checks the job file locally first), on a thread of its own: the
/// service's reply. It presents the loopback credential, as this user's
/// `coordinator` does.
fn raw_submit(to: &str, submission: Control) -> std::thread::JoinHandle<ControlReply> {
    let credential =
        session::port_of(to).and_then(leap_coordinator::service::local_credential::presented);
    assert!(credential.is_some(), "the service wrote its credential");
    let to = to.to_string();
    std::thread::Builder::new()
        .name("raw-client".into())
        .spawn(move || {
            rpc::runtime().expect("runtime").block_on(async move {
                let s = session::open(Role::Worker, &[], &[to], &Security::Plain)
                    .await
                    .expect("connects");
                // Routes to the service may take a moment after connecting.
                let bytes = rpc::ask_until(
                    &s,
                    &keys::control_operate("tester"),
                    &codec::encode(&submission),
                    credential.as_deref(),
                    LONG,
                    Instant::now() + LONG,
                )
                .await
                .unwrap_or_else(|e| panic!("{e}"));
                codec::decode::<ControlReply>(&bytes).expect("a reply")
            })
        })
        .expect("a thread")
}

/// A URDF nested thousands of levels deep overflowed the stack of the
/// service's check and aborted it, every running build with it. Now it is
/// refused before any parser sees it, and the running build goes on.
#[test]
fn a_deeply_nested_asset_is_refused_while_the_running_build_goes_on() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 1);
    let running = service.submit("jobs/river.toml", RIVER);
    // River's own files, one of them 3,000 levels of unknown elements deep.
    let mut deep = String::from("<robot name=\"boat\">\n<link name=\"base\">\n");
    deep.push_str(&"<x>".repeat(3_000));
    deep.push_str(&"</x>".repeat(3_000));
    deep.push_str("\n</link>\n</robot>\n");
    let mut submission = submission_of(&repo().join("jobs/river.toml"), "river.toml");
    let boat = submission
        .assets
        .iter_mut()
        .find(|a| a.path.ends_with("river/boat.urdf"))
        .expect("the boat");
    boat.bytes = deep.into_bytes();
    let why = refused_raw(&service.to, submission);
    assert!(
        why.contains("river/boat.urdf:3") && why.contains("nest more than"),
        "{why}"
    );
    let builds = service.wait_all(&[&running]);
    ended_ok(&builds[0]);
    assert_eq!(service.status()["builds"].as_array().map(Vec::len), Some(1));
}

/// The service settles a submission's scenes as `submit` does, whatever the
/// client checked: River with a ball for its human, placed past the red
/// land's edge, is refused naming the entity, and nothing is built.
#[test]
fn a_submitted_scene_that_does_not_come_to_rest_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 1);
    let mut submission = submission_of(&repo().join("jobs/river.toml"), "river.toml");
    let first_slot = "slots = [[0.035, 0.035, 0.01],";
    assert!(submission.job_text.contains(first_slot), "River's red land");
    // The red land is 0.15 m wide: the ball's centre 5 mm past its edge.
    submission.job_text =
        submission
            .job_text
            .replacen(first_slot, "slots = [[0.08, 0.035, 0.01],", 1);
    let human = submission
        .assets
        .iter_mut()
        .find(|a| a.path.ends_with("river/human.urdf"))
        .expect("the human");
    human.bytes = BALL_URDF.as_bytes().to_vec();
    let why = refused_raw(&service.to, submission);
    assert!(
        why.contains("`human` placed on `red_land`")
            && why.contains("does not come to rest where it is placed"),
        "{why}"
    );
    assert_eq!(service.status()["builds"].as_array().map(Vec::len), Some(0));
    assert!(!service.data.join("river").exists(), "nothing is created");
    // With check = "warn" it is taken, and `submit --to`, which checks the
    // job file before it sends it, shows the warning the service keeps to
    // itself.
    let jobs = copy_of_the_tasks(&dir.path().join("tasks"));
    std::fs::write(dir.path().join("tasks/assets/river/ball.urdf"), BALL_URDF).expect("a ball");
    let river = jobs.join("river.toml");
    let mut args = vec!["submit", path(&river)];
    args.extend_from_slice(&ROLLING_BALL);
    args.extend_from_slice(&["--set", "scene.check=\"warn\"", "--to", &service.to]);
    let taken = coordinator(&args);
    let stderr = String::from_utf8_lossy(&taken.stderr);
    assert!(taken.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: ") && stderr.contains("`human` placed on `red_land`"),
        "{stderr}"
    );
    let id = String::from_utf8_lossy(&taken.stdout).trim().to_string();
    service.ask(&["cancel", &id]);
}

/// On loopback without TLS, `USER=uid-0 coordinator schedule remove` by
/// another local user removed root's schedule: a login name proves nothing.
/// The service now takes changes only from clients of the user who started
/// it (a credential only that user can read); others may still read.
#[test]
fn another_local_user_may_read_a_loopback_service_but_not_change_it() {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 1);
    let build = service.submit("jobs/river.toml", RIVER);
    // The other user's copy of the program: ours sits under root's 0700 home.
    let theirs = tempfile::tempdir().expect("temp dir");
    std::fs::set_permissions(theirs.path(), std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let program = theirs.path().join("coordinator");
    std::fs::copy(env!("CARGO_BIN_EXE_coordinator"), &program).expect("copy");
    let as_nobody = |args: &[&str]| {
        Command::new(&program)
            .args(args)
            .args(["--to", &service.to])
            .uid(65534)
            .gid(65534)
            .env("USER", "root")
            .current_dir(theirs.path())
            .output()
            .expect("runs as nobody")
    };
    let status = as_nobody(&["status", "--json"]);
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let cancel = as_nobody(&["cancel", &build]);
    let why = String::from_utf8_lossy(&cancel.stderr);
    assert!(
        !cancel.status.success(),
        "another user cancelled root's build"
    );
    assert!(
        why.contains("takes changes only from the user who started it"),
        "{why}"
    );
    ended_ok(&service.wait_all(&[&build])[0]);
    let logs = service.ask(&["logs", &build]);
    assert!(!logs.contains("cancel"), "{logs}");
}

/// A tester's submission carried 5 MB beside River's 44 kB of assets, and the
/// service kept all of it in its store, once per build and schedule. Now only
/// the files the scene reads are kept. Its job name's terminal controls,
/// printed raw by `logs`, are shown escaped.
#[test]
fn files_sent_beside_a_job_file_but_not_read_by_its_scene_are_not_kept() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 1);
    // Terminal controls in the name: retitle the window, clear the screen.
    let mut submission = submission_of(
        &repo().join("jobs/river.toml"),
        "river\u{1b}]0;owned\u{7}\u{1b}[2J.toml",
    );
    let used: u64 = submission.assets.iter().map(|a| a.bytes.len() as u64).sum();
    submission.assets.push(Asset {
        path: "river/unused.bin".into(),
        bytes: vec![0x5a; 5 << 20],
    });
    let reply = raw_submit(&service.to, Control::Submit(submission))
        .join()
        .expect("the client");
    let ControlReply::Submitted { build, .. } = reply else {
        panic!("not submitted: {reply:?}");
    };
    ended_ok(&service.wait_all(&[build.as_str()])[0]);
    let logs = service.ask(&["logs", &build]);
    assert!(
        !logs.contains('\u{1b}') && logs.contains("river\\u{1b}]0;owned\\u{7}"),
        "printed raw: {logs:?}"
    );
    let stored: u64 = std::fs::read_dir(&service.state)
        .expect("state folder")
        .map(|e| e.expect("entry").metadata().expect("metadata").len())
        .sum();
    assert!(
        stored < 4 << 20,
        "the store has {stored} bytes for {used} bytes of assets read"
    );
}

/// A tester's three submits of a 12-ring Hanoi froze the service for 20 s:
/// the job file was planned on its loop. Now a submission is checked beside
/// it, `status` answers meanwhile, and the plan may grow only to the
/// service's limits, whatever the job file says.
#[test]
fn a_large_job_file_is_checked_beside_the_loop_within_the_services_limits() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service =
        ServiceProcess::start_with(dir.path(), free_port(), 1, &["--max-states", "3000000"]);
    // 14 rings: 4,782,969 states, over the service's 3,000,000 (seconds of
    // enumeration, a small table); the job file raises its own limit, which
    // the service does not honour.
    let mut text = format!(
        "{}\n[plan]\nmax_states = 10000000\n\n[scene]\ntolerance = {{ position_m = 0.01, yaw_deg = 15.0 }}\n\n",
        leap_fixtures::hanoi::hanoi_job(14)
    );
    for stand in ["blue", "red", "brown"] {
        text.push_str(&format!(
            "[[scene.fixed]]\nname = \"{stand}_stand\"\nasset = \"hanoi/stand_{stand}.urdf\"\nfootprint_m = 0.075\n\n\
             [scene.positions.{stand}]\non = \"{stand}_stand\"\nslots = [[0.0, 0.0, 0.01]]\n\n"
        ));
    }
    for ring in 0..14 {
        text.push_str(&format!(
            "[scene.entities.ring{ring}]\nasset = \"hanoi/ring_gray.urdf\"\nsymmetric = true\n\n"
        ));
    }
    let job = river_with(dir.path(), "hanoi-14.toml", &text);
    // Sent as a client that checks nothing itself would (`submit --to` plans
    // locally first, and would spend the time on the client).
    let submission = Control::Submit(submission_of(&job, "hanoi-14.toml"));
    let big = raw_submit(&service.to, submission);
    let mut answered_meanwhile = 0;
    while !big.is_finished() {
        let _ = service.status();
        if !big.is_finished() {
            answered_meanwhile += 1;
        }
    }
    let reply = big.join().expect("the client");
    let ControlReply::Refused(why) = reply else {
        panic!("not refused: {reply:?}");
    };
    assert!(
        why.contains("this service plans at most") && why.contains("3000000 states"),
        "{why}"
    );
    // On the loop, a status queued behind the check would answer at most once,
    // as the check ended.
    assert!(
        answered_meanwhile >= 2,
        "status answered {answered_meanwhile} times while the job file was being planned"
    );
    assert!(
        service.status()["builds"]
            .as_array()
            .expect("builds")
            .is_empty(),
        "a refused submission creates nothing"
    );
}

/// A `--state` on a read-only file system (root ignores permission bits, so a
/// read-only bind mount in a mount namespace of its own) is named, with what
/// to do, instead of SQLite's "unable to open database file (code 14)".
#[test]
fn a_read_only_state_folder_is_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    let state = dir.path().join("state");
    std::fs::create_dir_all(&state).expect("mkdir");
    let serve = format!(
        "mount --bind {s} {s} && mount -o remount,bind,ro {s} && exec {bin} serve --state {s} --data {d} --workers 1 --listen tcp/127.0.0.1:{port}",
        s = path(&state),
        d = path(&dir.path().join("data")),
        bin = env!("CARGO_BIN_EXE_coordinator"),
        port = free_port(),
    );
    let out = Command::new("unshare")
        .args(["--mount", "--propagation", "private", "sh", "-c", &serve])
        .output()
        .expect("unshare runs (util-linux)");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(path(&state)) && stderr.contains("Read-only file system"),
        "{stderr}"
    );
    assert!(!stderr.contains("code 14"), "{stderr}");
}

/// Found by a tester: a full `--state` disk ended the whole service
/// ("database or disk is full"). Now it takes no new work, answers status,
/// and once there is space the build it was running finishes whole.
#[test]
fn a_full_state_disk_pauses_the_service_and_space_resumes_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (state, data) = (dir.path().join("state"), dir.path().join("data"));
    std::fs::create_dir_all(&state).expect("mkdir");
    let port = free_port();
    let to = format!("tcp/127.0.0.1:{port}");
    // The store on a 4 MB disk of its own, in a mount namespace of its own.
    let serve = format!(
        "mount -t tmpfs -o size=4m tmpfs {s} && exec {bin} serve --state {s} --data {d} --workers 1 --listen {to}",
        s = path(&state),
        d = path(&data),
        bin = env!("CARGO_BIN_EXE_coordinator"),
    );
    let mut cmd = Command::new("unshare");
    cmd.args(["--mount", "--propagation", "private", "sh", "-c", &serve])
        .env("LEAP_FAULT_SLOW_JOB", "file-001")
        .env("RUST_LOG", "warn,leap_worker=info");
    let process = Watched::spawn(&mut cmd);
    process.wait_for("serving:", Duration::from_secs(60));
    let service = ServiceProcess {
        process,
        to,
        state: state.clone(),
        data,
    };
    let id = service.submit("jobs/river.toml", RIVER_SMALL_SHARDS);
    service
        .process
        .wait_for("output=data/chunk-000/file-001.parquet", LONG);
    // Fill the service's disk, seen through its own root.
    let filler = PathBuf::from(format!("/proc/{}/root", service.process.pid()))
        .join(state.strip_prefix("/").expect("absolute"))
        .join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).expect("filler");
        for chunk in [1 << 16, 512] {
            let block = vec![0u8; chunk];
            while f.write_all(&block).is_ok() {}
        }
        let _ = f.sync_all();
    }
    let why = service.refused(&["submit", "jobs/river.toml"]);
    assert!(why.contains("--state disk is full"), "{why}");
    // The slow shard's commit waits for space; status still answers meanwhile.
    service
        .process
        .wait_for("cannot record committed jobs", LONG);
    assert_eq!(service.build(&id)["state"], "running");
    std::fs::remove_file(&filler).expect("space again");
    let built = service.wait_all(&[&id]);
    ended_ok(&built[0]);
    let out = coordinator(&["verify", path(&service.data.join("river/v1"))]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let again = service.submit("jobs/river.toml", RIVER_SMALL_SHARDS);
    ended_ok(&service.wait_all(&[&again])[0]);
}

/// River, one seed, three shards.
const RIVER_SMALL_SHARDS: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=1",
    "--set",
    "dataset.transitions_per_shard=40",
];

/// Each service owns its folders: a second one on the same `--data` (which
/// would number the same versions and write into the same folders) or the
/// same `--state` refuses to start, and the first one serves on unharmed.
#[test]
fn a_second_service_on_the_same_folders_refuses_to_start() {
    let dir = tempfile::tempdir().expect("temp dir");
    let service = ServiceProcess::start(dir.path(), free_port(), 1);
    for (state, data, why) in [
        (
            dir.path().join("state-2"),
            service.data.clone(),
            "another `coordinator serve` writes --data",
        ),
        (
            service.state.clone(),
            dir.path().join("data-2"),
            "another `coordinator serve` uses --state",
        ),
    ] {
        let to = format!("tcp/127.0.0.1:{}", free_port());
        let mut second = Watched::spawn(
            Command::new(env!("CARGO_BIN_EXE_coordinator"))
                .args(["serve", "--listen", &to, "--state", path(&state)])
                .args(["--data", path(&data), "--workers", "1"])
                .current_dir(repo()),
        );
        let (status, _) = second.finish(Duration::from_secs(60));
        assert!(
            !status.success(),
            "a second service started beside the first"
        );
        assert!(second.stderr().contains(why), "{}", second.stderr());
    }
    let id = service.submit(
        "jobs/river.toml",
        &["--set", "dataset.demos_per_transition=1"],
    );
    ended_ok(&service.wait_all(&[&id])[0]);
}

/// Headless Chromium on a closed network, as root (background networking off,
/// or its connections fail many at a time).
const CHROMIUM: [&str; 8] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
];

/// What headless Chromium renders of `url`: the DOM after load, and a screenshot.
fn chromium(url: &str, dir: &Path, shot: &str) -> String {
    let profile = tempfile::tempdir().expect("profile");
    let out = Command::new("chromium")
        .args(CHROMIUM)
        .arg("--window-size=1280,1000")
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", dir.join(shot).display()))
        .arg(url)
        .output()
        .expect("chromium runs (scripts/test.sh installs Debian's chromium)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let png = std::fs::read(dir.join(shot)).expect("a screenshot");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "an empty screenshot"
    );
    let out = Command::new("chromium")
        .args(CHROMIUM)
        .arg("--dump-dom")
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(url)
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

#[test]
fn the_status_page_shows_builds_workers_and_the_machine_in_a_browser() {
    let dir = tempfile::tempdir().expect("temp dir");
    let http = free_port();
    let addr = format!("127.0.0.1:{http}");
    let service = ServiceProcess::start_with(dir.path(), free_port(), 2, &["--http", &addr]);
    let id = service.submit(
        "jobs/river.toml",
        &["--set", "dataset.demos_per_transition=1"],
    );
    ended_ok(&service.wait_all(&[&id])[0]);
    // The page refreshes from the loop twice a second.
    let deadline = Instant::now() + Duration::from_secs(30);
    let dom = loop {
        let dom = chromium(&format!("http://{addr}/"), dir.path(), "index.png");
        if dom.contains(r#"class="state done""#) || Instant::now() > deadline {
            break dom;
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    assert!(dom.contains("<h1>leap builds</h1>"), "{dom}");
    assert!(dom.contains(r#"data-build="river-v1""#), "{dom}");
    assert!(dom.contains(r#"class="state done">done</td>"#), "{dom}");
    assert!(dom.contains("92/92 demos"), "{dom}");
    assert!(dom.contains("/build/river-v1/manifest.json"), "{dom}");
    assert_eq!(dom.matches(r#"<tr class="worker">"#).count(), 2, "{dom}");

    let page = chromium(
        &format!("http://{addr}/build/river-v1"),
        dir.path(),
        "build.png",
    );
    let smsl: serde_json::Value = serde_json::from_slice(
        &std::fs::read(service.data.join("river/v1/smsl.json")).expect("smsl"),
    )
    .expect("json");
    let states = smsl["states"].as_array().expect("states").len();
    let transitions = smsl["transitions"].as_array().expect("transitions").len();
    assert_eq!(
        page.matches(r#"class="state"#).count() - 1,
        states,
        "one node per state (and the row's state cell)"
    );
    assert_eq!(
        page.matches(r#"class="edge done""#).count(),
        transitions,
        "every transition drawn done"
    );
    // The API serves what `status --json` prints.
    let api: serde_json::Value = serde_json::from_str(
        &chromium(&format!("http://{addr}/api/status"), dir.path(), "api.png")
            .split("<pre")
            .nth(1)
            .and_then(|p| p.split_once('>'))
            .map(|(_, rest)| rest.split("</pre>").next().unwrap_or("").to_string())
            .expect("the JSON in a <pre>")
            .replace("&quot;", "\"")
            .replace("&gt;", ">")
            .replace("&lt;", "<")
            .replace("&amp;", "&"),
    )
    .expect("status JSON");
    assert_eq!(api["builds"][0]["id"], "river-v1");
    assert_eq!(api["builds"][0]["state"], "done");
}
