//! The rapier world of one scene, rebuilt from a pose dictionary.
//!
//! Bodies are inserted in a fixed order (ground, fixed objects, entities in task
//! order, the suction tip), so two rebuilds of one dictionary step bit-identically.

use crate::collider::{self, Role};
use leap_scene::kinematics::{self, Joints};
use leap_scene::model::SceneModel;
use leap_scene::pose::{Pose, PoseDict};
use nalgebra::Isometry3;
use rapier3d::prelude::*;

/// Collision groups: entities collide with everything, the suction tip with entities only.
const ENTITIES: Group = Group::GROUP_1;
const STATIC: Group = Group::GROUP_2;
const TIP: Group = Group::GROUP_3;

/// Physics rate, as in the Ravens scripts.
pub const HZ: f32 = leap_common::job_file::PHYSICS_HZ as f32;

/// How far apart two shapes start producing (speculative) contacts: one and a
/// half steps of the fastest commanded tip motion, so nothing the arm moves
/// can pass through a surface between two steps. Rapier's default, 2 cm, is
/// sized for metre-scale bodies: around centimetre rings it put every ring box
/// within reach of the boxes of the next ring but one, and the solver spent
/// most of a Hanoi demo on contacts that never closed.
pub const PREDICTION_M: f32 = 1.5 * MAX_TIP_STEP_M as f32;

/// The farthest the suction tip is driven in one physics step: the expert's
/// free motion, the fastest it commands (`expert::FREE_SPEED_M` is this).
pub const MAX_TIP_STEP_M: f64 = 0.004;

/// A live rapier world of one scene.
pub struct World {
    /// The rapier sets and pipelines.
    pub physics: PhysicsWorld,
    /// Body of entity `i`.
    pub entity_bodies: Vec<RigidBodyHandle>,
    /// Collider of entity `i`.
    pub entity_colliders: Vec<ColliderHandle>,
    /// The kinematic suction-tip body.
    pub tip: RigidBodyHandle,
    /// Its collider.
    pub tip_collider: ColliderHandle,
    /// Current arm joints.
    pub joints: Joints,
    /// Fixed objects' poses.
    pub layout: Vec<Isometry3<f64>>,
    /// Physics steps taken.
    pub steps: u64,
    /// The entity held by suction and its joint.
    pub held: Option<(usize, ImpulseJointHandle)>,
    /// Consecutive steps with every entity at rest, counted while
    /// [`World::sleep_once_resting`] waits (`None`: not waiting).
    resting_for: Option<u64>,
    /// Physics units per metre (see [`physics_scale`]).
    pub scale: f32,
    /// Keeps trajectory frames while a demo is recorded (`None`: not recorded).
    pub recorder: Option<crate::trajectory::Recorder>,
}

/// Physics units per metre of a scene with meshes. parry's GJK takes support
/// points closer than about 1.1 mm for one (its tolerance is on squared
/// lengths, sized for metre-scale bodies), so contacts between convex
/// polyhedra a few millimetres apart come out with wrong normals: measured, 7%
/// of the disk pairs of Ravens' Hanoi and 40% of box-shaped polyhedra 0.1-3 mm
/// apart, none at ten times the size. A scene with meshes is therefore
/// simulated in decimetres; one of primitives (box-box contacts are exact) in
/// metres, as it always was, so its bytes do not change.
pub const MESH_SCALE: f32 = 10.0;

/// The physics units per metre of a scene: [`MESH_SCALE`] if a fixed object
/// or an entity collides with a mesh, else 1.
pub fn physics_scale(model: &SceneModel) -> f32 {
    let meshes = |a: &leap_scene::assets::Asset| {
        a.body()
            .collisions
            .iter()
            .any(|p| matches!(p.shape, leap_scene::assets::Shape::Mesh(_)))
    };
    if model.fixed.iter().any(|f| meshes(&f.asset))
        || model.entities.iter().any(|e| meshes(&e.asset))
    {
        MESH_SCALE
    } else {
        1.0
    }
}

/// A pose in metres as a pose in physics units (exact where `scale` is 1).
pub fn scaled(p: rapier3d::math::Pose, scale: f32) -> rapier3d::math::Pose {
    rapier3d::math::Pose::from_parts(p.translation * scale, p.rotation)
}

/// Steps at rest before a released scene is put to sleep.
const RESTING_STEPS: u64 = 5;

/// As the simulator's f32 pose (exact for poses read from it).
pub fn to_rapier(iso: &Isometry3<f64>) -> rapier3d::math::Pose {
    leap_scene::pose::parry_of(iso)
}

/// A dictionary pose as rapier's f32 pose.
pub fn pose_to_rapier(p: &Pose) -> rapier3d::math::Pose {
    p.to_parry()
}

/// Rapier's f32 pose widened to a dictionary pose.
pub fn from_rapier(p: &rapier3d::math::Pose) -> Pose {
    let t = p.translation;
    let r = p.rotation;
    Pose {
        position: [f64::from(t.x), f64::from(t.y), f64::from(t.z)],
        quaternion: [
            f64::from(r.x),
            f64::from(r.y),
            f64::from(r.z),
            f64::from(r.w),
        ],
    }
}

impl World {
    /// Builds the world of a pose dictionary: ground, fixed objects, entities (in
    /// task order), and the arm at `joints`.
    pub fn build(model: &SceneModel, dict: &PoseDict, joints: Joints) -> World {
        let s = physics_scale(model);
        let at = |iso: &Isometry3<f64>| scaled(to_rapier(iso), s);
        let mut physics = PhysicsWorld::new();
        physics.gravity = rapier3d::math::Vector::new(0.0, 0.0, -9.81 * s);
        physics.integration_parameters.dt = 1.0 / HZ;
        // Recycled contacts keep stale distances while the tip creeps down a
        // millimetre a step; the suction test needs fresh ones.
        physics.integration_parameters.contact_recycling = false;
        if s != 1.0 {
            // Rapier's own length tolerances (sleep, allowed error) follow.
            physics.integration_parameters.length_unit = s;
            // No continuous collision detection among meshes: rapier sweeps
            // a carried compound every step and works out each convex
            // piece's mass properties from its faces to do so (12% of a
            // scanned object's build). Nothing here moves fast enough to pass
            // through anything: the arm carries at most [`MAX_TIP_STEP_M`] a step.
            physics.integration_parameters.max_ccd_substeps = 0;
        }
        // Normalised by the length unit: PREDICTION_M metres at any scale.
        physics
            .integration_parameters
            .normalized_prediction_distance = PREDICTION_M;
        let static_groups = InteractionGroups::new(STATIC, ENTITIES, InteractionTestMode::And);
        let ground = physics.insert_body(RigidBodyBuilder::fixed());
        physics.insert_collider(
            ColliderBuilder::cuboid(2.0 * s, 2.0 * s, 0.05 * s)
                .translation(rapier3d::math::Vector::new(0.0, 0.0, -0.05 * s))
                .collision_groups(static_groups)
                .friction(0.8),
            Some(ground),
        );
        let layout = model.layout_of(dict);
        for (f, pose) in model.fixed.iter().zip(&layout) {
            let body = physics.insert_body(RigidBodyBuilder::fixed().pose(at(pose)));
            let colliders = collider::colliders(&f.asset, Role::Fixed, &f.collision, s);
            if !colliders.convex.is_empty() {
                physics.insert_collider(
                    ColliderBuilder::compound(colliders.convex)
                        .collision_groups(static_groups)
                        .friction(0.8),
                    Some(body),
                );
            }
            for (at, mesh) in colliders.meshes {
                physics.insert_collider(
                    ColliderBuilder::new(mesh)
                        .position(at)
                        .collision_groups(static_groups)
                        .friction(0.8),
                    Some(body),
                );
            }
        }
        let mut entity_bodies = Vec::new();
        let mut entity_colliders = Vec::new();
        for e in &model.entities {
            let pose = dict
                .get(&e.name)
                .map_or(Isometry3::identity(), Pose::isometry);
            let mut builder = RigidBodyBuilder::dynamic()
                .pose(at(&pose))
                .linear_damping(0.5)
                .angular_damping(1.0)
                .ccd_enabled(false);
            // A URDF that gives an inertia gets it (and its mass) as written;
            // otherwise both follow from the collision shapes.
            let given = e.asset.body().inertial;
            if let Some(i) = given {
                builder = builder.additional_mass_properties(mass_properties(&i, s));
            }
            let body = physics.insert_body(builder);
            // Resting entities fall asleep after 50 ms instead of rapier's 2 s: the
            // stacks a pick leaves behind then cost nothing while the arm works.
            physics.bodies[body].activation_mut().time_until_sleep = 0.05;
            // A moving body has convex pieces only (see `collider`). In a mesh
            // scene their compound and its mass properties are built once per
            // process: the same values, without redoing them for every world.
            let builder = if s == 1.0 {
                ColliderBuilder::compound(
                    collider::colliders(&e.asset, Role::Dynamic, &e.collision, s).convex,
                )
                .density(collider::entity_density(&e.asset, &e.collision, s))
            } else {
                let (shape, mass) = collider::entity_compound(&e.asset, &e.collision, s);
                ColliderBuilder::new(shape).mass_properties(mass)
            };
            let collider = physics.insert_collider(
                builder
                    .friction(0.8)
                    .collision_groups(InteractionGroups::new(
                        ENTITIES,
                        ENTITIES | STATIC | TIP,
                        InteractionTestMode::And,
                    )),
                Some(body),
            );
            entity_bodies.push(body);
            entity_colliders.push(collider);
        }
        let tip_pose = kinematics::world_tip(&joints);
        let tip =
            physics.insert_body(RigidBodyBuilder::kinematic_position_based().pose(at(&tip_pose)));
        let tip_collider = physics.insert_collider(
            ColliderBuilder::cylinder(0.002 * s, 0.004 * s)
                .rotation(rapier3d::math::Vector::new(
                    std::f32::consts::FRAC_PI_2,
                    0.0,
                    0.0,
                ))
                .translation(rapier3d::math::Vector::new(0.0, 0.0, -0.002 * s))
                .collision_groups(InteractionGroups::new(
                    TIP,
                    ENTITIES,
                    InteractionTestMode::And,
                )),
            Some(tip),
        );
        World {
            physics,
            entity_bodies,
            entity_colliders,
            tip,
            tip_collider,
            joints,
            layout,
            steps: 0,
            held: None,
            resting_for: None,
            scale: s,
            recorder: None,
        }
    }

    /// Advances physics by one step.
    pub fn step(&mut self) {
        self.physics.step();
        self.steps += 1;
        if self.recorder.is_some() {
            self.record();
        }
        if let Some(resting) = self.resting_for {
            let resting = if self.at_rest() { resting + 1 } else { 0 };
            if resting >= RESTING_STEPS {
                self.sleep_entities();
                self.resting_for = None;
            } else {
                self.resting_for = Some(resting);
            }
        }
    }

    /// Puts the entities to sleep once they have all rested for a few steps
    /// (what a released entity and the stack under it take while the arm
    /// retreats; until rapier's rule sleeps them, 50 ms later, every step
    /// solves the stack's contacts).
    pub fn sleep_once_resting(&mut self) {
        self.resting_for = Some(0);
    }

    /// World pose of entity `i`.
    pub fn entity_pose(&self, i: usize) -> Isometry3<f64> {
        self.pose_of(self.entity_bodies[i]).isometry()
    }

    /// A body's pose, in metres.
    fn pose_of(&self, body: RigidBodyHandle) -> Pose {
        from_rapier(&scaled(
            *self.physics.bodies[body].position(),
            1.0 / self.scale,
        ))
    }

    /// Drives the kinematic suction tip to `tip` (world, metres) at the next step.
    pub fn set_tip_target(&mut self, tip: &Isometry3<f64>) {
        let target = scaled(to_rapier(tip), self.scale);
        self.physics.bodies[self.tip].set_next_kinematic_position(target);
    }

    /// The current pose dictionary (fixed objects and entities).
    pub fn poses(&self, model: &SceneModel) -> PoseDict {
        let mut dict = PoseDict::new();
        for (f, pose) in model.fixed.iter().zip(&self.layout) {
            dict.insert(f.name.clone(), from_rapier(&to_rapier(pose)));
        }
        for (e, &body) in model.entities.iter().zip(&self.entity_bodies) {
            dict.insert(e.name.clone(), self.pose_of(body));
        }
        dict
    }

    /// Whether every entity is asleep (nothing moves until something wakes it).
    pub fn asleep(&self) -> bool {
        self.entity_bodies
            .iter()
            .all(|&h| self.physics.bodies[h].is_sleeping())
    }

    /// Whether every entity rests (slower than 5 mm/s, or asleep).
    pub fn at_rest(&self) -> bool {
        self.entity_bodies.iter().all(|&h| {
            let b = &self.physics.bodies[h];
            b.is_sleeping()
                || (b.linvel().length() < 5e-3 * self.scale && b.angvel().length() < 5e-2)
        })
    }

    /// Puts every entity to sleep. A settled scene is at rest by our measure
    /// (slower than 5 mm/s) well before rapier's own rule (drift under 0.1 mm
    /// a step for 50 ms) puts it to sleep; until then every step solves its
    /// contacts, a fifth of a Hanoi demo's time. A touch or a joint wakes them.
    pub fn sleep_entities(&mut self) {
        for &h in &self.entity_bodies {
            self.physics.bodies[h].sleep();
        }
    }

    /// Steps until everything rests (at least `min` steps, at most `budget`); returns steps taken.
    pub fn settle(&mut self, min: u64, budget: u64) -> u64 {
        let start = self.steps;
        while self.steps - start < budget {
            self.step();
            if self.steps - start >= min && self.at_rest() {
                break;
            }
        }
        self.steps - start
    }
}

/// A URDF `<inertial>` as rapier's mass properties.
fn mass_properties(i: &leap_scene::assets::Inertial, scale: f32) -> MassProperties {
    let [ixx, ixy, ixz, iyy, iyz, izz] = i.inertia.map(|v| v as f32 * scale * scale);
    let inertia = rapier3d::math::Matrix::from_cols(
        Vector::new(ixx, ixy, ixz),
        Vector::new(ixy, iyy, iyz),
        Vector::new(ixz, iyz, izz),
    );
    let frame = scaled(to_rapier(&i.origin), scale);
    let local = MassProperties::with_inertia_matrix(Vector::ZERO, i.mass.max(0.01) as f32, inertia);
    local.transform_by(&frame)
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_scene::pose::at_yaw;
    use nalgebra::Vector3;

    #[test]
    fn rapier_round_trip_is_exact_and_matches_quantized() {
        let p = Pose::from_isometry(&at_yaw(Vector3::new(0.4, -0.1, 0.02), 0.7));
        let once = from_rapier(&pose_to_rapier(&p));
        let twice = from_rapier(&pose_to_rapier(&once));
        assert_eq!(once, twice);
        assert_eq!(
            once,
            p.quantized(),
            "the model quantizes exactly as rapier stores"
        );
        assert!((once.yaw() - 0.7).abs() < 1e-6);
    }
}
