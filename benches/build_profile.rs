//! Where a build's time goes. For each task, without and with the three
//! cameras: every job of the build run in this process on one thread with
//! `leap_sim::profile` on (the split per stage, stage 1's walks apart), then the
//! same build through `coordinator submit --workers 1` (planning, process
//! start-up, Zenoh, journal and metadata included). The whole build's cost per
//! demo is compared with the same jobs run in process (`/in-proc`: what the
//! protocol, planning and bookkeeping add) and with the simulation alone
//! (`/sim`: rebuild, settle, render, execute, classify, what `cargo bench -p
//! leap-sim --bench transition` measures; stage 1's walks and encoding come
//! on top of it). `in-proc` sums the stages' times over both threads of a
//! shard job (simulation, and encoding beside it), so it is CPU time per demo
//! and `submit`, wall time, falls below it where encoding overlaps
//! simulation. Per task, a last line gives the build with cameras against the
//! one without, in wall time and in CPU time; `kB/demo` is the submit's
//! Parquet shards (`data/`) per demo. Run in release: `cargo bench
//! --bench build_profile` (docs/BENCHMARKS.md keeps the figures). `LEAP_BENCH_SEEDS` (default 4) sets
//! the demos per transition, `LEAP_BENCH_TASKS` (default `hanoi,river,chess`)
//! the job files.

// Shared with the distribution benchmark, which uses the rest of it.
#[allow(dead_code)]
mod support;

use std::time::{Duration, Instant};

use leap_common::job_file::JobFile;
use leap_sim::profile::Stage;
use leap_sim::runner::Simulator;

/// Whose CPU time [`cpu`] reads.
enum Who {
    /// This process, every thread.
    Myself,
    /// Child processes waited for (a submit's coordinator and its workers).
    Children,
}

/// User plus system CPU time so far: what a machine whose every core is busy
/// pays, where stage times are wall time on their own thread.
fn cpu(who: Who) -> Duration {
    use nix::sys::resource::{UsageWho, getrusage};
    let usage = getrusage(match who {
        Who::Myself => UsageWho::RUSAGE_SELF,
        Who::Children => UsageWho::RUSAGE_CHILDREN,
    })
    .expect("getrusage");
    let micros = |t: nix::sys::time::TimeVal| {
        Duration::from_secs(t.tv_sec() as u64) + Duration::from_micros(t.tv_usec() as u64)
    };
    micros(usage.user_time()) + micros(usage.system_time())
}

/// Bytes of the files under `dir`, its folders' included.
fn bytes_under(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .expect("output folder")
        .map(|entry| {
            let entry = entry.expect("folder entry");
            let meta = entry.metadata().expect("metadata");
            if meta.is_dir() {
                bytes_under(&entry.path())
            } else {
                meta.len()
            }
        })
        .sum()
}

fn main() {
    let seeds: u32 = std::env::var("LEAP_BENCH_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(4);
    println!("ms per demo, one core; {seeds} demos per transition");
    print!("{:<6} {:<5} {:>5} {:>7}", "task", "cams", "demos", "stage1");
    for s in Stage::ALL {
        print!(" {:>8}", s.name());
    }
    println!(
        " {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>8}",
        "sim", "in-proc", "proc-cpu", "submit", "sub-cpu", "/in-proc", "/sim", "kB/demo"
    );
    let tasks = std::env::var("LEAP_BENCH_TASKS").unwrap_or_else(|_| "hanoi,river,chess".into());
    for task in tasks.split(',') {
        // (wall, CPU) per demo without and with cameras.
        let mut costs = Vec::new();
        for cameras in [false, true] {
            let sets = vec![
                format!("dataset.demos_per_transition={seeds}"),
                format!("dataset.cameras={cameras}"),
            ];
            let job = JobFile::load(&support::repo().join(format!("jobs/{task}.toml")), &sets)
                .expect("job file");
            let identity = leap_sim::assets::identity(&job).expect("identity");
            let sim = Simulator::new(&job).expect("simulator");
            let jobs = leap_coordinator::pipeline::expand::expand(
                &identity.jobs,
                &sim.machine,
                &job.spec.dataset,
            );
            let demos = (sim.machine.transitions.len() as u32 * seeds) as f64;
            let dir = tempfile::tempdir().expect("temp dir");
            let outputs = support::Outputs::default();
            let walks = support::stage(&jobs, true);
            let shards = support::stage(&jobs, false);
            let cpu_before = cpu(Who::Myself);
            let stage1: Duration =
                support::run_stage(&sim, &job, &walks, 1, dir.path(), &outputs, true)
                    .iter()
                    .sum();
            let split = support::run_stage(&sim, &job, &shards, 1, dir.path(), &outputs, true);
            let process_cpu = cpu(Who::Myself) - cpu_before;
            let ms = |d: Duration| d.as_secs_f64() * 1e3 / demos;
            let simulation: Duration = [
                Stage::Rebuild,
                Stage::Settle,
                Stage::Render,
                Stage::Execute,
                Stage::Classify,
            ]
            .iter()
            .map(|&s| split[s as usize])
            .sum();
            let out = tempfile::tempdir().expect("temp dir");
            let started = Instant::now();
            let children_before = cpu(Who::Children);
            support::submit(
                &format!("jobs/{task}.toml"),
                1,
                &sets,
                &out.path().join(task),
            );
            let whole = started.elapsed();
            let submit_cpu = cpu(Who::Children) - children_before;
            let shard_bytes = bytes_under(&out.path().join(task).join("data"));
            print!(
                "{task:<6} {:<5} {demos:>5} {:>7.2}",
                if cameras { "3" } else { "none" },
                ms(stage1)
            );
            for d in split {
                print!(" {:>8.2}", ms(d));
            }
            let in_process = stage1 + split.iter().sum::<Duration>();
            println!(
                " {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}x {:>8.2}x {:>8.1}",
                ms(simulation),
                ms(in_process),
                ms(process_cpu),
                ms(whole),
                ms(submit_cpu),
                whole.as_secs_f64() / in_process.as_secs_f64(),
                whole.as_secs_f64() / simulation.as_secs_f64(),
                shard_bytes as f64 / demos / 1e3
            );
            costs.push([whole, in_process, process_cpu, submit_cpu].map(|d| d.as_secs_f64()));
        }
        let ratio = |i: usize| costs[1][i] / costs[0][i];
        println!(
            "{task}: with cameras / without: submit {:.2}x (wall), {:.2}x (CPU of its processes); \
             in-proc {:.2}x (stage times), {:.2}x (CPU of the process)",
            ratio(0),
            ratio(3),
            ratio(1),
            ratio(2)
        );
    }
}
