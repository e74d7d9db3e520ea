//! Helpers of the trainer's end-to-end tests: the real binaries (the trainer,
//! and the coordinator and worker beside it that `cargo test --workspace`
//! builds), datasets built once per test binary.

#![allow(dead_code)] // each test binary uses its own subset

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A binary beside the trainer's.
pub fn bin(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_BIN_EXE_trainer")).with_file_name(name);
    assert!(
        path.exists(),
        "{} is missing: run the workspace's tests (cargo test --workspace) so the coordinator and worker are built",
        path.display()
    );
    path
}

/// `trainer ARGS`.
pub fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("trainer runs")
}

/// The JSON a successful command printed.
pub fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// A Hanoi dataset of `seeds` demos per transition, built once.
pub fn hanoi(seeds: u32) -> &'static Path {
    static BUILT: OnceLock<std::sync::Mutex<Vec<(u32, &'static Path)>>> = OnceLock::new();
    let built = BUILT.get_or_init(Default::default);
    let mut list = built.lock().expect("datasets");
    if let Some((_, p)) = list.iter().find(|(s, _)| *s == seeds) {
        return p;
    }
    let dir: &'static tempfile::TempDir =
        Box::leak(Box::new(tempfile::tempdir().expect("temp dir")));
    let out: &'static Path = Box::leak(dir.path().join("hanoi").into_boxed_path());
    let status = Command::new(bin("coordinator"))
        .args(["submit", "jobs/hanoi.toml", "--out"])
        .arg(out)
        .args(["--set", &format!("dataset.demos_per_transition={seeds}")])
        .current_dir(repo())
        .output()
        .expect("coordinator runs");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    list.push((seeds, out));
    out
}

/// A path as text.
pub fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}
