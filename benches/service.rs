//! What an unchanged nightly rebuild costs against the first build, on a
//! long-lived `coordinator serve` (jobs/river.toml, 10 seeds, 2 local workers):
//! the first version runs every job; the second, from the same job file,
//! links every shard from the first and runs none. Times are the service's
//! own (submitted to finished). Run in release:
//! `cargo bench --bench service` (docs/BENCHMARKS.md keeps the figures).

use std::process::Command;

// Shared with the build benchmarks, which use the rest of it.
#[allow(dead_code)]
mod support;

use support::{repo, serving};

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a port")
        .port();
    let to = format!("tcp/127.0.0.1:{port}");
    let (mut service, _log) = serving(
        Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["serve", "--listen", &to, "--workers", "2", "--state"])
            .arg(dir.path().join("state"))
            .arg("--data")
            .arg(dir.path().join("data"))
            .current_dir(repo()),
    );
    let build = |label: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["submit", "jobs/river.toml", "--to", &to, "--wait", "--json"])
            .current_dir(repo())
            .output()
            .expect("submit runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let b: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
        let ms = b["finished_ms"].as_u64().expect("finished")
            - b["submitted_ms"].as_u64().expect("submitted");
        println!(
            "{label}: {} in {:.2} s: {} of {} jobs run, {} reused",
            b["id"].as_str().unwrap_or("?"),
            ms as f64 / 1e3,
            b["jobs_run"],
            b["jobs"],
            b["jobs_reused"]
        );
        ms as f64
    };
    let first = build("first build");
    let second = build("unchanged rebuild");
    println!("rebuild / first: {:.3}", second / first);
    let _ = service.kill();
    let _ = service.wait();
}
