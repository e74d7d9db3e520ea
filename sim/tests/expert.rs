//! The scripted expert against the planner: every transition of every shipped task,
//! from 10 random scenes each, lands in the expected next state; a chained run along
//! the coverage paths visits every reachable state.

use std::collections::BTreeSet;
use std::path::Path;

use leap_common::job_file::JobFile;
use leap_sim::classify;
use leap_sim::runner::Simulator;

mod support;
use support::simulator;

const SEEDS: u64 = 10;

/// Runs every transition over every seed on two named threads; returns (successes, runs, failures).
fn success_rate(name: &str) -> (usize, usize, Vec<String>) {
    let sim = simulator(name);
    let transitions = &sim.machine.transitions;
    let results: Vec<(bool, String)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..2)
            .map(|w| {
                let sim = &sim;
                std::thread::Builder::new()
                    .name(format!("expert-{w}"))
                    .spawn_scoped(scope, move || {
                        let mut out = Vec::new();
                        for (i, t) in transitions.iter().enumerate().filter(|(i, _)| i % 2 == w) {
                            for seed in 0..SEEDS {
                                let dict =
                                    sim.spawn(t.from, seed * 7919 + i as u64).expect("spawns");
                                let o = sim.run_transition(t.id, &dict).expect("runs");
                                out.push((
                                    o.success,
                                    format!("t{} seed {seed} ({}): {:?}", t.id, t.goal, o.failure),
                                ));
                            }
                        }
                        out
                    })
                    .expect("thread starts")
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("worker thread"))
            .collect()
    });
    let ok = results.iter().filter(|r| r.0).count();
    let failures = results
        .iter()
        .filter(|r| !r.0)
        .map(|r| r.1.clone())
        .collect();
    (ok, results.len(), failures)
}

fn check_rate(name: &str) {
    let (ok, runs, failures) = success_rate(name);
    let rate = ok as f64 / runs as f64;
    println!(
        "{name}: {ok}/{runs} transitions x seeds landed in the expected state ({:.2}%)",
        100.0 * rate
    );
    for f in failures.iter().take(10) {
        println!("  failed: {f}");
    }
    assert!(rate >= 0.99, "{name}: success rate {rate:.4} below 0.99");
}

#[test]
fn hanoi_every_transition_succeeds() {
    check_rate("hanoi");
}

/// The paper's own scene: Ravens' mesh disks (convex decompositions) on its
/// one-piece stand.
#[test]
fn hanoi_ravens_every_transition_succeeds() {
    check_rate("hanoi-ravens");
}

#[test]
fn river_every_transition_succeeds() {
    check_rate("river");
}

/// River with YCB objects for tokens (jobs/river-ycb.toml): textured scans,
/// given hull sets, a frame off its body, a decomposed mesh.
#[test]
fn river_ycb_every_transition_succeeds() {
    check_rate("river-ycb");
}

/// CLIPort's put-block-in-bowl on Ravens' bowl and block.
#[test]
fn put_block_in_bowl_every_transition_succeeds() {
    check_rate("put-block-in-bowl");
}

/// CLIPort's stack-block-pyramid-seq on Ravens' stand and block.
#[test]
fn stack_block_pyramid_seq_every_transition_succeeds() {
    check_rate("stack-block-pyramid-seq");
}

/// CLIPort's packing-shapes on Ravens' kit shapes and container.
#[test]
fn packing_shapes_every_transition_succeeds() {
    check_rate("packing-shapes");
}

/// CLIPort's assembling-kits-seq on Ravens' kit and kit shapes: each shape
/// turned to its hole's angle.
#[test]
fn assembling_kits_seq_every_transition_succeeds() {
    check_rate("assembling-kits-seq");
}

#[test]
fn tower_every_transition_succeeds() {
    check_rate("tower");
}

#[test]
fn sort_every_transition_succeeds() {
    check_rate("sort");
}

/// Interchangeable pieces: the expert moves whichever cross lies in the
/// tray, and the next state is seen as the multiset it is.
#[test]
fn rows_every_transition_succeeds() {
    check_rate("rows");
}

#[test]
fn blocks_every_transition_succeeds() {
    check_rate("blocks");
}

#[test]
fn chess_every_transition_succeeds() {
    check_rate("chess");
}

/// Walks every coverage path from one random initial scene, carrying the pose
/// dictionary from step to step (stage 1 of the dataset build).
#[test]
fn chained_runs_visit_every_state() {
    // Rows: after a few moves the scene may hold either cross where the
    // planned placement names the other; the move takes the one it finds.
    for name in ["hanoi", "river", "chess", "rows"] {
        let sim = simulator(name);
        let mut visited = BTreeSet::new();
        let initial = sim.spawn(sim.machine.initial_state, 3).expect("spawns");
        for path in &sim.machine.coverage.paths {
            let mut dict = initial.clone();
            visited.insert(path.states[0]);
            for (k, t) in path.transitions.iter().enumerate() {
                let o = sim.run_transition(*t, &dict).expect("runs");
                let expected = path.states[k + 1];
                let seen = o
                    .observed
                    .as_ref()
                    .map(|s| classify::normalize(&sim.model, s));
                assert_eq!(
                    seen,
                    Some(classify::normalize(&sim.model, sim.stacks(expected))),
                    "{name}: transition {t} did not reach state {expected}: {:?}",
                    o.failure
                );
                visited.insert(expected);
                dict = o.poses;
            }
        }
        assert_eq!(visited.len(), sim.machine.coverage.covered_states, "{name}");
        println!("{name}: chained run visited {} states", visited.len());
    }
}

/// Chess's star looks the same every 72 degrees: with `symmetry = 5` the
/// expert turns it at most 36 degrees (to the nearest equivalent of its
/// slot's yaw) and every transition still lands within tolerance.
#[test]
fn a_symmetric_star_is_turned_to_its_nearest_equivalent_yaw() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/chess.toml");
    let text = std::fs::read_to_string(&path).expect("chess").replacen(
        "asset = \"chess/star.urdf\"",
        "asset = \"chess/star.urdf\"\nsymmetry = 5",
        1,
    );
    let sim = Simulator::new(&JobFile::parse(&path, &text, &[]).expect("loads")).expect("builds");
    let (mut runs, mut ok, mut largest) = (0, 0, 0.0f64);
    for t in sim
        .machine
        .transitions
        .iter()
        .filter(|t| sim.machine.operations[t.operation.0 as usize].entity == "star")
    {
        for (seed, turn) in [(0u64, 1.3f64), (1, -2.0), (2, 2.9)] {
            let mut dict = sim
                .spawn(t.from, seed * 104_729 + u64::from(t.id.0))
                .expect("spawns");
            // Spawned at its slot's yaw; turned in place, so that the way
            // back to the slot's yaw is long and an equivalent one is near.
            let p = dict["star"];
            let turned = leap_sim::pose::at_yaw(p.position.into(), p.yaw() + turn);
            dict.insert("star".into(), leap_sim::pose::Pose::from_isometry(&turned));
            let o = sim.run_transition(t.id, &dict).expect("runs");
            runs += 1;
            ok += usize::from(o.success);
            let turn = leap_sim::kinematics::wrap(o.place.yaw() - o.pick.yaw()).abs();
            largest = largest.max(turn.to_degrees());
        }
    }
    assert!(runs > 100, "{runs} runs");
    assert!(ok as f64 >= 0.99 * runs as f64, "{ok}/{runs}");
    assert!(largest <= 36.0 + 1e-6, "turned {largest:.1} degrees");
}

/// River with its lands and tokens from the object library instead of URDF
/// files (mats and cylinders of the same sizes): every transition still lands,
/// and the shipped River's assets are not read for them.
#[test]
fn river_from_the_object_library_succeeds() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
    let mut text = std::fs::read_to_string(&path).expect("river");
    for (land, colour) in [("red_land", "red"), ("green_land", "green")] {
        text = text.replacen(
            &format!("asset = \"river/{land}.urdf\""),
            &format!(
                "object = {{ kind = \"mat\", size_m = [0.15, 0.15, 0.01], colour = \"{colour}\" }}"
            ),
            1,
        );
    }
    for (token, colour) in [
        ("human", "orange"),
        ("sheep", "white"),
        ("wolf", "charcoal"),
        ("grass", "lime"),
    ] {
        text = text.replacen(
            &format!("asset = \"river/{token}.urdf\""),
            &format!("object = {{ kind = \"cylinder\", size_m = [0.036, 0.036, 0.02], colour = \"{colour}\", mass_kg = 0.05 }}"),
            1,
        );
    }
    assert_eq!(text.matches("object = ").count(), 6);
    let job = JobFile::parse(&path, &text, &[]).expect("loads");
    let read = leap_sim::assets::read_assets(&job).expect("assets");
    assert!(
        read.keys()
            .all(|k| !k.contains("land") && !k.contains("human")),
        "library objects read no files: {:?}",
        read.keys().collect::<Vec<_>>()
    );
    let sim = Simulator::new(&job).expect("builds");
    let outcomes = every_transition(&sim, 2);
    let (runs, ok) = (
        outcomes.len(),
        outcomes.iter().filter(|o| o.success).count(),
    );
    assert!(ok as f64 >= 0.99 * runs as f64, "{ok}/{runs}");
}

/// River with every token's frame off its body: the human and the sheep as
/// cylinders 47 mm beside their frame, the wolf and the grass as OBJ bricks
/// whose frame is a bottom corner. Every transition x 10 seeds lands, and
/// the body (not the frame) ends on the slot, as a centred token's does.
#[test]
fn tokens_whose_frame_is_off_their_body_land_as_centred_ones_do() {
    let dir = tempfile::tempdir().expect("temp dir");
    let jobs = leap_fixtures::workspace::copy_of_the_tasks(dir.path());
    let river = jobs.join("../assets/river");
    for token in ["human", "sheep"] {
        let file = river.join(format!("{token}.urdf"));
        let urdf = std::fs::read_to_string(&file).expect("urdf");
        assert_eq!(urdf.matches("xyz=\"0 0 0.01\"").count(), 2, "{token}");
        let moved = urdf.replace("xyz=\"0 0 0.01\"", "xyz=\"0.04 0.025 0.01\"");
        std::fs::write(&file, moved).expect("write");
    }
    // A 30 x 24 x 20 mm brick from its corner (millimetres).
    let obj = leap_fixtures::mesh::box_obj([0.0; 3], [30.0, 24.0, 20.0], 1);
    std::fs::write(river.join("brick.obj"), obj).expect("obj");
    for (token, colour) in [("wolf", "0.2 0.2 0.2 1"), ("grass", "0.3 0.8 0.2 1")] {
        let mesh =
            "<geometry><mesh filename=\"brick.obj\" scale=\"0.001 0.001 0.001\"/></geometry>";
        let urdf = format!(
            "<robot name=\"{token}\">\n  <material name=\"c\"><color rgba=\"{colour}\"/></material>\n  <link name=\"base\">\n    <inertial><mass value=\"0.05\"/><inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0\" iyz=\"0\" izz=\"0\"/></inertial>\n    <visual>{mesh}<material name=\"c\"/></visual>\n    <collision>{mesh}</collision>\n  </link>\n</robot>\n"
        );
        std::fs::write(river.join(format!("{token}.urdf")), urdf).expect("urdf");
    }
    let job = JobFile::load(&jobs.join("river.toml"), &[]).expect("job loads");
    let sim = Simulator::new(&job).expect("simulator builds");
    let centres: Vec<_> = sim.model.entities.iter().map(|e| e.centre).collect();
    for c in &centres {
        assert!(
            c.xy().norm() > 0.015,
            "every body off its frame: {centres:?}"
        );
    }
    let outcomes = every_transition(&sim, SEEDS);
    let (runs, ok) = (
        outcomes.len(),
        outcomes.iter().filter(|o| o.success).count(),
    );
    // Every entity's body over its nearest slot, after every landed move.
    let mut worst = 0.0f64;
    for o in outcomes.iter().filter(|o| o.success) {
        let layout = sim.model.layout_of(&o.poses);
        for e in &sim.model.entities {
            let body = e.body(&o.poses[&e.name].isometry());
            let slots = sim
                .model
                .positions
                .iter()
                .enumerate()
                .flat_map(|(p, pos)| (0..pos.slots.len()).map(move |k| (p, k)));
            let nearest = slots
                .map(|(p, k)| {
                    (sim.model.slot(&layout, p, k).translation.vector - body)
                        .xy()
                        .norm()
                })
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(nearest);
        }
    }
    let rate = ok as f64 / runs as f64;
    println!("off-frame River: {ok}/{runs}, the farthest body from its slot {worst:.4} m");
    assert!(rate >= 0.99, "success rate {rate:.4}");
    assert!(
        worst <= sim.model.tolerance.position_m,
        "a body {worst:.4} m from its slot"
    );
}

/// Every transition of `sim` from `seeds` spawned scenes each, in order.
fn every_transition(sim: &Simulator, seeds: u64) -> Vec<leap_sim::expert::Outcome> {
    let mut out = Vec::new();
    for t in &sim.machine.transitions {
        for seed in 0..seeds {
            let dict = sim
                .spawn(t.from, seed * 7919 + u64::from(t.id.0))
                .expect("spawns");
            out.push(sim.run_transition(t.id, &dict).expect("runs"));
        }
    }
    out
}
