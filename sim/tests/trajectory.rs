//! Trajectories mean what they say: the expert's demos recorded at 10 frames
//! per second, their actions (as a dataset stores them, f32) replayed one
//! frame at a time from the same start, reach the same end state; and
//! recording a demo does not change what the expert achieves.

use leap_sim::classify;
use leap_sim::trajectory::{Action, actions};

mod support;
use support::simulator;

/// 480 Hz physics, 10 frames per second.
const STEPS_PER_FRAME: u64 = 48;

/// An action as a dataset gives it back: its f32 vector widened again.
fn stored(a: &Action) -> Action {
    let v = a.vector();
    Action {
        joints: std::array::from_fn(|j| f64::from(v[j])),
        suction: v[6] > 0.5,
    }
}

/// Over every `stride`-th transition and `seeds` seeds: (recorded demos that
/// succeeded, of those the replays that reached the same state, failures).
fn replay_rate(name: &str, stride: usize, seeds: u64) -> (usize, usize, usize, Vec<String>) {
    let sim = simulator(name);
    let (mut succeeded, mut replayed, mut runs, mut failures) = (0, 0, 0, Vec::new());
    for t in sim.machine.transitions.iter().step_by(stride) {
        for seed in 0..seeds {
            runs += 1;
            let dict = sim
                .spawn(t.from, seed * 7919 + u64::from(t.id.0))
                .expect("spawns");
            let world = sim.world(&dict);
            let (outcome, frames) = sim
                .execute_recorded(t.id, world, STEPS_PER_FRAME, true)
                .expect("runs");
            assert!(frames.len() > 10, "a pick and place is seconds long");
            if !outcome.success {
                failures.push(format!(
                    "t{} seed {seed}: expert: {:?}",
                    t.id, outcome.failure
                ));
                continue;
            }
            succeeded += 1;
            let actions: Vec<Action> = actions(&frames).iter().map(stored).collect();
            let world = sim.replay(&dict, &actions, STEPS_PER_FRAME);
            let seen = classify::observe(&sim.model, &world.poses(&sim.model))
                .map(|o| classify::normalize(&sim.model, &o));
            if seen == Some(classify::normalize(&sim.model, sim.stacks(t.to))) {
                replayed += 1;
            } else {
                failures.push(format!("t{} seed {seed}: replay saw {seen:?}", t.id));
            }
        }
    }
    (succeeded, replayed, runs, failures)
}

#[test]
fn replayed_hanoi_actions_reach_the_recorded_end_state() {
    let (succeeded, replayed, runs, failures) = replay_rate("hanoi", 3, 4);
    eprintln!("hanoi: {succeeded}/{runs} recorded, {replayed} replayed; {failures:?}");
    assert!(succeeded * 100 >= runs * 99, "{failures:?}");
    assert!(replayed * 100 >= succeeded * 99, "{failures:?}");
}

#[test]
fn replayed_river_actions_reach_the_recorded_end_state() {
    let (succeeded, replayed, runs, failures) = replay_rate("river", 4, 3);
    eprintln!("river: {succeeded}/{runs} recorded, {replayed} replayed; {failures:?}");
    assert!(succeeded * 100 >= runs * 99, "{failures:?}");
    assert!(replayed * 100 >= succeeded * 99, "{failures:?}");
}

#[test]
fn frames_fall_on_steps_and_grips_on_frames() {
    let sim = simulator("hanoi");
    let t = &sim.machine.transitions[0];
    let dict = sim.spawn(t.from, 3).expect("spawns");
    let (outcome, frames) = sim
        .execute_recorded(t.id, sim.world(&dict), STEPS_PER_FRAME, true)
        .expect("runs");
    assert!(outcome.success, "{:?}", outcome.failure);
    // The suction turns on once and off once, and the episode ends released.
    let changes = frames
        .windows(2)
        .filter(|w| w[0].suction != w[1].suction)
        .count();
    assert_eq!(changes, 2);
    assert!(!frames.last().expect("frames").suction);
    assert!(!frames[0].suction);
    // The first frame is the start, arm at home.
    assert_eq!(frames[0].joints, sim.model.home_joints());
    // Recording runs the same expert: the scene ends where the unrecorded demo's does.
    let plain = sim.run_transition(t.id, &dict).expect("runs");
    assert_eq!(plain.success, outcome.success);
    assert_eq!(
        classify::observe(&sim.model, &plain.poses),
        classify::observe(&sim.model, &outcome.poses)
    );
}
