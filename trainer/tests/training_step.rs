//! `[train]` in a job file: `coordinator submit` builds the dataset, then hands
//! a train job and an eval job to a local `worker --train`, which runs this
//! trainer. A trainer killed mid-training costs one attempt: the next one
//! resumes from its last checkpoint. Real processes, real Zenoh on loopback.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::support::{bin, path, repo};

/// Hanoi with a `[train]` section of `steps` steps, a checkpoint every 5.
fn job_with_training(dir: &Path, steps: u64) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(repo().join("jobs/hanoi.toml")).expect("hanoi");
    text.push_str(&format!("\n[train]\nsteps = {steps}\n"));
    text.push_str(
        r#"batch = 4
episodes = 1
rollouts = 1

[train.set]
"train.every" = 5
"train.warmup" = 2
"#,
    );
    let job = dir.join("hanoi-train.toml");
    std::fs::write(&job, text).expect("job file");
    job
}

fn submit(job: &Path, out: &Path, extra: &[&str]) -> Command {
    submit_on(job, out, "2", extra)
}

/// `submit` with `workers` local workers.
fn submit_on(job: &Path, out: &Path, workers: &str, extra: &[&str]) -> Command {
    let assets = format!("scene.assets=\"{}\"", path(&repo().join("assets")));
    let mut c = Command::new(bin("coordinator"));
    c.args([
        "submit",
        path(job),
        "--out",
        path(out),
        "--workers",
        workers,
    ])
    .args(["--set", &assets, "--set", "dataset.demos_per_transition=2"])
    .args(extra)
    .current_dir(repo());
    c
}

/// The pid of the trainer process training into `out`, if one runs.
fn trainer_of(out: &Path) -> Option<i32> {
    let needle = path(out);
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_trainer = args.first().is_some_and(|a| a.ends_with("/trainer"));
        if is_trainer
            && args.get(1).is_some_and(|a| a == "train")
            && args.iter().any(|a| a.contains(needle))
        {
            return Some(pid);
        }
    }
    None
}

#[test]
fn a_train_section_trains_and_evaluates_and_a_killed_trainer_resumes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let job = job_with_training(dir.path(), 30);
    let out = dir.path().join("hanoi");
    let mut child = submit(&job, &out, &[])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("coordinator starts");
    let rx = stderr_lines(&mut child);
    let mut lines = Vec::new();
    // Wait for the second checkpoint, then kill the trainer that wrote it.
    wait_line(&rx, "step 10:", &mut lines);
    let pid = trainer_of(&out).expect("a trainer process trains into the folder");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill the trainer");
    let output = child.wait_with_output().expect("coordinator ends");
    lines.extend(rx.try_iter());
    let log = lines.join("\n");
    assert!(output.status.success(), "stderr:\n{log}");
    assert!(
        log.contains("the trainer was killed by signal 9"),
        "the killed attempt is reported:\n{log}"
    );
    let resumed = resumed_steps(&log);
    assert!(
        resumed.len() == 1 && resumed[0] >= 10,
        "the second attempt resumes from a checkpoint at step 10 or later: {resumed:?}\n{log}"
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("trained and evaluated: mean success"),
        "{stdout}"
    );

    let read = |rel: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join(rel)).expect(rel)).expect("JSON")
    };
    let state = read("model/state.json");
    assert_eq!(state["step"], 30, "trained to the end: {state}");
    let eval = read("model/eval.json");
    let mean = eval["mean_success"].as_f64().expect("mean_success");
    assert!((0.0..=1.0).contains(&mean), "{eval}");
    assert_eq!(eval["per_operation"].as_object().map(|o| o.len()), Some(9));
    assert_eq!(eval["rollouts"]["puzzles"], 1);
    let plot = std::fs::read(out.join("model/eval.png")).expect("plot");
    assert!(plot.starts_with(b"\x89PNG"), "the bar chart is a PNG");

    // Recorded with the build: a second submit runs nothing, inspect shows it.
    let again = submit(&job, &out, &["--json"])
        .output()
        .expect("submit again");
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&again.stdout).expect("JSON");
    assert_eq!(v["jobs_run"], 0);
    assert_eq!(v["train"]["jobs_run"], 0, "{v}");
    assert_eq!(v["train"]["mean_success"], eval["mean_success"]);
    let inspect = Command::new(bin("coordinator"))
        .args(["inspect", path(&out), "--json"])
        .output()
        .expect("inspect");
    let v: serde_json::Value = serde_json::from_slice(&inspect.stdout).expect("JSON");
    assert_eq!(v["model"]["eval"]["mean_success"], eval["mean_success"]);
    assert_eq!(v["model"]["steps"], 30);
    let text = Command::new(bin("coordinator"))
        .args(["inspect", path(&out)])
        .output()
        .expect("inspect");
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("model (30 steps): mean success"), "{text}");
}

#[test]
fn bad_train_sections_are_refused_before_any_demo_runs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let job = job_with_training(dir.path(), 30);
    for (setting, expected) in [
        ("train.set.x=1", "needs a table"),
        ("train.episodes=0", "train.episodes is 0"),
        ("train.steps=0", "train.steps is 0"),
        ("train.batch=100000000000", "train.batch is 100000000000"),
        ("train.rollouts=100000000", "train.rollouts 100000000"),
        ("train.nope=1", "unknown field"),
    ] {
        let out = dir.path().join("refused");
        let o = submit(&job, &out, &["--set", setting])
            .output()
            .expect("submit");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{setting} is refused");
        assert!(err.contains(expected), "{setting}: {err}");
        assert!(!out.exists(), "{setting}: nothing is written");
    }
}

/// A free loopback port.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A child process killed when the test ends, however it ends.
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `coordinator serve` whose stderr lines arrive on a channel.
fn service(state: &Path, data: &Path, to: &str) -> (Killed, mpsc::Receiver<String>) {
    let mut child = Command::new(bin("coordinator"))
        .args([
            "serve",
            "--listen",
            to,
            "--state",
            path(state),
            "--data",
            path(data),
        ])
        .args(["--workers", "2"])
        .current_dir(repo())
        .stderr(Stdio::piped())
        .spawn()
        .expect("service starts");
    let rx = stderr_lines(&mut child);
    (Killed(child), rx)
}

/// `coordinator ARGS --to TO`, which must succeed; its stdout.
fn client(to: &str, args: &[&str]) -> String {
    let o = Command::new(bin("coordinator"))
        .args(args)
        .args(["--to", to])
        .current_dir(repo())
        .output()
        .expect("client runs");
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).expect("utf-8")
}

/// The steps the trainer said it resumed from, in `log`'s order.
fn resumed_steps(log: &str) -> Vec<u64> {
    log.lines()
        .filter_map(|l| l.strip_prefix("resuming from the checkpoint at step "))
        .filter_map(|rest| rest.split(' ').next()?.parse().ok())
        .collect()
}

/// The lines a child writes to its (piped) stderr, as they come.
fn stderr_lines(child: &mut std::process::Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel::<String>();
    let stderr = child.stderr.take().expect("stderr is piped");
    std::thread::Builder::new()
        .name("stderr".into())
        .spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    return;
                }
            }
        })
        .expect("reader thread");
    rx
}

/// Reads lines until one starts with `prefix`; every line read.
fn wait_line(rx: &mpsc::Receiver<String>, prefix: &str, seen: &mut Vec<String>) {
    let deadline = Instant::now() + Duration::from_secs(900);
    loop {
        let line = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .unwrap_or_else(|_| panic!("no line `{prefix}...`; stderr:\n{}", seen.join("\n")));
        let found = line.starts_with(prefix);
        seen.push(line);
        if found {
            return;
        }
    }
}

#[test]
fn a_service_trains_each_version_and_resumes_training_after_a_kill() {
    let dir = tempfile::tempdir().expect("temp dir");
    let job = job_with_training(dir.path(), 30);
    let (state, data) = (dir.path().join("state"), dir.path().join("data"));
    let to = format!("tcp/127.0.0.1:{}", free_port());
    let (first, rx) = service(&state, &data, &to);
    let mut seen = Vec::new();
    wait_line(&rx, "serving:", &mut seen);
    let assets = format!("scene.assets=\"{}\"", path(&repo().join("assets")));
    let client = |args: &[&str]| client(&to, args);
    let build = client(&[
        "submit",
        path(&job),
        "--set",
        &assets,
        "--set",
        "dataset.demos_per_transition=2",
    ])
    .trim()
    .to_string();
    // Killed once the training step has a checkpoint: the restarted service
    // reuses the dataset and resumes the step.
    wait_line(&rx, "step 10:", &mut seen);
    let status: serde_json::Value =
        serde_json::from_str(&client(&["status", "--json"])).expect("status");
    assert_eq!(status["builds"][0]["state"], "training", "{status}");
    // Its dataset is built: every demo is done (it showed `training 0/N demos`).
    assert_eq!(
        status["builds"][0]["demos_done"], status["builds"][0]["demos"],
        "{status}"
    );
    drop(first);
    let (second, rx) = service(&state, &data, &to);
    let deadline = Instant::now() + Duration::from_secs(900);
    let b = loop {
        let s: serde_json::Value =
            serde_json::from_str(&client(&["status", "--json"])).expect("status");
        let b = s["builds"][0].clone();
        if ["done", "failed", "cancelled"].contains(&b["state"].as_str().unwrap_or("")) {
            break b;
        }
        assert!(Instant::now() < deadline, "still {b}");
        std::thread::sleep(Duration::from_millis(300));
    };
    seen.extend(rx.try_iter());
    let log = seen.join("\n");
    assert_eq!(b["state"], "done", "{b}\n{log}");
    assert_eq!(b["id"], build.as_str());
    let mean = b["mean_success"]
        .as_f64()
        .expect("status shows the mean success");
    assert!((0.0..=1.0).contains(&mean));
    let resumed = resumed_steps(&log);
    assert!(
        resumed.len() == 1 && resumed[0] >= 10,
        "the step resumed from its checkpoint at step 10 or later: {resumed:?}\n{log}"
    );
    let latest = data.join("hanoi/latest/model/eval.json");
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&latest).expect("latest has the model"))
            .expect("JSON");
    assert_eq!(eval["mean_success"].as_f64(), Some(mean));
    let logs = client(&["logs", &build]);
    assert!(
        logs.contains("trained and evaluated: mean success"),
        "{logs}"
    );
    drop(second);
}

/// Cancelling a build in its training step stops the trainer at once: the
/// worker abandons the job (it went on training, holding its slot, before).
#[test]
fn cancelling_a_training_step_stops_its_trainer() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Long enough that only a stop ends it before the cancel is seen.
    let job = job_with_training(dir.path(), 300);
    let (state, data) = (dir.path().join("state"), dir.path().join("data"));
    let to = format!("tcp/127.0.0.1:{}", free_port());
    let (_service, rx) = service(&state, &data, &to);
    let mut seen = Vec::new();
    wait_line(&rx, "serving:", &mut seen);
    let assets = format!("scene.assets=\"{}\"", path(&repo().join("assets")));
    let client = |args: &[&str]| client(&to, args);
    let build = client(&["submit", path(&job), "--set", &assets])
        .trim()
        .to_string();
    wait_line(&rx, "step 10:", &mut seen);
    client(&["cancel", &build]);
    let deadline = Instant::now() + Duration::from_secs(120);
    let line = loop {
        let line = rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .unwrap_or_else(|_| panic!("no abandoned trainer; stderr:\n{}", seen.join("\n")));
        seen.push(line.clone());
        if line.contains("job abandoned after") {
            break line;
        }
    };
    assert!(line.contains("s of train"), "{line}");
    // Stopped, not finished: the trainer never reached its last step.
    assert!(
        !seen.iter().any(|l| l.starts_with("step 300:")),
        "{}",
        seen.join("\n")
    );
}

/// `worker --connect tcp/127.0.0.1:PORT ARGS`, its stderr lines on a channel.
fn remote_worker(port: u16, args: &[&str]) -> (Killed, mpsc::Receiver<String>) {
    let mut child = Command::new(bin("worker"))
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .args(args)
        .current_dir(repo())
        .stderr(Stdio::piped())
        .spawn()
        .expect("worker starts");
    let rx = stderr_lines(&mut child);
    (Killed(child), rx)
}

#[test]
fn a_train_job_resumes_on_another_machine_from_the_checkpoint_its_first_worker_sent() {
    let dir = tempfile::tempdir().expect("temp dir");
    let job = job_with_training(dir.path(), 30);
    let out = dir.path().join("hanoi");
    let port = free_port();
    // No local workers: one simulation worker builds the dataset, and two
    // training workers with folders of their own (two machines) train.
    let listen = format!("tcp/127.0.0.1:{port}");
    let mut coordinator = submit_on(&job, &out, "0", &["--listen", &listen])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("coordinator starts");
    let coordinator_log = stderr_lines(&mut coordinator);
    let _sim = remote_worker(port, &[]);
    let (first_dir, second_dir) = (dir.path().join("machine-a"), dir.path().join("machine-b"));
    let (mut first, first_log) = remote_worker(port, &["--train", "--train-dir", path(&first_dir)]);
    let mut seen = Vec::new();
    // The second checkpoint is written (and sent); then the machine dies.
    wait_line(&first_log, "step 10:", &mut seen);
    let kept = out.join(".leap/checkpoints");
    let deadline = Instant::now() + Duration::from_secs(60);
    let kept_step = || -> Option<u64> {
        let job = std::fs::read_dir(&kept).ok()?.flatten().next()?;
        let state = std::fs::read(job.path().join("state.json")).ok()?;
        serde_json::from_slice::<serde_json::Value>(&state).ok()?["step"].as_u64()
    };
    while kept_step().is_none_or(|step| step < 10) {
        assert!(
            Instant::now() < deadline,
            "no checkpoint of step 10 reached the coordinator"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(first.0.id() as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill the first training worker");
    let _ = first.0.wait();

    let (_second, second_log) = remote_worker(port, &["--train", "--train-dir", path(&second_dir)]);
    let output = coordinator.wait_with_output().expect("coordinator ends");
    let log: Vec<String> = coordinator_log.try_iter().collect();
    assert!(output.status.success(), "coordinator:\n{}", log.join("\n"));
    let mut second_lines = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while let Ok(line) = second_log.recv_timeout(deadline.saturating_duration_since(Instant::now()))
    {
        second_lines.push(line);
        if second_lines
            .iter()
            .any(|l| l.contains("resuming from the checkpoint at step"))
        {
            break;
        }
    }
    let second_text = second_lines.join("\n");
    let resumed = resumed_steps(&second_text);
    assert!(
        resumed.len() == 1 && resumed[0] >= 10,
        "the second machine resumes from the first one's checkpoint, not from step 0: {resumed:?}\n{second_text}"
    );
    assert!(
        second_text.contains("resuming from the checkpoint the coordinator kept"),
        "{second_text}"
    );
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("model/state.json")).expect("state"))
            .expect("JSON");
    assert_eq!(state["step"], 30, "trained to the end: {state}");
    assert!(
        !kept.exists() || std::fs::read_dir(&kept).is_ok_and(|mut d| d.next().is_none()),
        "the committed job's checkpoint is removed"
    );
    // Nothing of the checkpoint is part of the dataset.
    let verify = Command::new(bin("coordinator"))
        .args(["verify", path(&out)])
        .output()
        .expect("verify");
    assert!(
        verify.status.success(),
        "{}",
        String::from_utf8_lossy(&verify.stdout)
    );
}
