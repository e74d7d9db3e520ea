//! High-poly convex entities: River with its sheep token as a 5,400-face
//! convex puck (an OBJ mesh of 2,700 vertices, the shape of the primitive
//! cylinder it replaces), its hull capped at the default 64 vertices and
//! uncapped, beside primitive River, in one run: CPU per demo (the scene
//! rebuilt from a stored configuration and the transition executed, one
//! core) and expert success, over every transition x `LEAP_BENCH_SEEDS`
//! seeds (default 2). Run: `cargo bench -p leap-sim --bench hull_cap`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_sim::runner::Simulator;

/// A closed puck of `segments` sides, radius and height as River's tokens
/// (0.018 m, 0.02 m), its bottom face's centre at the origin.
fn puck_obj(segments: usize) -> String {
    let (r, h) = (0.018f64, 0.02f64);
    let mut obj = String::new();
    for z in [0.0, h] {
        for k in 0..segments {
            let a = std::f64::consts::TAU * k as f64 / segments as f64;
            obj.push_str(&format!("v {:.6} {:.6} {z:.6}\n", r * a.cos(), r * a.sin()));
        }
    }
    obj.push_str(&format!("v 0 0 0\nv 0 0 {h}\n"));
    let n = segments;
    let (bottom, top) = (2 * n + 1, 2 * n + 2);
    for k in 0..n {
        let (a, b) = (k + 1, (k + 1) % n + 1);
        // Sides, then the caps as fans (1-based indices, counter-clockwise outwards).
        obj.push_str(&format!("f {a} {b} {}\nf {a} {} {}\n", b + n, b + n, a + n));
        obj.push_str(&format!(
            "f {bottom} {b} {a}\nf {top} {} {}\n",
            a + n,
            b + n
        ));
    }
    obj
}

/// A copy of the shipped jobs and assets with the puck beside them.
fn workspace(dir: &Path) -> PathBuf {
    let jobs = leap_fixtures::workspace::copy_of_the_tasks(dir);
    std::fs::write(dir.join("assets/river/puck.obj"), puck_obj(1350)).expect("obj");
    std::fs::write(
        dir.join("assets/river/puck.urdf"),
        r#"<?xml version="1.0"?>
<robot name="puck">
  <link name="base">
    <inertial><mass value="0.05"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><geometry><mesh filename="puck.obj"/></geometry></visual>
    <collision><geometry><mesh filename="puck.obj"/></geometry></collision>
  </link>
</robot>
"#,
    )
    .expect("urdf");
    jobs.join("river.toml")
}

fn main() {
    let seeds: u64 = std::env::var("LEAP_BENCH_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let dir = tempfile::tempdir().expect("a temp folder");
    let river = workspace(dir.path());
    let puck = "scene.entities.sheep.asset=\"river/puck.urdf\"";
    let scenes: [(&str, Vec<&str>); 3] = [
        ("primitive River", vec![]),
        ("puck, hull capped at 64", vec![puck]),
        (
            "puck, hull uncapped",
            vec![
                puck,
                "scene.entities.sheep.collision={ max_hull_vertices = 100000 }",
            ],
        ),
    ];
    println!(
        "{:<26} {:>6} {:>12} {:>10} {:>8}",
        "scene", "demos", "CPU/demo", "vs River", "success"
    );
    let mut baseline = None;
    for (name, sets) in scenes {
        let overrides: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let sim = Simulator::new(&JobFile::load(&river, &overrides).expect("job")).expect("sim");
        let demos: Vec<_> = (0..seeds)
            .flat_map(|seed| {
                sim.machine
                    .transitions
                    .iter()
                    .map(move |t| (t.id, t.from, seed))
            })
            .map(|(t, from, seed)| (t, sim.spawn(from, seed).expect("spawn")))
            .collect();
        // The first world builds the colliders (and its hull): not timed.
        std::hint::black_box(sim.world(&demos[0].1));
        let started = Instant::now();
        let ok = demos
            .iter()
            .filter(|(t, dict)| sim.run_transition(*t, dict).expect("runs").success)
            .count();
        let per_demo = started.elapsed().as_secs_f64() / demos.len() as f64;
        let base = *baseline.get_or_insert(per_demo);
        println!(
            "{:<26} {:>6} {:>9.1} ms {:>9.2}x {:>4}/{:<4}",
            name,
            demos.len(),
            per_demo * 1e3,
            per_demo / base,
            ok,
            demos.len()
        );
    }
}
