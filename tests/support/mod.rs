//! Helpers the end-to-end tests share: the real binaries, run from the repository.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub mod chat_server;
pub mod hosts;
pub mod raw_client;

/// The repository root (job files are given relative to it).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `coordinator ARGS` from the repository root.
pub fn coordinator(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("coordinator runs")
}

/// `worker ARGS` from the repository root.
pub fn worker(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("worker runs")
}

/// `coordinator submit JOB --json --out OUT EXTRA...`.
pub fn submit(job: &str, out: &Path, extra: &[&str]) -> Output {
    let out = out.to_str().expect("utf-8");
    let mut args = vec!["submit", job, "--json", "--out", out];
    args.extend_from_slice(extra);
    coordinator(&args)
}

/// The JSON object a successful command printed.
pub fn summary(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// The stderr of a command that must have failed with exit code 1.
pub fn refused(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(1),
        "expected a refusal; stdout: {} stderr: {stderr}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(!stderr.contains("panicked"), "a panic: {stderr}");
    stderr
}

/// Every file under `dir` (relative path -> bytes), without the build's own
/// bookkeeping in `.leap/` (the journal's order follows completion order).
pub fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("readable") {
            let entry = entry.expect("entry");
            let path = entry.path();
            let kind = entry.file_type().expect("type");
            if kind.is_dir() {
                if !path.ends_with(".leap") {
                    stack.push(path);
                }
            } else if kind.is_file() {
                let rel = path
                    .strip_prefix(dir)
                    .expect("inside")
                    .to_string_lossy()
                    .into_owned();
                out.insert(rel, std::fs::read(&path).expect("readable"));
            }
        }
    }
    out
}

/// Both folders hold the same files with the same bytes.
pub fn assert_same_files(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "different file sets"
    );
    for (name, bytes) in &fa {
        assert!(bytes == &fb[name], "{name} differs");
    }
}

/// A small river build: one seed, every transition (92 demos in 3 shards).
pub const RIVER_SMALL: &[&str] = &[
    "--set",
    "dataset.demos_per_transition=1",
    "--set",
    "dataset.transitions_per_shard=40",
];

/// A free TCP port on loopback (each test its own).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// How many times its limit a wait on a [`Watched`] process may last in all
/// while the process keeps writing lines.
pub const PROGRESS_CAP: u32 = 5;

/// A child process whose stderr lines are collected as they come, so a test can
/// wait for a line instead of sleeping.
pub struct Watched {
    pid: i32,
    lines: std::sync::Arc<(std::sync::Mutex<Vec<String>>, std::sync::Condvar)>,
    exit: std::sync::mpsc::Receiver<(std::process::ExitStatus, String)>,
    status: Option<(std::process::ExitStatus, String)>,
}

impl Watched {
    /// Starts `cmd` with stdout and stderr piped.
    pub fn spawn(cmd: &mut Command) -> Watched {
        use std::io::{BufRead, Read};
        let mut child = cmd
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("the program starts");
        let pid = child.id() as i32;
        let lines =
            std::sync::Arc::new((std::sync::Mutex::new(Vec::new()), std::sync::Condvar::new()));
        let stderr = child.stderr.take().expect("piped");
        let sink = lines.clone();
        let reader = std::thread::Builder::new()
            .name(format!("stderr-{pid}"))
            .spawn(move || {
                for line in std::io::BufReader::new(stderr).lines() {
                    let Ok(line) = line else { break };
                    let (list, ready) = &*sink;
                    list.lock().expect("lines").push(line);
                    ready.notify_all();
                }
            })
            .expect("a thread");
        let mut stdout = child.stdout.take().expect("piped");
        let (tx, exit) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name(format!("wait-{pid}"))
            .spawn(move || {
                let mut out = String::new();
                let _ = stdout.read_to_string(&mut out);
                let status = child.wait().expect("reaped");
                let _ = reader.join();
                let _ = tx.send((status, out));
            })
            .expect("a thread");
        Watched {
            pid,
            lines,
            exit,
            status: None,
        }
    }

    /// Waits until a stderr line contains `pattern`; the line. Fails when
    /// `limit` passes without a new line (progress, not wall time: a starved
    /// machine slows a process without stopping it), or past
    /// [`PROGRESS_CAP`] times `limit` in all.
    pub fn wait_for(&self, pattern: &str, limit: std::time::Duration) -> String {
        let started = std::time::Instant::now();
        let (list, ready) = &*self.lines;
        let mut lines = list.lock().expect("lines");
        let (mut seen, mut last_progress) = (lines.len(), started);
        loop {
            if let Some(l) = lines.iter().find(|l| l.contains(pattern)) {
                return l.clone();
            }
            let now = std::time::Instant::now();
            if lines.len() > seen {
                (seen, last_progress) = (lines.len(), now);
            }
            let deadline = (last_progress + limit).min(started + limit * PROGRESS_CAP);
            assert!(
                now < deadline,
                "no line with {pattern:?} within {limit:?} of the last line ({:?} in all); stderr so far:\n{}",
                now - started,
                lines.join("\n")
            );
            lines = ready.wait_timeout(lines, deadline - now).expect("lines").0;
        }
    }

    /// Its process id.
    pub fn pid(&self) -> i32 {
        self.pid
    }

    /// Every stderr line so far.
    pub fn stderr(&self) -> String {
        self.lines.0.lock().expect("lines").join("\n")
    }

    /// Sends `signal` to the process.
    pub fn signal(&self, signal: nix::sys::signal::Signal) {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid), signal);
    }

    /// Waits for the exit (killing the process past `limit`): status and stdout.
    pub fn finish(&mut self, limit: std::time::Duration) -> (std::process::ExitStatus, String) {
        if self.status.is_none() {
            // As `wait_for`: `limit` without a new stderr line, or the cap.
            let started = std::time::Instant::now();
            let (mut seen, mut last_progress) =
                (self.lines.0.lock().expect("lines").len(), started);
            let got = loop {
                let now = std::time::Instant::now();
                let count = self.lines.0.lock().expect("lines").len();
                if count > seen {
                    (seen, last_progress) = (count, now);
                }
                let deadline = (last_progress + limit).min(started + limit * PROGRESS_CAP);
                if now >= deadline {
                    self.signal(nix::sys::signal::Signal::SIGKILL);
                    panic!(
                        "the process ran {limit:?} past its last line ({:?} in all); stderr:\n{}",
                        now - started,
                        self.stderr()
                    );
                }
                let slice = (deadline - now).min(std::time::Duration::from_millis(500));
                match self.exit.recv_timeout(slice) {
                    Ok(s) => break s,
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                    Err(e) => panic!("the process's waiter is gone: {e}"),
                }
            };
            self.status = Some(got);
        }
        self.status.clone().expect("finished")
    }
}

impl Drop for Watched {
    fn drop(&mut self) {
        if self.status.is_none() && self.exit.try_recv().is_err() {
            self.signal(nix::sys::signal::Signal::SIGKILL);
        }
    }
}

/// A ball 36 mm across: placed near a land's edge, it rolls off (the scene
/// check's settling part refuses it).
pub const BALL_URDF: &str = r#"<?xml version="1.0"?>
<robot name="ball">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.018"/><geometry><sphere radius="0.018"/></geometry></visual>
    <collision><origin xyz="0 0 0.018"/><geometry><sphere radius="0.018"/></geometry></collision>
  </link>
</robot>
"#;

/// River's `--set` flags that make its human a ball ([`BALL_URDF`] at
/// `river/ball.urdf` in the assets) placed past the red land's edge: the
/// land is 0.15 m wide, the ball's centre 5 mm beyond it.
pub const ROLLING_BALL: [&str; 4] = [
    "--set",
    "scene.entities.human.asset=\"river/ball.urdf\"",
    "--set",
    "scene.positions.red_land.slots=[[0.08, 0.035, 0.01], [0.035, -0.035, 0.01], [-0.035, 0.035, 0.01], [-0.035, -0.035, 0.01]]",
];
