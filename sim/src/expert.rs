//! The scripted expert: the Ravens pick-and-place primitive with a UR5 and suction.
//!
//! The arm follows joint position targets from the analytic IK (at most
//! [`MAX_JOINT_STEP_RAD`] per physics step) and drives a kinematic suction tip;
//! suction is a fixed joint created when the tip touches the entity and removed
//! on release. Every phase has a step budget; nothing waits on wall-clock time.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use leap_scene::classify;
use leap_scene::kinematics::{self, base_from_tip, tip_pose, world_tip};
use leap_scene::model::SceneModel;
use leap_scene::pose::{Pose, PoseDict, at_yaw};

use crate::profile::{self, Stage};
use crate::trajectory::align;
use crate::world::World;

/// Joint position control: the most a joint moves in one step.
pub const MAX_JOINT_STEP_RAD: f64 = 0.04;
/// Approach height above pick and place poses (Ravens: 0.32 m).
pub const APPROACH_M: f64 = 0.32;
/// Tip speed in free space, metres per step.
pub const FREE_SPEED_M: f64 = crate::world::MAX_TIP_STEP_M;
/// Tip speed when close to contact, metres per step (Ravens descends 1 mm at a time).
pub const CONTACT_SPEED_M: f64 = 0.001;
/// Height above the expected contact where the slow descent begins.
pub const SLOW_ZONE_M: f64 = 0.02;
/// Steps the arm holds still before correcting a carried entity's position.
pub const HOLD_STEPS: u64 = 12;
/// Step budget of one pick-and-place.
pub const STEP_BUDGET: u64 = 6000;

/// What one execution did.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Outcome {
    /// The classifier saw the expected next state and the entity is within tolerance.
    pub success: bool,
    /// Why not, when not.
    pub failure: Option<String>,
    /// Suction-tip pose where it gripped (world; the planned pick if it never did).
    pub pick: Pose,
    /// Suction-tip pose where it released (world; the planned place if it never did).
    pub place: Pose,
    /// Where the moved entity was meant to land.
    pub target: Pose,
    /// Per position, the entities the classifier saw, bottom to top (`None`: an
    /// entity is at no position).
    pub observed: Option<Vec<Vec<u8>>>,
    /// Physics steps.
    pub sim_steps: u64,
    /// The resulting pose dictionary.
    pub poses: PoseDict,
}

/// Why a landing fails, first reason first: the classifier not seeing the
/// expected state, the entity out of position tolerance (`distance`, metres),
/// or turned past the yaw tolerance (`dyaw`, degrees; `None`: not checked).
/// The expert and the policy primitive judge a landing alike.
pub(crate) fn landing_failure(
    model: &SceneModel,
    state_ok: bool,
    distance: f64,
    dyaw: Option<f64>,
) -> Option<String> {
    if !state_ok {
        Some("the classifier does not see the expected next state".to_string())
    } else if distance > model.tolerance.position_m {
        Some(format!("the entity landed {distance:.4} m from its target"))
    } else {
        dyaw.filter(|d| *d > model.tolerance.yaw_deg)
            .map(|d| format!("the entity landed turned {d:.1} degrees from its target"))
    }
}

/// The arm's progress through one motion.
pub(crate) enum Motion {
    Done,
    Contact,
    Stuck(&'static str),
}

/// Executes "move entity `entity` onto position `to`" in `world`. With `expected`
/// (the next state's stacks) success also needs the classifier to see that state;
/// without it (random-placement scenes, where other entities lie anywhere) only the
/// moved entity's landing is checked.
pub fn execute(
    model: &SceneModel,
    world: &mut World,
    entity: usize,
    to: usize,
    expected: Option<&[Vec<u8>]>,
) -> Outcome {
    let start = world.steps;
    let e = &model.entities[entity];
    let entity_pose = world.entity_pose(entity);
    let entity_yaw = Pose::from_isometry(&entity_pose).yaw();

    // Target: the slot of `to`, at the height of what lies below in the next state.
    let below = height_below(model, expected, to, entity);
    let slot_index = if model.positions[to].stacked {
        0
    } else {
        free_slot(model, world, to, entity)
    };
    let slot = model.slot(&world.layout, to, slot_index);
    let slot_yaw = Pose::from_isometry(&slot).yaw();
    let target_yaw = e.symmetry.target_yaw(slot_yaw, entity_yaw);
    // The body's centre lands on the slot, its lowest point on what is below.
    let target = e.frame_at(at_yaw(
        slot.translation.vector + Vector3::new(0.0, 0.0, below - e.bottom_m),
        target_yaw,
    ));

    // Suction poses: the grasp point on top, tool turned with the entity.
    let grasp_world = entity_pose * nalgebra::Point3::from(e.grasp);
    let pick = tip_pose(grasp_world.coords, entity_yaw);
    let place_point = target * nalgebra::Point3::from(e.grasp);
    let place = tip_pose(place_point.coords, target_yaw);

    let fail = |world: &mut World, why: String, pick: &Isometry3<f64>, place: &Isometry3<f64>| {
        // A recorded demo releases on a frame and ends on one.
        align(world);
        release(world);
        if world.recorder.is_some() {
            hold(world, 1);
            align(world);
        }
        Outcome {
            success: false,
            failure: Some(why),
            pick: Pose::from_isometry(pick),
            place: Pose::from_isometry(place),
            target: Pose::from_isometry(&target),
            observed: classify::observe(model, &world.poses(model)),
            sim_steps: world.steps - start,
            poses: world.poses(model),
        }
    };

    let above = |p: &Isometry3<f64>| Isometry3::translation(0.0, 0.0, APPROACH_M) * p;
    // 1. Above the pick, 2. down until the tip touches the entity.
    if let Motion::Stuck(why) = segment(world, &above(&pick), FREE_SPEED_M, Contact::None, start) {
        return fail(world, format!("approaching the pick: {why}"), &pick, &place);
    }
    let touch = descend(
        world,
        &pick,
        Contact::Entity(world.entity_colliders[entity]),
        start,
    );
    if !matches!(touch, Motion::Contact) {
        return fail(
            world,
            "the suction cup never touched the entity".into(),
            &pick,
            &place,
        );
    }
    attach(world, entity);
    // A recorded demo's next frame shows the grip where it happened.
    align(world);
    // The recorded action is where the suction actually gripped and released.
    let pick = current_tip(world);
    // Place so the entity, as actually held, lands on the target (the oracle keeps yaw only).
    let place = {
        let tip_from_entity = current_tip(world).inverse() * world.entity_pose(entity);
        let tip = target * tip_from_entity.inverse();
        tip_pose(tip.translation.vector, Pose::from_isometry(&tip).yaw())
    };
    // 3. Lift, 4. above the place.
    let lift = above(&current_tip(world));
    for (goal, what) in [(lift, "lifting"), (above(&place), "carrying")] {
        if let Motion::Stuck(why) = segment(world, &goal, FREE_SPEED_M, Contact::None, start) {
            return fail(world, format!("{what}: {why}"), &pick, &place);
        }
    }
    // 5. Over whatever the destination holds up (a rod's top), down it at the
    // free speed to just above the expected landing (an earlier touch ends it),
    // then let the carried entity stop swinging and correct the remaining x/y
    // error twice; then descend slowly until the entity touches something.
    // Contact is only expected near the landing, so only there is it slow.
    let fixed_top = model.fixed[model.positions[to].fixed].surface.top
        + world.layout[model.positions[to].fixed].translation.z;
    let clearance = (fixed_top - target.translation.z).max(0.0) + SLOW_ZONE_M;
    let mut goal = place;
    let hover = Isometry3::translation(0.0, 0.0, clearance) * goal;
    if let Motion::Stuck(why) = segment(world, &hover, FREE_SPEED_M, Contact::None, start) {
        return fail(world, format!("placing: {why}"), &pick, &place);
    }
    hold(world, HOLD_STEPS);
    let near = |goal: &Isometry3<f64>| Isometry3::translation(0.0, 0.0, SLOW_ZONE_M) * goal;
    if let Motion::Stuck(why) = segment(world, &near(&goal), FREE_SPEED_M, Contact::Carried, start)
    {
        return fail(world, format!("placing: {why}"), &pick, &place);
    }
    for _ in 0..2 {
        hold(world, HOLD_STEPS);
        let error = e.body(&target) - e.body(&world.entity_pose(entity));
        goal = Isometry3::translation(error.x, error.y, 0.0) * goal;
        if let Motion::Stuck(why) = segment(
            world,
            &near(&goal),
            CONTACT_SPEED_M,
            Contact::Carried,
            start,
        ) {
            return fail(world, format!("placing: {why}"), &pick, &place);
        }
    }
    let landing = descend_carrying(world, &goal, start);
    if let Motion::Stuck(why) = landing {
        return fail(world, format!("placing: {why}"), &pick, &place);
    }
    // 6. Release and lift away; 7. let everything settle.
    align(world);
    let place = current_tip(world);
    release(world);
    world.sleep_once_resting();
    let retreat = above(&current_tip(world));
    if let Motion::Stuck(why) = segment(world, &retreat, FREE_SPEED_M, Contact::None, start) {
        return fail(world, format!("retreating: {why}"), &pick, &place);
    }
    world.settle(5, 600);
    align(world);

    let poses = world.poses(model);
    let observed = profile::time(Stage::Classify, || classify::observe(model, &poses));
    let final_pose = world.entity_pose(entity);
    let dx = (e.body(&final_pose) - e.body(&target)).xy().norm();
    let dyaw = e
        .symmetry
        .yaw_error_deg(Pose::from_isometry(&final_pose).yaw(), target_yaw);
    let state_ok = match expected {
        Some(x) => {
            observed.as_ref().map(|o| classify::normalize(model, o))
                == Some(classify::normalize(model, x))
        }
        None => classify::position_of(model, &poses, entity) == Some(to),
    };
    let failure = landing_failure(model, state_ok, dx, dyaw);
    Outcome {
        success: failure.is_none(),
        failure,
        pick: Pose::from_isometry(&pick),
        place: Pose::from_isometry(&place),
        target: Pose::from_isometry(&target),
        observed,
        sim_steps: world.steps - start,
        poses,
    }
}

/// The first slot of a set position with no entity on it.
/// How high the pieces under `entity` stand at `to` in the next state
/// `expected` (none known: nothing below).
pub(crate) fn height_below(
    model: &SceneModel,
    expected: Option<&[Vec<u8>]>,
    to: usize,
    entity: usize,
) -> f64 {
    expected
        .map_or(&[][..], |x| x[to].as_slice())
        .iter()
        .take_while(|&&x| usize::from(x) != entity)
        .map(|&x| model.entities[usize::from(x)].height_m)
        .sum()
}

pub(crate) fn free_slot(model: &SceneModel, world: &World, p: usize, moving: usize) -> usize {
    let slots = model.positions[p].slots.len();
    (0..slots)
        .find(|&k| {
            let s = model.slot(&world.layout, p, k).translation.vector;
            (0..model.entities.len()).filter(|&i| i != moving).all(|i| {
                let at = model.entities[i].body(&world.entity_pose(i));
                (at - s).xy().norm() > 0.02
            })
        })
        .unwrap_or(0)
}

/// Angle between two orientations, whichever sign their quaternions carry.
fn rotation_distance(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    2.0 * a.coords.dot(&b.coords).abs().min(1.0).acos()
}

pub(crate) fn current_tip(world: &World) -> Isometry3<f64> {
    world_tip(&world.joints)
}

/// One straight-line motion of the expert ([`move_tip`]); in a recorded world
/// it starts on a frame, so that every frame interval holds the end of at most
/// one motion, and the frames' joints joined linearly retrace the path.
pub(crate) fn segment(
    world: &mut World,
    goal: &Isometry3<f64>,
    speed: f64,
    contact: Contact,
    start: u64,
) -> Motion {
    align(world);
    move_tip(world, goal, speed, contact, start)
}

/// Moves the tip in a straight line to `goal` at `speed` metres per step.
pub(crate) fn move_tip(
    world: &mut World,
    goal: &Isometry3<f64>,
    speed: f64,
    contact: Contact,
    start: u64,
) -> Motion {
    let mut commanded = current_tip(world);
    loop {
        if world.steps - start > STEP_BUDGET {
            return Motion::Stuck("step budget exhausted");
        }
        let delta = goal.translation.vector - commanded.translation.vector;
        let angle = rotation_distance(&commanded.rotation, &goal.rotation);
        let done = delta.norm() < 1e-6 && angle < 1e-6;
        if !done {
            // Position and yaw arrive together; neither exceeds its per-step speed.
            let by_position = if delta.norm() > 1e-12 {
                speed / delta.norm()
            } else {
                f64::INFINITY
            };
            let by_rotation = if angle > 1e-12 {
                0.02 / angle
            } else {
                f64::INFINITY
            };
            let t = by_position.min(by_rotation).min(1.0);
            commanded = if t >= 1.0 {
                *goal
            } else {
                Isometry3::from_parts(
                    Translation3::from(commanded.translation.vector + delta * t),
                    commanded.rotation.slerp(&goal.rotation, t),
                )
            };
        }
        let Some(q) = kinematics::inverse_nearest(&base_from_tip(&commanded), &world.joints) else {
            return Motion::Stuck("the pose is out of the arm's reach");
        };

        // Joint position control toward the IK solution.
        loop {
            let mut reached = true;
            for (j, target) in world.joints.iter_mut().zip(q) {
                let d = (target - *j).clamp(-MAX_JOINT_STEP_RAD, MAX_JOINT_STEP_RAD);
                *j += d;
                reached &= (target - *j).abs() < 1e-9;
            }
            let tip = current_tip(world);
            world.set_tip_target(&tip);
            world.step();
            if contact.made(world) {
                return Motion::Contact;
            }
            if reached {
                break;
            }
            if world.steps - start > STEP_BUDGET {
                return Motion::Stuck("step budget exhausted");
            }
        }
        if done {
            return Motion::Done;
        }
    }
}

/// Descends onto `goal`: fast to just above it, then slowly until the tip touches
/// `contact`; continues at most 2 cm past the goal.
pub(crate) fn descend(
    world: &mut World,
    goal: &Isometry3<f64>,
    contact: Contact,
    start: u64,
) -> Motion {
    let near = Isometry3::translation(0.0, 0.0, SLOW_ZONE_M) * goal;
    if let Motion::Stuck(why) = segment(world, &near, FREE_SPEED_M, contact, start) {
        return Motion::Stuck(why);
    }
    if contact.made(world) {
        return Motion::Contact;
    }
    let past = Isometry3::translation(0.0, 0.0, -0.02) * goal;
    segment(world, &past, CONTACT_SPEED_M, contact, start)
}

/// What ends a motion early: the tip touching one entity, or any, or what
/// the tip carries touching something.
#[derive(Clone, Copy)]
pub(crate) enum Contact {
    None,
    Entity(ColliderHandle),
    AnyEntity,
    Carried,
}

impl Contact {
    pub(crate) fn made(self, world: &World) -> bool {
        match self {
            Contact::None => false,
            Contact::Entity(c) => touching(world, c),
            Contact::AnyEntity => touched_entity(world).is_some(),
            Contact::Carried => carried(world).is_some_and(|h| carried_touches(world, h)),
        }
    }
}

/// The entity the suction tip touches, if any (the lowest index on a tie).
pub(crate) fn touched_entity(world: &World) -> Option<usize> {
    world
        .entity_colliders
        .iter()
        .position(|&c| touching(world, c))
}

/// Descends slowly from where the tip is until the carried entity presses on
/// something, at most 2 cm past `goal`.
pub(crate) fn descend_carrying(world: &mut World, goal: &Isometry3<f64>, start: u64) -> Motion {
    // One motion, however many small steps it takes.
    align(world);
    let past = Isometry3::translation(0.0, 0.0, -0.02) * goal;
    let mut commanded = current_tip(world);
    while commanded.translation.z > past.translation.z {
        if world.steps - start > STEP_BUDGET {
            return Motion::Stuck("step budget exhausted");
        }
        if Contact::Carried.made(world) {
            return Motion::Contact;
        }
        commanded = Isometry3::translation(0.0, 0.0, -CONTACT_SPEED_M) * commanded;
        commanded.translation.x = goal.translation.x;
        commanded.translation.y = goal.translation.y;
        if let Motion::Stuck(why) =
            move_tip(world, &commanded, CONTACT_SPEED_M, Contact::None, start)
        {
            return Motion::Stuck(why);
        }
    }
    Motion::Done
}

/// Keeps the arm still for `steps` physics steps.
pub(crate) fn hold(world: &mut World, steps: u64) {
    let tip = current_tip(world);
    for _ in 0..steps {
        world.set_tip_target(&tip);
        world.step();
    }
}

/// Contact closer than this counts as touching. Rapier also reports speculative
/// contacts up to [`crate::world::PREDICTION_M`] away, which must not end a descent.
const TOUCH_M: f32 = 0.0005;

/// Whether two colliders touch, in a world of `scale` physics units per metre.
fn pair_touches(pair: &ContactPair, scale: f32) -> bool {
    pair.manifolds()
        .iter()
        .any(|m| m.points.iter().any(|c| c.dist <= TOUCH_M * scale))
}

fn touching(world: &World, collider: ColliderHandle) -> bool {
    world
        .physics
        .narrow_phase
        .contact_pair(world.tip_collider, collider)
        .is_some_and(|p| pair_touches(p, world.scale))
}

fn carried(world: &World) -> Option<ColliderHandle> {
    world.held.map(|(e, _)| world.entity_colliders[e])
}

fn carried_touches(world: &World, held: ColliderHandle) -> bool {
    world
        .physics
        .narrow_phase
        .contact_pairs_with(held)
        .any(|p| {
            let other = if p.collider1 == held {
                p.collider2
            } else {
                p.collider1
            };
            other != world.tip_collider && pair_touches(p, world.scale)
        })
}

/// Suction on: a fixed joint freezing the entity's pose relative to the tip.
pub(crate) fn attach(world: &mut World, entity: usize) {
    let body = world.entity_bodies[entity];
    let tip = *world.physics.bodies[world.tip].position();
    let obj = *world.physics.bodies[body].position();
    let joint = FixedJointBuilder::new()
        .local_frame1(rapier3d::math::Pose::IDENTITY)
        .local_frame2(obj.inverse() * tip)
        .contacts_enabled(false);
    world.physics.bodies[body].wake_up(true);
    let handle = world.physics.insert_impulse_joint(world.tip, body, joint);
    world.held = Some((entity, handle));
}

/// Suction off.
pub(crate) fn release(world: &mut World) {
    if let Some((_, handle)) = world.held.take() {
        world.physics.remove_impulse_joint(handle);
    }
}
