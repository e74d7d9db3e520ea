//! Closed-loop episodes: the expert's recorded demo, replayed one action a
//! frame, ends the episode a success; the same seed and actions give the
//! same observations bit for bit; a wrong move ends it as a failure.

use std::sync::Arc;

use leap_common::ids::TransitionId;
use leap_sim::episode::{Episode, Goal, Settings, StepError};
use leap_sim::render;
use leap_sim::runner::Simulator;
use leap_sim::trajectory::actions;

mod support;

const STEPS_PER_FRAME: u64 = 48; // 10 frames a second at 480 Hz

fn simulator(name: &str) -> Arc<Simulator> {
    Arc::new(support::simulator(name))
}

fn settings(max_steps: u32) -> Settings {
    Settings {
        cameras: render::ravens_cameras_at(64, 48)[..1].to_vec(),
        steps_per_frame: STEPS_PER_FRAME,
        max_steps,
    }
}

/// The expert's demo of transition `t` from `seed`, as trajectory actions.
fn demo(sim: &Simulator, t: TransitionId, seed: u64) -> Vec<[f32; 7]> {
    let from = sim.machine.transitions[t.0 as usize].from;
    let world = sim.world(&sim.spawn(from, seed).expect("spawns"));
    let (outcome, frames) = sim
        .execute_recorded(t, world, STEPS_PER_FRAME, true)
        .expect("runs");
    assert!(outcome.success, "{:?}", outcome.failure);
    actions(&frames).iter().map(|a| a.vector()).collect()
}

#[test]
fn a_recorded_demo_replayed_reaches_its_next_state() {
    for name in ["river", "rows"] {
        let sim = simulator(name);
        for t in [0u32, 3] {
            let t = TransitionId(t);
            let actions = demo(&sim, t, 5);
            let mut episode =
                Episode::of_transition(sim.clone(), t, 5, settings(1000)).expect("starts");
            assert_eq!(episode.goal(), Goal::Transition(t));
            let mut last = None;
            for a in &actions {
                let step = episode.step(a).expect("steps");
                if step.terminated {
                    last = Some(step);
                    break;
                }
            }
            let last = last.unwrap_or_else(|| panic!("{name} t{t}: never ended"));
            assert!(last.success, "{name} t{t}: {:?}", last.failure);
            assert_eq!(
                episode.seen_state(),
                Some(sim.machine.transitions[t.0 as usize].to)
            );
            assert_eq!(episode.step(&actions[0]), Err(StepError::Ended));
        }
    }
}

#[test]
fn the_same_seed_and_actions_give_the_same_observations() {
    let sim = simulator("river");
    let t = TransitionId(2);
    let actions = demo(&sim, t, 9);
    let run = || {
        let mut e = Episode::of_transition(sim.clone(), t, 9, settings(1000)).expect("starts");
        let mut seen = Vec::new();
        let mut views = Vec::new();
        for a in actions.iter().take(12) {
            e.step(a).expect("steps");
            e.views(&mut views);
            seen.push((e.state(), views[0].1.rgb.clone(), views[0].1.depth.clone()));
        }
        seen
    };
    let (a, b) = (run(), run());
    assert!(a == b, "two runs of one seed and one action list differ");
    // Another seed draws another scene.
    let mut other = Episode::of_transition(sim.clone(), t, 10, settings(1000)).expect("starts");
    let mut views = Vec::new();
    other.step(&actions[0]).expect("steps");
    other.views(&mut views);
    assert_ne!(views[0].1.rgb, a[0].1);
}

#[test]
fn holding_still_is_truncated_and_a_missing_transition_refused() {
    let sim = simulator("river");
    let mut e =
        Episode::of_transition(sim.clone(), TransitionId(0), 1, settings(3)).expect("starts");
    let still = {
        let s = e.state();
        let mut a = [0.0f32; 7];
        a[..6].copy_from_slice(&s[..6]);
        a
    };
    let steps: Vec<_> = (0..3).map(|_| e.step(&still).expect("steps")).collect();
    assert!(!steps[1].truncated && steps[2].truncated && !steps[2].success);
    let n = sim.machine.transitions.len() as u32;
    let err = Episode::of_transition(sim, TransitionId(n), 0, settings(3))
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains(&format!("transition {n} does not exist")),
        "{err}"
    );
}

#[test]
fn a_whole_puzzle_ends_in_its_goal_state() {
    let sim = simulator("rows");
    // The expert's demos chained along the shortest solution, each from the
    // scene the last one left (as the episode's world carries it).
    let mut e = Episode::of_puzzle(sim.clone(), 4, settings(5000)).expect("starts");
    let Goal::Puzzle(target) = e.goal() else {
        panic!("a puzzle")
    };
    assert_eq!(Some(target), sim.machine.goal_state);
    let path = sim.machine.whole_puzzle();
    let mut dict = sim.spawn(sim.machine.initial_state, 4).expect("spawns");
    let mut ended = None;
    for t in &path {
        let world = sim.world(&dict);
        let (outcome, frames) = sim
            .execute_recorded(*t, world, STEPS_PER_FRAME, true)
            .expect("runs");
        assert!(outcome.success);
        dict = outcome.poses;
        for a in actions(&frames) {
            let step = e.step(&a.vector()).expect("steps");
            if step.terminated {
                ended = Some(step);
                break;
            }
        }
    }
    let ended = ended.expect("the puzzle ended");
    assert!(ended.success, "{:?}", ended.failure);
    assert_eq!(e.seen_state(), Some(target));
}
