//! Whether a scene stays where it was placed: the part of the scene check
//! ([`crate::check`]) that needs physics. The scene is built and left alone
//! for [`SETTLE_S`] (the settling before a demo stops as soon as nothing
//! moves, before a ball on an edge has gathered speed); an entity that
//! drifted from its placed pose meanwhile, or is still moving, does not come
//! to rest where its slot puts it, and every demo from such a scene starts
//! from somewhere else.

use leap_common::ids::StateId;
use leap_scene::check::Problem;
use leap_scene::pose::PoseDict;

use crate::runner::Simulator;
use crate::world::{HZ, World};

/// How long a scene is left alone: long enough for a ball on a land's edge
/// to roll off.
pub const SETTLE_S: f32 = 2.0;

/// Entities of `dict` (a scene of `state`) that, left alone for
/// [`SETTLE_S`], moved farther from their placed pose than half the success
/// tolerance, or have not come to rest.
pub fn unsettled(sim: &Simulator, state: StateId, dict: &PoseDict) -> Vec<Problem> {
    let model = &sim.model;
    let mut world = World::build(model, dict, model.home_joints());
    for _ in 0..(SETTLE_S * HZ) as u32 {
        world.step();
        // Asleep, nothing moves again until something wakes it: the rest of
        // the 2 s would change nothing.
        if world.asleep() {
            break;
        }
    }
    let limit = model.tolerance.position_m / 2.0;
    let moving = !world.at_rest();
    let state_name = &sim.machine.states[state.0 as usize].name;
    let mut out = Vec::new();
    for (p, stack) in sim.stacks(state).iter().enumerate() {
        let position = &model.task.positions[p].named.name;
        for &e in stack {
            let entity = &model.entities[usize::from(e)];
            let Some(placed) = dict.get(&entity.name) else {
                continue;
            };
            let now = world.entity_pose(usize::from(e));
            let drift = (entity.body(&now) - entity.body(&placed.isometry()))
                .xy()
                .norm();
            if drift <= limit {
                continue;
            }
            let still = if moving {
                ", and the scene is still moving"
            } else {
                ""
            };
            out.push(Problem {
                key: format!("scene.entities.{}", model.task.display_name(e)),
                message: format!(
                    "`{}` placed on `{position}` (state {state_name}) moved {drift:.3} m in the {SETTLE_S} s after it was placed, before the arm touched it{still}, more than half the success tolerance ({limit:.3} m): it does not come to rest where it is placed (a round object on a flat surface rolls); give it a flat bottom, or a slot that holds it (a bowl, a rim)",
                    entity.name
                ),
                certain: true,
            });
        }
    }
    if out.is_empty() && moving {
        out.push(Problem {
            key: "scene.entities".into(),
            message: format!(
                "the scene of state {state_name} is still moving after it settled, before the arm touched it: some entity does not come to rest where it is placed"
            ),
            certain: true,
        });
    }
    out
}
