//! Pieces of one kind are interchangeable in an evaluation: a policy that
//! picks the other cross for "put a cross on the centre square" has done the
//! move, while picking the wrong one of two distinct blocks is still a failure.

use leap_sim::primitive;
use leap_sim::runner::Simulator;

mod support;
use support::simulator;

fn entity(sim: &Simulator, name: &str) -> usize {
    sim.model
        .entities
        .iter()
        .position(|e| e.name == name)
        .expect("an entity")
}

/// Scores the policy action that picks `picked` for the transition of the
/// initial state whose operation is `operation`, over a few seeds.
fn score(sim: &Simulator, operation: &str, picked: &str) -> Vec<(bool, Option<String>)> {
    let m = &sim.machine;
    let op = m
        .operations
        .iter()
        .position(|o| o.name == operation)
        .expect("the operation");
    let t = m
        .transitions
        .iter()
        .find(|t| t.from == m.initial_state && t.operation.0 as usize == op)
        .expect("a transition from the initial state");
    let to = m
        .positions
        .iter()
        .position(|p| *p == m.operations[op].to)
        .expect("its destination");
    (0..3)
        .map(|seed| {
            let dict = sim.spawn(t.from, seed).expect("spawns");
            let world = sim.world(&dict);
            let action =
                primitive::expert_action(&sim.model, &world, entity(sim, picked), to, None);
            let o = sim.execute_action(t.id, world, &action).expect("runs");
            (o.success, o.failure)
        })
        .collect()
}

#[test]
fn either_piece_of_a_kind_does_the_move() {
    let sim = simulator("rows");
    let t = sim
        .machine
        .transitions
        .iter()
        .find(|t| t.from == sim.machine.initial_state)
        .expect("a first move");
    // The planner moves the first cross; the policy picks the second.
    assert_eq!(t.moves.as_deref(), Some("cross_1"));
    for (success, failure) in score(&sim, "place_cross_on_b2", "cross_2") {
        assert!(success, "the other cross failed: {failure:?}");
    }
    for (success, failure) in score(&sim, "place_cross_on_b2", "cross_1") {
        assert!(success, "the planned cross failed: {failure:?}");
    }
}

#[test]
fn distinct_entities_are_still_told_apart() {
    let sim = simulator("sort");
    for (success, failure) in score(&sim, "move_red_block_from_tray_to_red_bowl", "green_block") {
        assert!(!success);
        assert_eq!(
            failure.as_deref(),
            Some("it picked `green_block`, not `red_block`")
        );
    }
}
