//! The service under a simulated cluster: one `coordinator serve` in its own
//! network namespace, `LEAP_LOAD_WORKERS` worker processes (default 200) of
//! `LEAP_LOAD_SLOTS` slots (4) spread over `LEAP_LOAD_HOSTS` other namespaces
//! (4), a quarter of them joining late, and one every half second SIGKILLed
//! or told to leave (SIGTERM) and replaced, while three dry-run builds run
//! (River, Hanoi and Chess with `dataset.mode = "dry-run"`: every job a real
//! build would run, none simulating, so the service and the protocol are what
//! is measured) and five clients poll `status` over sessions of their own.
//!
//! Prints the dispatch rate (jobs over the time from the first submission to
//! the last build's end), status latency (p50, p99, max), the service's peak
//! memory, and checks that nothing is lost (every build done with every job
//! committed) or committed twice (the workers' credited jobs, summed from the
//! store, equal the jobs). Needs root (`ip netns`). Run in release:
//! `cargo bench --bench service_load` (docs/BENCHMARKS.md keeps the figures).

#[path = "../tests/support/hosts.rs"]
#[allow(dead_code)]
mod hosts;
// Shared with the build benchmarks, which use the rest of it.
#[allow(dead_code)]
mod support;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use leap_protocol::codec;
use leap_protocol::control::{Control, ControlReply};
use leap_protocol::keys;
use leap_protocol::rpc;
use leap_protocol::security::Security;
use leap_protocol::session::Role;
use support::{repo, serving};

fn setting(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    // This binary again, inside the service's namespace: the pollers.
    if let Ok(to) = std::env::var("LEAP_LOAD_POLL") {
        return poll(&to);
    }
    let workers = setting("LEAP_LOAD_WORKERS", 200);
    let slots = setting("LEAP_LOAD_SLOTS", 4);
    let host_count = setting("LEAP_LOAD_HOSTS", 4);
    let jobs_per_build = setting("LEAP_LOAD_JOBS", 20_000);
    let pollers_count = setting("LEAP_LOAD_POLLERS", 5);
    let hosts = hosts::Hosts::new(host_count);
    let dir = tempfile::tempdir().expect("temp dir");
    let port = 20_000 + (std::process::id() % 20_000) as u16;
    let (mut service, log) = serving(
        hosts
            .command(0, env!("CARGO_BIN_EXE_coordinator"))
            .args(["serve", "--listen", &format!("tcp/0.0.0.0:{port}")])
            .args(["--insecure", "--workers", "0", "--state"])
            .arg(dir.path().join("state"))
            .arg("--data")
            .arg(dir.path().join("data"))
            .current_dir(repo()),
    );
    let start_worker = |k: usize| -> Child {
        let host = 1 + k % host_count;
        hosts
            .command(host, env!("CARGO_BIN_EXE_worker"))
            .args(["--connect", &format!("tcp/10.231.{host}.1:{port}")])
            .args(["--slots", &slots.to_string(), "--stay"])
            .args(["--name", &format!("load-{k}")])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("worker starts")
    };
    let early = workers - workers / 4;
    let mut running: Vec<Child> = (0..early).map(start_worker).collect();
    let mut next = early;

    // Pollers: this binary in the service's namespace, on its loopback.
    let to = format!("tcp/127.0.0.1:{port}");
    let mut pollers = hosts
        .command(
            0,
            &std::env::current_exe()
                .expect("this bench")
                .to_string_lossy(),
        )
        .env("LEAP_LOAD_POLL", &to)
        .env("LEAP_LOAD_POLLERS", pollers_count.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .expect("pollers start");

    let started = Instant::now();
    let mut ids = Vec::new();
    for (job, transitions) in [
        ("jobs/river.toml", 92),
        ("jobs/hanoi.toml", 78),
        ("jobs/chess.toml", 324),
    ] {
        let seeds = jobs_per_build.div_ceil(transitions);
        let out = hosts
            .command(0, env!("CARGO_BIN_EXE_coordinator"))
            .args(["submit", job, "--to", &to])
            .args(["--set", "dataset.mode=dry-run"])
            .args(["--set", "dataset.transitions_per_shard=1"])
            .args(["--set", &format!("dataset.demos_per_transition={seeds}")])
            .current_dir(repo())
            .output()
            .expect("submit runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        ids.push(String::from_utf8_lossy(&out.stdout).trim().to_string());
    }

    // Churn until every build has ended.
    let mut killed = 0;
    let mut left = 0;
    let mut round = 0u64;
    let status = loop {
        std::thread::sleep(Duration::from_millis(500));
        round += 1;
        if next < workers {
            // The late quarter joins, a few each round.
            for _ in 0..(workers / 40).max(1) {
                if next < workers {
                    running.push(start_worker(next));
                    next += 1;
                }
            }
        } else if !running.is_empty() {
            let victim = (round as usize * 7919) % running.len();
            let mut child = running.swap_remove(victim);
            let signal = if round.is_multiple_of(2) {
                killed += 1;
                nix::sys::signal::Signal::SIGKILL
            } else {
                left += 1;
                nix::sys::signal::Signal::SIGTERM
            };
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), signal);
            std::thread::Builder::new()
                .name("reap".into())
                .spawn(move || {
                    let _ = child.wait();
                })
                .expect("a thread");
            running.push(start_worker(next));
            next += 1;
        }
        let status = service_status(&hosts, &to);
        let ended = ids.iter().all(|id| {
            build_of(&status, id)["state"]
                .as_str()
                .is_some_and(|s| ["done", "failed", "cancelled"].contains(&s))
        });
        if ended {
            break status;
        }
        assert!(
            started.elapsed() < Duration::from_secs(1800),
            "builds still running after 30 minutes: {status}"
        );
    };
    let mut jobs = 0;
    let (mut first, mut last) = (u64::MAX, 0);
    for id in &ids {
        let b = build_of(&status, id);
        assert_eq!(b["state"], "done", "{id} did not end well: {b}");
        assert_eq!(b["jobs_done"], b["jobs"], "{id} lost jobs: {b}");
        jobs += b["jobs"].as_u64().expect("jobs");
        first = first.min(b["submitted_ms"].as_u64().expect("submitted"));
        last = last.max(b["finished_ms"].as_u64().expect("finished"));
    }
    let seconds = (last - first) as f64 / 1000.0;
    let peak = peak_memory_kb(service.id());
    // Workers' rows reach the store once a second.
    std::thread::sleep(Duration::from_secs(2));
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pollers.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let mut latencies: Vec<f64> = Vec::new();
    if let Some(out) = pollers.stdout.take() {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            latencies.extend(l.trim().parse::<f64>().ok());
        }
    }
    let _ = pollers.wait();
    for mut w in running {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(w.id() as i32),
            nix::sys::signal::Signal::SIGKILL,
        );
        let _ = w.wait();
    }
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(service.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let _ = service.wait();
    let credited = credited_jobs(&dir.path().join("state/leap.sqlite"));
    if latencies.is_empty() {
        latencies.push(f64::NAN);
    }
    latencies.sort_by(f64::total_cmp);
    let pct = |p: f64| latencies[((latencies.len() - 1) as f64 * p).round() as usize];
    println!(
        "service load: {workers} worker processes x {slots} slots over {host_count} namespaces \
         ({} joined late, {killed} SIGKILLed, {left} left, each replaced), 3 dry-run builds, \
         {pollers_count} status pollers",
        workers / 4
    );
    println!(
        "dispatch: {jobs} jobs in {seconds:.1} s = {:.0} jobs/s (first submission to last end)",
        jobs as f64 / seconds
    );
    println!(
        "status: {} answers, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        latencies.len(),
        pct(0.5),
        pct(0.99),
        latencies[latencies.len() - 1]
    );
    println!(
        "service peak memory (VmHWM): {:.0} MB",
        peak as f64 / 1024.0
    );
    println!(
        "committed: {jobs} jobs, the workers' credits sum to {credited}: {}",
        if credited == jobs {
            "none lost, none twice"
        } else {
            "MISMATCH"
        }
    );
    assert_eq!(credited, jobs, "a job was lost or committed twice");
    if let Ok(v) = log.lock() {
        // The kinds of warnings, numbers blanked out, most frequent first.
        let mut kinds = std::collections::BTreeMap::<String, usize>::new();
        for l in v
            .iter()
            .filter(|l| l.contains("WARN") || l.contains("ERROR"))
        {
            let kind: String = l
                .chars()
                .map(|c| if c.is_ascii_digit() { '#' } else { c })
                .collect();
            *kinds.entry(kind).or_default() += 1;
        }
        let mut kinds: Vec<(String, usize)> = kinds.into_iter().collect();
        kinds.sort_by_key(|k| std::cmp::Reverse(k.1));
        println!(
            "service log: {} warning or error lines",
            kinds.iter().map(|k| k.1).sum::<usize>()
        );
        for (kind, n) in kinds.iter().take(5) {
            println!("  {n:>6} x {}", kind.chars().take(200).collect::<String>());
        }
    }
}

/// `coordinator status --json` from the service's namespace.
fn service_status(hosts: &hosts::Hosts, to: &str) -> serde_json::Value {
    let out = hosts
        .command(0, env!("CARGO_BIN_EXE_coordinator"))
        .args(["status", "--json", "--to", to])
        .output()
        .expect("status runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("status JSON")
}

fn build_of(status: &serde_json::Value, id: &str) -> serde_json::Value {
    status["builds"]
        .as_array()
        .and_then(|b| b.iter().find(|b| b["id"] == id))
        .cloned()
        .unwrap_or_else(|| panic!("no build {id} in {status}"))
}

fn peak_memory_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

/// Jobs the workers were credited with, summed over every worker that ever
/// joined (the store keeps gone ones too): one credit per accepted commit.
fn credited_jobs(db: &Path) -> u64 {
    let out = Command::new("python3")
        .args([
            "-c",
            "import sqlite3,sys; print(sqlite3.connect(sys.argv[1]).execute('SELECT COALESCE(SUM(jobs_done),0) FROM workers').fetchone()[0])",
        ])
        .arg(db)
        .output()
        .expect("python3 reads the store");
    String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .unwrap_or_else(|_| panic!("{}", String::from_utf8_lossy(&out.stderr)))
}

/// `LEAP_LOAD_POLLERS` clients (5), each its own session, asking `status` as fast as answers
/// come; prints each latency in milliseconds until SIGTERM.
fn poll(to: &str) {
    // SIGTERM waits for `term.wait` below: blocked here, before any thread
    // (ours, tokio's, zenoh's) inherits the mask.
    let mut term = nix::sys::signal::SigSet::empty();
    term.add(nix::sys::signal::Signal::SIGTERM);
    let _ = term.thread_block();
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    for k in 0..setting("LEAP_LOAD_POLLERS", 5) {
        let (to, stop) = (to.to_string(), stop.clone());
        threads.push(
            std::thread::Builder::new()
                .name(format!("poller-{k}"))
                .spawn(move || {
                    let runtime = rpc::runtime().expect("runtime");
                    runtime.block_on(async move {
                        let session = rpc::open_retrying(
                            Role::Worker,
                            &[to],
                            &Security::Plain,
                            Instant::now() + Duration::from_secs(30),
                            Duration::from_millis(200),
                        )
                        .await
                        .expect("a session");
                        let ask = codec::encode(&Control::Status { build: None });
                        while !stop.load(Ordering::Relaxed) {
                            let t = Instant::now();
                            let reply = rpc::ask(
                                &session,
                                keys::CONTROL_READ,
                                ask.clone(),
                                Duration::from_secs(30),
                            )
                            .await;
                            let ok = matches!(
                                reply
                                    .as_ref()
                                    .ok()
                                    .and_then(|r| r.as_ref())
                                    .map(|b| codec::decode::<ControlReply>(b)),
                                Some(Ok(ControlReply::Status(_)))
                            );
                            if ok {
                                println!("{:.3}", t.elapsed().as_secs_f64() * 1e3);
                            } else {
                                tokio::time::sleep(Duration::from_millis(100)).await;
                            }
                        }
                    });
                })
                .expect("a thread"),
        );
    }
    let _ = term.wait();
    stop.store(true, Ordering::Relaxed);
    // Each thread ends after its request in flight.
    for t in threads {
        let _ = t.join();
    }
}
