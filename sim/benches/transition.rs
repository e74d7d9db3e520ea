//! Transition-demo benchmark: rebuild the scene from a stored pose dictionary,
//! render the observation, execute the operation with the expert, verify - one
//! core. Targets: <= 50 ms with the heightmap alone, <= 250 ms with the three
//! RGB-D cameras. Run: `cargo bench -p leap-sim --bench transition`
//! (`LEAP_BENCH_TASKS=river` for one task, `LEAP_BENCH_TRANSITIONS=N` for fewer demos).
//! `setup` is loading the job, its assets and the first world (mesh colliders
//! built, decompositions computed or read from `$LEAP_CACHE_DIR`): run twice
//! with a fresh cache folder to see a cold and a warm cache.

use std::path::Path;
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_sim::render;
use leap_sim::runner::Simulator;

fn main() {
    let limit: usize = std::env::var("LEAP_BENCH_TRANSITIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    println!(
        "{:<12} {:<9} {:>5} {:>10} {:>10} {:>10} {:>10} {:>8} {:>10}",
        "task", "views", "demos", "rebuild", "render", "execute", "total", "success", "setup"
    );
    // LEAP_BENCH_TASKS=river,chess runs a subset.
    let tasks = std::env::var("LEAP_BENCH_TASKS").unwrap_or_else(|_| "hanoi,river,chess".into());
    for name in tasks.split(',') {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../jobs/{name}.toml"));
        let setup_started = Instant::now();
        let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
        let first = sim.spawn(sim.machine.initial_state, 0).expect("spawn");
        std::hint::black_box(sim.world(&first));
        let setup = setup_started.elapsed().as_secs_f64();
        // Stored configurations, as stage 1 of a build leaves them.
        let demos: Vec<_> = sim
            .machine
            .transitions
            .iter()
            .take(limit)
            .enumerate()
            .map(|(i, t)| (t.id, sim.spawn(t.from, i as u64).expect("spawn")))
            .collect();
        for cameras in [false, true] {
            let (mut rebuild, mut render_s, mut execute, mut ok) = (0.0, 0.0, 0.0, 0);
            let started = Instant::now();
            for (t, dict) in &demos {
                let t0 = Instant::now();
                let world = sim.world(dict);
                let t1 = Instant::now();
                let obs =
                    render::observe(&sim.model, &world.poses(&sim.model), &world.joints, cameras);
                std::hint::black_box(&obs);
                let t2 = Instant::now();
                let outcome = sim.execute(*t, world).expect("runs");
                let t3 = Instant::now();
                ok += usize::from(outcome.success);
                rebuild += (t1 - t0).as_secs_f64();
                render_s += (t2 - t1).as_secs_f64();
                execute += (t3 - t2).as_secs_f64();
            }
            let n = demos.len() as f64;
            let ms = |s: f64| format!("{:.1} ms", s / n * 1e3);
            println!(
                "{:<12} {:<9} {:>5} {:>10} {:>10} {:>10} {:>10} {:>5}/{:<2} {:>10}",
                name,
                if cameras { "hm+3 cams" } else { "heightmap" },
                demos.len(),
                ms(rebuild),
                ms(render_s),
                ms(execute),
                ms(started.elapsed().as_secs_f64()),
                ok,
                demos.len(),
                format!("{:.0} ms", setup * 1e3),
            );
        }
    }
}
