//! Planner benchmark: Towers of Hanoi with 10 rings (59,049 states, 177,144
//! transitions), planned with coverage. Prints wall time and peak memory; the
//! figures go to docs/BENCHMARKS.md. Run: `cargo bench -p leap-common --bench plan`
//! (`LEAP_BENCH_RINGS=12` for 531,441 states, `LEAP_BENCH_SEARCH=0` for the
//! covering walk instead of the single-path search).

use leap_fixtures::hanoi;

use std::path::Path;
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_common::smsl;

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Starts the peak (VmHWM) afresh from the current resident size.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn main() {
    let rings: usize = std::env::var("LEAP_BENCH_RINGS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let mut text = hanoi::hanoi_job(rings);
    // `LEAP_BENCH_SEARCH=0` skips the single-path search: the covering walk plans.
    if let Ok(steps) = std::env::var("LEAP_BENCH_SEARCH") {
        text.push_str(&format!("\n[plan]\nsearch_steps = {steps}\n"));
    }
    let before = peak_rss_mib();
    let mut times = Vec::new();
    let mut last = None;
    let mut planning_peak = f64::NAN;
    for _ in 0..5 {
        // One plan alive at a time, and the peak of this one alone.
        drop(last.take());
        reset_peak_rss();
        let started = Instant::now();
        let job = JobFile::parse(Path::new("hanoi10.toml"), &text, &[]).expect("parses");
        let task = job.compile().expect("compiles");
        let machine = smsl::plan(&task).expect("plans");
        times.push(started.elapsed().as_secs_f64());
        planning_peak = peak_rss_mib();
        last = Some(machine);
    }
    let machine = last.expect("ran at least once");
    let started = Instant::now();
    let json = serde_json::to_vec(&machine).expect("serializes");
    let json_secs = started.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    println!(
        "hanoi-{rings}: {} states, {} transitions, coverage {:?} ({} paths, {} steps, {} DFS steps)",
        machine.states.len(),
        machine.transitions.len(),
        machine.coverage.method,
        machine.coverage.paths.len(),
        machine.path_steps(),
        machine.coverage.search_steps,
    );
    println!(
        "plan (parse + compile + enumerate + transitions + coverage): min {:.3} s, median {:.3} s, max {:.3} s over {} runs",
        times[0],
        times[times.len() / 2],
        times[times.len() - 1],
        times.len()
    );
    println!(
        "SMSL JSON: {:.1} MiB in {json_secs:.3} s",
        json.len() as f64 / 1048576.0
    );
    println!(
        "peak RSS while planning: {planning_peak:.1} MiB (before planning: {before:.1} MiB; with the JSON too: {:.1} MiB)",
        peak_rss_mib()
    );
}
