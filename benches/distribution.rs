//! What distribution costs, on the river build (jobs/river.toml, 10 seeds):
//!
//! - the thread executor: every job run in this process on N threads through
//!   `run_job`, outputs written to a folder (what `submit` did before workers
//!   were processes), against
//! - `coordinator submit --workers N`: the same jobs through the protocol on N
//!   worker processes, planning, journal and LeRobot metadata included.
//!
//! Prints wall times, the protocol's overhead per job, and the scaling of the
//! protocol build from 1 to 2 worker processes. Run in release:
//! `cargo bench --bench distribution` (docs/BENCHMARKS.md keeps the figures).

// Shared with the service benchmarks, which use `serving`.
#[allow(dead_code)]
mod support;

use std::time::{Duration, Instant};

use leap_common::job_file::JobFile;
use leap_sim::runner::Simulator;
use support::{repo, submit, thread_build};

const ROUNDS: usize = 3;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn main() {
    let path = repo().join("jobs/river.toml");
    let job = JobFile::load(&path, &[]).expect("river");
    let identity = leap_sim::assets::identity(&job).expect("identity");
    let sim = Simulator::new(&job).expect("simulator");
    let jobs = {
        let smsl = &sim.machine;
        leap_coordinator::pipeline::expand::expand(&identity.jobs, smsl, &job.spec.dataset)
    };
    let demos = 920;
    println!(
        "river: {} jobs, {demos} demos, {ROUNDS} rounds each, medians",
        jobs.len()
    );
    let mut rows = Vec::new();
    for workers in [1usize, 2] {
        let thread = median(
            (0..ROUNDS)
                .map(|_| {
                    let dir = tempfile::tempdir().expect("temp dir");
                    let started = Instant::now();
                    thread_build(&sim, &job, &jobs, workers, dir.path());
                    started.elapsed()
                })
                .collect(),
        );
        let protocol = median(
            (0..ROUNDS)
                .map(|_| {
                    let dir = tempfile::tempdir().expect("temp dir");
                    let started = Instant::now();
                    let s = submit("jobs/river.toml", workers, &[], &dir.path().join("river"));
                    assert_eq!(s["demos"], demos);
                    started.elapsed()
                })
                .collect(),
        );
        rows.push((workers, thread, protocol));
    }
    println!("workers  thread executor  protocol (processes)  overhead per job");
    for (w, t, p) in &rows {
        let per_job = (p.as_secs_f64() - t.as_secs_f64()) / jobs.len() as f64;
        println!(
            "{w:>7}  {:>13.2} s  {:>18.2} s  {:>12.1} ms",
            t.as_secs_f64(),
            p.as_secs_f64(),
            per_job * 1e3
        );
    }
    let (one, two) = (rows[0].2.as_secs_f64(), rows[1].2.as_secs_f64());
    println!(
        "scaling of the protocol build, 1 -> 2 worker processes: {:.2}x, efficiency {:.0}%",
        one / two,
        100.0 * one / (2.0 * two)
    );
}
