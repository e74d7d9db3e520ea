//! The pick-and-place primitive driven by a policy's action: the expert's motions,
//! speeds and suction, with poses from outside (a policy's pixels turned into
//! table positions). Whatever entity the tip touches first is what it picks;
//! what it holds goes down over the place point until it touches something.
//! Success is scored as for the expert: the classifier sees the expected next
//! state and the operation's entity lies within the task's tolerance of the
//! destination. `trainer eval` scores every policy through here.

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use leap_scene::classify;
use leap_scene::kinematics::{self, tip_pose};
use leap_scene::model::SceneModel;
use leap_scene::pose::{Pose, at_yaw};

use crate::expert::{
    APPROACH_M, Contact, FREE_SPEED_M, Motion, Outcome, SLOW_ZONE_M, attach, current_tip, descend,
    descend_carrying, free_slot, height_below, move_tip, release, touched_entity,
};
use crate::world::World;

/// A pick-and-place: where the suction tip goes down and where it puts down
/// what it holds. Positions are table coordinates in metres; `z` is the surface
/// height there (a policy reads it off the heightmap), from which the descent
/// begins; yaws are the tip's, radians (what it holds turns with it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Pick point `[x, y, z]`.
    pub pick: [f64; 3],
    /// Tip yaw at the pick.
    pub pick_yaw: f64,
    /// Place point `[x, y, z]`.
    pub place: [f64; 3],
    /// Tip yaw at the place.
    pub place_yaw: f64,
}

/// What the scripted expert would do for "move `entity` to `to`": its grasp
/// point and its target, as an action (privileged: it reads the entity's pose).
pub fn expert_action(
    model: &SceneModel,
    world: &World,
    entity: usize,
    to: usize,
    expected: Option<&[Vec<u8>]>,
) -> Action {
    let e = &model.entities[entity];
    let entity_pose = world.entity_pose(entity);
    let entity_yaw = Pose::from_isometry(&entity_pose).yaw();
    let grasp = entity_pose * nalgebra::Point3::from(e.grasp);
    let slot_index = if model.positions[to].stacked {
        0
    } else {
        free_slot(model, world, to, entity)
    };
    let slot = model.slot(&world.layout, to, slot_index);
    let target_yaw = e
        .symmetry
        .target_yaw(Pose::from_isometry(&slot).yaw(), entity_yaw);
    let below = height_below(model, expected, to, entity);
    // The surface seen from above at the place: whatever stands highest there.
    let fixed = model.positions[to].fixed;
    let top = (model.fixed[fixed].surface.top + world.layout[fixed].translation.z)
        .max(slot.translation.z + below);
    // The tip lands where the grasp point will be with the entity on its target.
    let target = e.frame_at(at_yaw(
        slot.translation.vector + Vector3::new(0.0, 0.0, below - e.bottom_m),
        target_yaw,
    ));
    let place = target * nalgebra::Point3::from(e.grasp);
    Action {
        pick: [grasp.x, grasp.y, grasp.z],
        pick_yaw: entity_yaw,
        place: [place.x, place.y, top],
        place_yaw: entity_yaw + kinematics::wrap(target_yaw - entity_yaw),
    }
}

/// Executes `action` in `world` and scores it as the operation "move `entity`
/// to `to`", whose next state is `expected`.
pub fn execute_action(
    model: &SceneModel,
    world: &mut World,
    action: &Action,
    entity: usize,
    to: usize,
    expected: &[Vec<u8>],
) -> Outcome {
    let start = world.steps;
    let at = |p: [f64; 3], yaw: f64| tip_pose(Vector3::new(p[0], p[1], p[2]), yaw);
    let pick = at(action.pick, action.pick_yaw);
    let fail = |world: &mut World, why: String| {
        release(world);
        let poses = world.poses(model);
        Outcome {
            success: false,
            failure: Some(why),
            pick: Pose::from_isometry(&pick),
            place: Pose::from_isometry(&at(action.place, action.place_yaw)),
            target: Pose::from_isometry(&at(action.place, action.place_yaw)),
            observed: classify::observe(model, &poses),
            sim_steps: world.steps - start,
            poses,
        }
    };
    let above = |p: &Isometry3<f64>, h: f64| Isometry3::translation(0.0, 0.0, h) * p;
    // 1. Above the pick, 2. down until the tip touches an entity: suction on.
    if let Motion::Stuck(why) = move_tip(
        world,
        &above(&pick, APPROACH_M),
        FREE_SPEED_M,
        Contact::None,
        start,
    ) {
        return fail(world, format!("approaching the pick: {why}"));
    }
    if !matches!(
        descend(world, &pick, Contact::AnyEntity, start),
        Motion::Contact
    ) {
        return fail(world, "the suction cup touched nothing".into());
    }
    let Some(held) = touched_entity(world) else {
        return fail(world, "the suction cup touched nothing".into());
    };
    attach(world, held);
    let pick = current_tip(world);
    // 3. Lift, 4. above the place, turned to the place yaw.
    // The grasp point's height above the entity's lowest point.
    let grasp_height = model.entities[held].grasp.z - model.entities[held].bottom_m;
    let place_tip = at(
        [action.place[0], action.place[1], grasp_height],
        action.place_yaw,
    );
    let hover_height = action.place[2] + model.entities[held].height_m + SLOW_ZONE_M;
    for (goal, what) in [
        (above(&pick, APPROACH_M), "lifting"),
        (above(&place_tip, hover_height + APPROACH_M), "carrying"),
        (above(&place_tip, hover_height), "lowering"),
    ] {
        if let Motion::Stuck(why) = move_tip(world, &goal, FREE_SPEED_M, Contact::None, start) {
            return fail(world, format!("{what}: {why}"));
        }
    }
    // 5. Down until what it holds touches something (at most to the table).
    if let Motion::Stuck(why) = descend_carrying(world, &place_tip, start) {
        return fail(world, format!("placing: {why}"));
    }
    let place = current_tip(world);
    release(world);
    if let Motion::Stuck(why) = move_tip(
        world,
        &above(&place, APPROACH_M),
        FREE_SPEED_M,
        Contact::None,
        start,
    ) {
        return fail(world, format!("retreating: {why}"));
    }
    world.settle(5, 600);

    let poses = world.poses(model);
    let observed = classify::observe(model, &poses);
    let state_ok = observed.as_ref().map(|o| classify::normalize(model, o))
        == Some(classify::normalize(model, expected));
    // Any piece of the entity's kind does what the entity would.
    let entity = if model.task.interchangeable(held as u8, entity as u8) {
        held
    } else {
        entity
    };
    let (distance, dyaw, slot) = slot_error(model, world, entity, to);
    let e = &model.entities[entity];
    let failure = if held != entity {
        Some(format!(
            "it picked `{}`, not `{}`",
            model.entities[held].name, e.name
        ))
    } else {
        crate::expert::landing_failure(model, state_ok, distance, dyaw)
    };
    Outcome {
        success: failure.is_none(),
        failure,
        pick: Pose::from_isometry(&pick),
        place: Pose::from_isometry(&place),
        target: Pose::from_isometry(&at_yaw(
            slot.translation.vector,
            Pose::from_isometry(&slot).yaw(),
        )),
        observed,
        sim_steps: world.steps - start,
        poses,
    }
}

/// How far entity `entity` lies from the nearest slot of position `to`: the
/// x/y distance in metres, the yaw error in degrees up to its symmetry
/// (`None`: yaw not checked), and that slot (where it was meant to go).
pub fn slot_error(
    model: &SceneModel,
    world: &World,
    entity: usize,
    to: usize,
) -> (f64, Option<f64>, Isometry3<f64>) {
    let final_pose = world.entity_pose(entity);
    let body = model.entities[entity].body(&final_pose);
    let slots = model.positions[to].slots.len();
    let (distance, slot) = (0..slots)
        .map(|k| {
            let s = model.slot(&world.layout, to, k);
            let d = (body - s.translation.vector).xy().norm();
            (d, s)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f64::INFINITY, Isometry3::identity()));
    let dyaw = model.entities[entity].symmetry.yaw_error_deg(
        Pose::from_isometry(&final_pose).yaw(),
        Pose::from_isometry(&slot).yaw(),
    );
    (distance, dyaw, slot)
}
