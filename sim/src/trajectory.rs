//! Trajectories: what a demo looks like frame by frame, and the action that
//! moves a world from one frame to the next.
//!
//! A [`Recorder`] in a [`World`] keeps a [`Frame`] every `steps_per_frame`
//! physics steps (frame 0 when it is installed). The expert lines its suction
//! changes up with frames in a recorded world ([`align`]): it grips and waits
//! for the next frame, and releases only on one. So the action of frame `k`,
//! the joints and suction of frame `k + 1` ([`actions`]), replays the demo
//! when [`apply_action`] moves the joints linearly to them over one frame's
//! steps and grips on touch: the recorded frames are where the expert's
//! straight-line motions meet, and every grip and release falls on one.

use leap_scene::kinematics::Joints;
use leap_scene::model::SceneModel;
use leap_scene::pose::{Pose, PoseDict};

use crate::expert::{MAX_JOINT_STEP_RAD, attach, current_tip, release, touched_entity};
use crate::world::World;

pub use leap_common::robot::{ACTION_LEN, ACTION_NAMES, STATE_LEN, STATE_NAMES};

/// The robot and the entities at one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Arm joints, radians.
    pub joints: Joints,
    /// Whether suction holds an entity.
    pub suction: bool,
    /// Entity poses, in task order.
    pub entities: Vec<Pose>,
}

impl Frame {
    /// The frame of `world` now.
    pub fn of(world: &World) -> Frame {
        Frame {
            joints: world.joints,
            suction: world.held.is_some(),
            entities: (0..world.entity_bodies.len())
                .map(|i| Pose::from_isometry(&world.entity_pose(i)))
                .collect(),
        }
    }

    /// The pose dictionary this frame shows: the world's fixed objects, its
    /// entities where they were.
    pub fn poses(&self, model: &SceneModel, layout: &PoseDict) -> PoseDict {
        let mut dict = PoseDict::new();
        for f in &model.fixed {
            if let Some(p) = layout.get(&f.name) {
                dict.insert(f.name.clone(), *p);
            }
        }
        for (e, p) in model.entities.iter().zip(&self.entities) {
            dict.insert(e.name.clone(), *p);
        }
        dict
    }
}

/// The robot's state at a frame: joints, suction (0 or 1), and the suction
/// tip's pose in the world (position, then the quaternion `[x, y, z, w]` on
/// the hemisphere of `x >= 0`, where the tool pointing down at yaw 0 is
/// `[1, 0, 0, 0]`, so it turns continuously with the tool's yaw).
pub fn state(frame: &Frame) -> [f32; STATE_LEN] {
    let tip = leap_scene::kinematics::world_tip(&frame.joints);
    let p = tip.translation.vector;
    let q = tip.rotation.coords;
    let sign = if q.x < 0.0 { -1.0 } else { 1.0 };
    let robot = joints_and_suction(&frame.joints, frame.suction);
    let tip = [
        p.x,
        p.y,
        p.z,
        sign * q.x,
        sign * q.y,
        sign * q.z,
        sign * q.w,
    ];
    std::array::from_fn(|i| {
        if i < ACTION_LEN {
            robot[i]
        } else {
            tip[i - ACTION_LEN] as f32
        }
    })
}

// The state is the action's joints and suction, then the tip's seven numbers.
const _: () = assert!(STATE_LEN == ACTION_LEN + 7);

/// Joints then suction (0 or 1): the head of the state and the whole action.
fn joints_and_suction(joints: &Joints, suction: bool) -> [f32; ACTION_LEN] {
    std::array::from_fn(|i| match joints.get(i) {
        Some(&j) => j as f32,
        None => f32::from(u8::from(suction)),
    })
}

/// What moves the robot from one frame to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Action {
    /// Joint positions to reach at the end of the frame, radians.
    pub joints: Joints,
    /// Suction on (grip what the cup touches during the frame, keep holding)
    /// or off (release at the frame's start).
    pub suction: bool,
}

impl Action {
    /// As the dataset's `action` vector: joints, then suction as 0 or 1.
    pub fn vector(&self) -> [f32; ACTION_LEN] {
        joints_and_suction(&self.joints, self.suction)
    }
}

/// The action of every frame: the next frame's joints and suction (the last
/// frame's own, holding still).
pub fn actions(frames: &[Frame]) -> Vec<Action> {
    (0..frames.len())
        .map(|k| {
            let next = &frames[(k + 1).min(frames.len() - 1)];
            Action {
                joints: next.joints,
                suction: next.suction,
            }
        })
        .collect()
}

/// Keeps a frame every `steps_per_frame` physics steps of a world.
#[derive(Clone, Debug)]
pub struct Recorder {
    /// Physics steps between frames.
    pub steps_per_frame: u64,
    /// The world's step count at frame 0.
    pub start: u64,
    /// The frames so far.
    pub frames: Vec<Frame>,
}

impl Recorder {
    /// Starts recording `world` now: frame 0 is its present state.
    pub fn install(world: &mut World, steps_per_frame: u64) {
        world.recorder = Some(Recorder {
            steps_per_frame: steps_per_frame.max(1),
            start: world.steps,
            frames: vec![Frame::of(world)],
        });
    }

    /// Whether the world's step count falls on a frame.
    pub fn on_frame(&self, steps: u64) -> bool {
        (steps - self.start).is_multiple_of(self.steps_per_frame)
    }
}

impl World {
    /// Called after every step: keeps a frame when one is due.
    pub(crate) fn record(&mut self) {
        if self
            .recorder
            .as_ref()
            .is_some_and(|r| r.on_frame(self.steps))
        {
            let frame = Frame::of(self);
            if let Some(r) = &mut self.recorder {
                r.frames.push(frame);
            }
        }
    }

    /// Stops recording and returns the frames (none if nothing recorded).
    pub fn take_frames(&mut self) -> Vec<Frame> {
        self.recorder.take().map(|r| r.frames).unwrap_or_default()
    }
}

/// In a recorded world, holds the arm still until the next frame, so that
/// what follows (a release, the episode's end) starts on one; elsewhere does
/// nothing, so unrecorded demos step as they always did.
pub fn align(world: &mut World) {
    let Some(due) = world.recorder.as_ref().map(|r| {
        let into = (world.steps - r.start) % r.steps_per_frame;
        if into == 0 {
            0
        } else {
            r.steps_per_frame - into
        }
    }) else {
        return;
    };
    crate::expert::hold(world, due);
}

/// Moves `world` through one frame of `steps` physics steps under `action`:
/// suction off releases at once; the joints go linearly to the action's; with
/// suction on, the cup grips the entity it touches. No joint moves more than
/// the expert's [`MAX_JOINT_STEP_RAD`] in a step (the speed the world's
/// contacts are sized for): a target farther than a frame's worth is reached
/// in later frames. The expert's own frames never come near it.
pub fn apply_action(world: &mut World, action: &Action, steps: u64) {
    if !action.suction {
        release(world);
    }
    let from = world.joints;
    let steps = steps.max(1);
    for i in 1..=steps {
        let previous = world.joints;
        world.joints = std::array::from_fn(|j| {
            let want = if i == steps {
                action.joints[j]
            } else {
                let t = i as f64 / steps as f64;
                from[j] + (action.joints[j] - from[j]) * t
            };
            let step = want - previous[j];
            if step.abs() <= MAX_JOINT_STEP_RAD {
                want
            } else {
                previous[j] + MAX_JOINT_STEP_RAD.copysign(step)
            }
        });
        let tip = current_tip(world);
        world.set_tip_target(&tip);
        world.step();
        if action.suction
            && world.held.is_none()
            && let Some(e) = touched_entity(world)
        {
            attach(world, e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(j: f64, suction: bool) -> Frame {
        Frame {
            joints: [j; 6],
            suction,
            entities: Vec::new(),
        }
    }

    #[test]
    fn an_action_is_the_next_frame_and_the_last_holds() {
        let frames = [frame(0.0, false), frame(0.1, true), frame(0.2, false)];
        let a = actions(&frames);
        assert_eq!(a.len(), 3);
        assert_eq!(a[0].joints, [0.1; 6]);
        assert!(a[0].suction);
        assert_eq!(a[1].joints, [0.2; 6]);
        assert!(!a[1].suction);
        assert_eq!(a[2].joints, [0.2; 6], "the last frame holds still");
        assert_eq!(a[0].vector()[6], 1.0);
        assert_eq!(a[1].vector()[6], 0.0);
    }

    #[test]
    fn the_tip_quaternion_keeps_to_one_hemisphere() {
        // The tool down at yaw 0 is [1, 0, 0, 0] up to sign; at any joints the
        // stored x component is never negative.
        for k in 0..24 {
            let mut f = frame(0.0, false);
            f.joints = [
                -1.0 + k as f64 * 0.1,
                -1.2,
                1.4,
                -1.7,
                -1.57,
                k as f64 * 0.27,
            ];
            let s = state(&f);
            assert!(s[10] >= 0.0, "{s:?}");
            let norm: f32 = s[10..14].iter().map(|v| v * v).sum();
            assert!((norm - 1.0).abs() < 1e-5);
        }
    }
}
