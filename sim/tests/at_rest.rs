//! Every shipped task's scenes stay where they are placed: left alone for the
//! scene check's 2 s (`leap_sim::settling`), no entity of a sampled spawn of
//! any state drifts or keeps moving. A set's entities stand on their object
//! each in its own slot (they were once dropped from the height of the
//! entities before them, and a tall one tipped over).

use std::path::Path;

mod support;
use support::simulator;

/// States checked per task at most, spread evenly over its machine.
const STATES: usize = 40;
/// Spawns checked per state.
const SEEDS: u64 = 2;

fn unsettled_spawns(name: &str) -> Vec<String> {
    let sim = simulator(name);
    let states = &sim.machine.states;
    let every = states.len().div_ceil(STATES).max(1);
    let mut out = Vec::new();
    for state in states.iter().step_by(every) {
        for seed in 0..SEEDS {
            let dict = sim.spawn(state.id, seed).expect("spawns");
            for p in leap_sim::settling::unsettled(&sim, state.id, &dict) {
                out.push(format!("seed {seed}: {}", p.message));
            }
        }
    }
    out
}

#[test]
fn every_shipped_scene_stays_where_it_is_placed() {
    let jobs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs");
    let mut names: Vec<String> = std::fs::read_dir(&jobs)
        .expect("jobs folder")
        .filter_map(|e| {
            let path = e.ok()?.path();
            let stem = path.file_stem()?.to_string_lossy().into_owned();
            (path.extension()? == "toml").then_some(stem)
        })
        .collect();
    names.sort();
    assert!(names.len() >= 13, "the shipped job files: {names:?}");
    let failures: Vec<String> = names
        .iter()
        .flat_map(|name| {
            unsettled_spawns(name)
                .into_iter()
                .map(move |f| format!("{name}: {f}"))
        })
        .collect();
    assert!(
        failures.is_empty(),
        "{} spawns do not come to rest:\n{}",
        failures.len(),
        failures
            .iter()
            .take(10)
            .cloned()
            .collect::<Vec<_>>()
            .join("\n")
    );
}
