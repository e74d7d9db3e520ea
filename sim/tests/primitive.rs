//! The policy primitive against the expert: the expert's own pick and place,
//! replayed as a policy action (no privileged correction while placing, the
//! pick found by touching whatever is there), succeeds wherever the expert does,
//! and an action aimed at nothing fails. This is what makes `trainer eval`'s
//! scores mean something.

use leap_sim::primitive::Action;

mod support;
use support::simulator;

#[test]
fn the_experts_actions_succeed_through_the_primitive() {
    for name in ["hanoi", "river", "chess"] {
        let sim = simulator(name);
        let (mut expert_ok, mut replay_ok, mut both) = (0, 0, 0);
        let mut misses = Vec::new();
        // Every transition once (chess: every third), one seed each.
        let step = if name == "chess" { 3 } else { 1 };
        for t in sim.machine.transitions.iter().step_by(step) {
            let seed = 1000 + u64::from(t.id.0);
            let dict = sim.spawn(t.from, seed).expect("spawns");
            let expert = sim.run_transition(t.id, &dict).expect("runs").success;
            let world = sim.world(&dict);
            let action = sim.expert_action(t.id, &world).expect("an action");
            let o = sim.execute_action(t.id, world, &action).expect("runs");
            expert_ok += usize::from(expert);
            replay_ok += usize::from(o.success);
            both += usize::from(expert && o.success);
            if expert && !o.success {
                misses.push(format!("t{} ({}): {:?}", t.id, t.goal, o.failure));
            }
        }
        eprintln!("{name}: expert {expert_ok}, replayed {replay_ok}");
        assert_eq!(
            both, expert_ok,
            "{name}: the replay failed where the expert succeeded: {misses:?}"
        );
    }
}

#[test]
fn an_action_aimed_at_nothing_fails() {
    let sim = simulator("hanoi");
    let t = &sim.machine.transitions[0];
    let dict = sim.spawn(t.from, 3).expect("spawns");
    let world = sim.world(&dict);
    // A corner of the table, far from every object.
    let nowhere = Action {
        pick: [0.26, -0.49, 0.0],
        pick_yaw: 0.0,
        place: [0.74, 0.49, 0.0],
        place_yaw: 0.0,
    };
    let o = sim.execute_action(t.id, world, &nowhere).expect("runs");
    assert!(!o.success);
    assert_eq!(
        o.failure.as_deref(),
        Some("the suction cup touched nothing")
    );
}
