//! The scene model: the job file's `[scene]` section resolved against the task and
//! its assets ([`SceneModel`]), and pose dictionaries for symbolic states (random
//! fixed objects, entities in their slots). No physics: the simulator (`leap-sim`)
//! builds its rapier world from these; the coordinator checks a scene with them.
//!
//! Entity `i` of the task is always entity `i` of the model and body `i` of a
//! world: the paper's persistent entity -> object-id dictionary.

use leap_common::job_file::{CollisionSpec, JobFile, SceneSpec, ToleranceSpec};
use leap_common::task::{Layout, Task};
use nalgebra::{Isometry3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use thiserror::Error;

use crate::assets::source::LoadOptions;
use crate::assets::{self, Asset, AssetSource};
use crate::kinematics::{self, Joints};
use crate::pose::{Pose, PoseDict, at_yaw};
use crate::surface::Surface;
use crate::symmetry::Symmetry;

/// Why a scene could not be set up.
#[derive(Debug, Error)]
pub enum SceneError {
    /// The job has no `[scene]` section.
    #[error(
        "{0}: the job has no [scene] section; the simulator needs one (see docs/job-format.md)"
    )]
    NoScene(String),
    /// The section names something that does not exist.
    #[error("{path}: [scene] {message}")]
    Invalid {
        /// The job file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// An asset failed to load.
    #[error(transparent)]
    Asset(#[from] assets::AssetError),
    /// The section is wrong at a known line of the job file (or `--set` flag).
    #[error(transparent)]
    Job(#[from] leap_common::job_file::JobError),
    /// No collision-free layout of the fixed objects was found.
    #[error(
        "no collision-free layout of the fixed objects after {0} tries; widen [scene.spawn] or shrink footprints"
    )]
    NoLayout(usize),
}

/// A fixed object (stand, land, board).
#[derive(Clone, Debug)]
pub struct FixedModel {
    /// Its name in pose dictionaries.
    pub name: String,
    /// Geometry.
    pub asset: Asset,
    /// Footprint radius for spawning, metres.
    pub footprint_m: f64,
    /// Yaw range, radians.
    pub yaw: [f64; 2],
    /// Its lowest and highest points (it stands with its lowest on the table).
    pub surface: Surface,
    /// How its meshes collide.
    pub collision: CollisionSpec,
}

/// An entity (ring, token, piece).
#[derive(Clone, Debug)]
pub struct EntityModel {
    /// Task entity name.
    pub name: String,
    /// Geometry.
    pub asset: Asset,
    /// Stacking height (top less bottom), metres.
    pub height_m: f64,
    /// Lowest point above its frame: it rests with this point on what is below.
    pub bottom_m: f64,
    /// Suction point in the entity frame.
    pub grasp: Vector3<f64>,
    /// The middle of its body in x and y, in the entity frame
    /// ([`Surface::centre`]): what is placed on a slot and judged there, so
    /// an object whose frame is at a corner or outside it behaves as a
    /// centred one does.
    pub centre: Vector3<f64>,
    /// How its yaw matters (rings: not at all; a cube: up to quarter turns).
    pub symmetry: Symmetry,
    /// How its meshes collide.
    pub collision: CollisionSpec,
}

impl EntityModel {
    /// Where its body's centre is with its frame at `frame`.
    pub fn body(&self, frame: &Isometry3<f64>) -> Vector3<f64> {
        (frame * nalgebra::Point3::from(self.centre)).coords
    }

    /// Its frame's pose that puts its body's centre at `body` (with `body`'s
    /// rotation).
    pub fn frame_at(&self, body: Isometry3<f64>) -> Isometry3<f64> {
        if self.centre == Vector3::zeros() {
            body
        } else {
            body * Isometry3::translation(-self.centre.x, -self.centre.y, -self.centre.z)
        }
    }
}

/// Where a symbolic position is.
#[derive(Clone, Debug)]
pub struct PositionModel {
    /// Index into [`SceneModel::fixed`].
    pub fixed: usize,
    /// Slot points in the fixed object's frame.
    pub slots: Vec<Vector3<f64>>,
    /// Per slot, its turn about the vertical in that frame, radians.
    pub yaws: Vec<f64>,
    /// Whether entities stack (one slot) or sit side by side (a set).
    pub stacked: bool,
}

/// Everything static about a task's scene; built once, shared by every run.
#[derive(Clone, Debug)]
pub struct SceneModel {
    /// The compiled task.
    pub task: Task,
    /// Fixed objects, in `[[scene.fixed]]` order.
    pub fixed: Vec<FixedModel>,
    /// Entities, in task order.
    pub entities: Vec<EntityModel>,
    /// Positions, in task order.
    pub positions: Vec<PositionModel>,
    /// The arm.
    pub arm: Asset,
    /// Success tolerance.
    pub tolerance: ToleranceSpec,
    /// Spawn area.
    pub spawn: [[f64; 2]; 2],
    /// The most triangles an object's meshes are drawn with.
    pub drawn_triangles: usize,
}

/// Triangles an object's meshes are drawn with unless the job file says
/// otherwise (`[scene] drawn_triangles`).
pub const DEFAULT_DRAWN_TRIANGLES: u32 = 1_000;

/// Distance within which an entity counts as being at a slot.
pub const CAPTURE_M: f64 = 0.05;

/// Refuses a scene whose sets have fewer slots than some state of `machine`
/// puts there, at the job file's line of those slots.
pub fn check_capacity(
    job: &JobFile,
    model: &SceneModel,
    machine: &leap_common::smsl::Smsl,
) -> Result<(), SceneError> {
    for (p, position) in model.positions.iter().enumerate() {
        let name = &model.task.positions[p].named.name;
        let capacity = job
            .spec
            .positions
            .iter()
            .find(|s| s.name.get_ref() == name)
            .and_then(|s| s.capacity.as_ref())
            .map(|c| *c.get_ref() as usize);
        if let Some(capacity) = capacity.filter(|&c| !position.stacked && position.slots.len() < c)
        {
            return Err(SceneError::Job(job.error_at_key(
                &format!("scene.positions.{name}.slots"),
                format!(
                    "position `{name}` holds up to {capacity} (its capacity) but has {} slots; give it {capacity}, or lower the capacity",
                    position.slots.len()
                ),
            )));
        }
        let most = machine
            .states
            .iter()
            .map(|s| s.placement[p].len())
            .max()
            .unwrap_or(0);
        if !position.stacked && position.slots.len() < most {
            return Err(SceneError::Job(job.error_at_key(
                &format!("scene.positions.{name}.slots"),
                format!(
                    "position `{name}` has {} slots, but some states put {most} entities there; give it at least {most}",
                    position.slots.len()
                ),
            )));
        }
    }
    Ok(())
}

impl SceneModel {
    /// Resolves `[scene]` against the task; assets are read relative to the job file.
    pub fn new(job: &JobFile, task: &Task) -> Result<SceneModel, SceneError> {
        SceneModel::with_assets(job, task, &AssetSource::of_job(job))
    }

    /// Resolves `[scene]` against the task with assets from `source` (a worker
    /// holds the ones the coordinator sent, in memory).
    pub fn with_assets(
        job: &JobFile,
        task: &Task,
        source: &AssetSource,
    ) -> Result<SceneModel, SceneError> {
        let path = job.path.display().to_string();
        let spec: &SceneSpec = job
            .spec
            .scene
            .as_ref()
            .ok_or_else(|| SceneError::NoScene(path.clone()))?;
        let invalid = |key: &str, message: String| SceneError::Job(job.error_at_key(key, message));
        // `colour = ...`: the asset drawn in one colour.
        let recolour =
            |asset: &mut Asset, colour: Option<&leap_common::job_file::Colour>, key: &str| {
                if let Some(c) = colour {
                    asset.recolour(assets::library::colour(c).map_err(|e| invalid(key, e))?);
                }
                Ok::<(), SceneError>(())
            };
        let options = LoadOptions::of_job(job);
        // An asset error names the URDF; the job file's line names who asked for it.
        let load = |file: &str, key: &str| {
            source
                .load(file, &options)
                .map_err(|e| invalid(key, e.to_string()))
        };
        // A URDF file, or a primitive of the object library: exactly one.
        let load_either = |file: &str,
                           object: Option<&leap_common::job_file::ObjectSpec>,
                           key: &str,
                           name: &str| {
            let object_key = format!("{}.object", key.trim_end_matches(".asset"));
            match (file.is_empty(), object) {
                (false, None) => load(file, key),
                (true, Some(o)) => {
                    let text =
                        assets::library::urdf(name, o).map_err(|e| invalid(&object_key, e))?;
                    assets::parse_with(&text, &format!("library/{name}"), source, &options)
                        .map_err(|e| invalid(&object_key, e.to_string()))
                }
                (true, None) => Err(invalid(
                    key.trim_end_matches(".asset"),
                    format!(
                        "`{name}` needs `asset = \"FILE.urdf\"` or `object = {{ kind = \"block\", size_m = [0.04, 0.04, 0.04], colour = \"red\" }}`"
                    ),
                )),
                (false, Some(_)) => Err(invalid(
                    &object_key,
                    format!("`{name}` gives both `asset` and `object`; keep one"),
                )),
            }
        };
        // A body the scene places must be rigid and have something to collide with.
        let load_object = |file: &str,
                           object: Option<&leap_common::job_file::ObjectSpec>,
                           key: &str,
                           name: &str| {
            let asset = load_either(file, object, key, name)?;
            if let Some(joint) = &asset.movable_joint {
                return Err(invalid(
                    key,
                    format!(
                        "{file}: joint `{joint}` moves; an object is rigid (its links on fixed joints only)"
                    ),
                ));
            }
            if asset.body().collisions.is_empty() {
                return Err(invalid(
                    key,
                    format!(
                        "{file}: its first link has no <collision>; the simulator cannot place it"
                    ),
                ));
            }
            Ok(asset)
        };

        let width = (spec.spawn.x[1] - spec.spawn.x[0]).min(spec.spawn.y[1] - spec.spawn.y[0]);
        let fixed = spec
            .fixed
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let mut asset = load_object(
                    &f.asset,
                    f.object.as_ref(),
                    &format!("scene.fixed.{i}.asset"),
                    &f.name,
                )?;
                recolour(
                    &mut asset,
                    f.colour.as_ref(),
                    &format!("scene.fixed.{i}.colour"),
                )?;
                let surface = Surface::of(asset.body());
                let footprint_m = match f.footprint_m {
                    Some(r) => r,
                    None => {
                        leap_common::validate::footprint_fits(
                            job,
                            i,
                            &f.name,
                            surface.footprint,
                            width,
                        )?;
                        surface.footprint
                    }
                };
                Ok(FixedModel {
                    name: f.name.clone(),
                    asset,
                    footprint_m,
                    yaw: f
                        .yaw
                        .unwrap_or([-std::f64::consts::PI, std::f64::consts::PI]),
                    surface,
                    collision: f.collision.unwrap_or_default(),
                })
            })
            .collect::<Result<Vec<_>, SceneError>>()?;
        for (i, f) in spec.fixed.iter().enumerate() {
            if spec.fixed[..i].iter().any(|g| g.name == f.name) {
                return Err(invalid(
                    &format!("scene.fixed.{i}.name"),
                    format!("fixed object `{}` is declared twice", f.name),
                ));
            }
        }
        for name in spec.entities.keys() {
            let known = task.entities.iter().any(|e| &e.name == name)
                || task.kinds.iter().any(|k| &k.named.name == name);
            if !known {
                return Err(invalid(
                    &format!("scene.entities.{name}"),
                    format!("[scene.entities] names unknown entity or kind `{name}`"),
                ));
            }
        }
        for name in spec.positions.keys() {
            if !task.positions.iter().any(|p| &p.named.name == name) {
                return Err(invalid(
                    &format!("scene.positions.{name}"),
                    format!("[scene.positions] names unknown position `{name}`"),
                ));
            }
        }
        let entities = task
            .entities
            .iter()
            .enumerate()
            .map(|(i, e)| {
                // A member without its own entry looks as its kind's says.
                let own = task.display_name(i as u8);
                let (entry, s) = spec
                    .entities
                    .get_key_value(&e.name)
                    .or_else(|| spec.entities.get_key_value(own))
                    .ok_or_else(|| {
                        invalid(
                            "scene.entities",
                            format!(
                                "[scene] gives no asset for entity `{}`; add [scene.entities.{}]",
                                e.name, own
                            ),
                        )
                    })?;
                let key = format!("scene.entities.{entry}.asset");
                let mut asset = load_object(&s.asset, s.object.as_ref(), &key, &e.name)?;
                recolour(&mut asset, s.colour.as_ref(), &format!("scene.entities.{entry}.colour"))?;
                if asset.body().mass <= 0.0 {
                    return Err(invalid(
                        &key,
                        format!(
                            "{}: an entity needs a mass above 0 (it is picked and placed)",
                            s.asset
                        ),
                    ));
                }
                let key = format!("scene.entities.{entry}.symmetry");
                match s.symmetry {
                    Some(_) if s.symmetric => {
                        return Err(invalid(
                            &key,
                            "give `symmetric = true` (yaw never checked) or `symmetry = N` (the same every 360/N degrees), not both".into(),
                        ));
                    }
                    Some(n) if !(1..=360).contains(&n) => {
                        return Err(invalid(
                            &key,
                            format!("symmetry = {n}: the rotational order is 1 (none) to 360; a cube's is 4, a rectangle's 2"),
                        ));
                    }
                    _ => {}
                }
                let surface = Surface::of(asset.body());
                Ok(EntityModel {
                    name: e.name.clone(),
                    height_m: surface.height(),
                    bottom_m: surface.bottom,
                    grasp: surface.grasp(asset.body()),
                    centre: surface.centre,
                    asset,
                    symmetry: Symmetry::of(s.symmetric, s.symmetry),
                    collision: s.collision.unwrap_or_default(),
                })
            })
            .collect::<Result<Vec<_>, SceneError>>()?;
        let positions = task
            .positions
            .iter()
            .map(|p| {
                let name = &p.named.name;
                let s = spec.positions.get(name).ok_or_else(|| {
                    invalid(
                        "scene.positions",
                        format!("[scene] gives no slots for position `{name}`; add [scene.positions.{name}]"),
                    )
                })?;
                let fixed_index = fixed.iter().position(|f| f.name == s.on).ok_or_else(|| {
                    invalid(
                        &format!("scene.positions.{name}.on"),
                        format!("position `{name}` is on unknown fixed object `{}`", s.on),
                    )
                })?;
                let stacked = p.layout != Layout::Set;
                if s.slots.is_empty() || (stacked && s.slots.len() != 1) {
                    return Err(invalid(
                        &format!("scene.positions.{name}.slots"),
                        format!(
                            "position `{name}` needs {}",
                            if stacked {
                                "exactly one slot (a stack piles entities on it)"
                            } else {
                                "at least one slot"
                            }
                        ),
                    ));
                }
                Ok(PositionModel {
                    fixed: fixed_index,
                    slots: s
                        .slots
                        .iter()
                        .map(|v| Vector3::new(v[0], v[1], v[2]))
                        .collect(),
                    yaws: s.yaw_deg.as_ref().map_or_else(
                        || vec![0.0; s.slots.len()],
                        |y| y.iter().map(|d| d.to_radians()).collect(),
                    ),
                    stacked,
                })
            })
            .collect::<Result<Vec<_>, SceneError>>()?;
        let arm = load(leap_common::job_file::ARM_ASSET, "scene.assets")?;
        Ok(SceneModel {
            task: task.clone(),
            fixed,
            entities,
            positions,
            arm,
            tolerance: spec.tolerance,
            drawn_triangles: spec.drawn_triangles.unwrap_or(DEFAULT_DRAWN_TRIANGLES) as usize,
            spawn: [spec.spawn.x, spec.spawn.y],
        })
    }

    /// Random collision-free poses of the fixed objects, from a seed: objects are
    /// dropped one by one; if one finds no room, the whole layout starts again.
    pub fn random_layout(&self, seed: u64) -> Result<Vec<Isometry3<f64>>, SceneError> {
        const LAYOUTS: usize = 1000;
        const TRIES: usize = 200;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = |lo: f64, hi: f64| {
            lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        };
        'layout: for _ in 0..LAYOUTS {
            let mut placed: Vec<(Vector3<f64>, f64)> = Vec::new();
            let mut out = Vec::new();
            for f in &self.fixed {
                let r = f.footprint_m;
                let mut found = None;
                for _ in 0..TRIES {
                    let x = uniform(
                        self.spawn[0][0] + r,
                        (self.spawn[0][1] - r).max(self.spawn[0][0] + r),
                    );
                    let y = uniform(
                        self.spawn[1][0] + r,
                        (self.spawn[1][1] - r).max(self.spawn[1][0] + r),
                    );
                    let yaw = uniform(f.yaw[0], f.yaw[1]);
                    // Its lowest point on the table (0 for leap's own assets).
                    let p = Vector3::new(x, y, 0.0 - f.surface.bottom);
                    if placed.iter().all(|(q, rq)| (p - q).xy().norm() >= r + rq) {
                        found = Some((p, yaw));
                        break;
                    }
                }
                let Some((p, yaw)) = found else {
                    continue 'layout;
                };
                placed.push((p, r));
                out.push(at_yaw(p, yaw));
            }
            return Ok(out);
        }
        Err(SceneError::NoLayout(LAYOUTS))
    }

    /// World pose of slot `k` of position `p`, given the fixed objects' poses.
    pub fn slot(&self, layout: &[Isometry3<f64>], p: usize, k: usize) -> Isometry3<f64> {
        let pos = &self.positions[p];
        let frame = layout[pos.fixed];
        let point = frame * nalgebra::Point3::from(pos.slots[k]);
        let turn = match pos.yaws.get(k) {
            Some(&yaw) if yaw != 0.0 => {
                nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            }
            _ => nalgebra::UnitQuaternion::identity(),
        };
        Isometry3::from_parts(point.coords.into(), frame.rotation * turn)
    }

    /// Fixed-object poses read back from a dictionary.
    pub fn layout_of(&self, dict: &PoseDict) -> Vec<Isometry3<f64>> {
        self.fixed
            .iter()
            .map(|f| {
                dict.get(&f.name)
                    .map_or(Isometry3::identity(), Pose::isometry)
            })
            .collect()
    }

    /// The pose dictionary of a symbolic state (`stacks[p]` = entities bottom to
    /// top) with the fixed objects at `layout`: a stack's entities on one
    /// another, a set's each on the object in its own slot, turned like the
    /// object they are on.
    pub fn place(
        &self,
        layout: &[Isometry3<f64>],
        stacks: &[Vec<u8>],
    ) -> Result<PoseDict, SceneError> {
        let mut dict = PoseDict::new();
        for (f, pose) in self.fixed.iter().zip(layout) {
            dict.insert(f.name.clone(), Pose::from_isometry(pose).quantized());
        }
        for (p, stack) in stacks.iter().enumerate() {
            let mut z = 0.0;
            for (k, &e) in stack.iter().enumerate() {
                let slot_index = if self.positions[p].stacked { 0 } else { k };
                if slot_index >= self.positions[p].slots.len() {
                    return Err(SceneError::Invalid {
                        path: self.task.name.clone(),
                        message: format!(
                            "position `{}` has {} slots but holds {} entities",
                            self.task.positions[p].named.name,
                            self.positions[p].slots.len(),
                            stack.len()
                        ),
                    });
                }
                let slot = self.slot(layout, p, slot_index);
                let entity = &self.entities[usize::from(e)];
                // A hair of clearance so stacked bodies start apart, not
                // interpenetrating; the entity's lowest point on what is below.
                let pose = entity.frame_at(
                    slot * Isometry3::translation(0.0, 0.0, z + 0.0005 - entity.bottom_m),
                );
                // A stack rises; a set's entities each stand on the object in
                // their own slot.
                if self.positions[p].stacked {
                    z += entity.height_m;
                }
                dict.insert(entity.name.clone(), Pose::from_isometry(&pose).quantized());
            }
        }
        Ok(dict)
    }

    /// A random scene of a symbolic state from a seed (the paper's constrained
    /// random initial scene, usable for any state).
    pub fn spawn(&self, stacks: &[Vec<u8>], seed: u64) -> Result<PoseDict, SceneError> {
        let layout = self.random_layout(seed)?;
        self.place(&layout, stacks)
    }

    /// A random-placement scene (the control condition): fixed objects at a random
    /// layout, every entity at a random free spot on the table, not in any slot.
    pub fn spawn_random_placement(&self, seed: u64) -> Result<PoseDict, SceneError> {
        const TRIES: usize = 10_000;
        let layout = self.random_layout(seed)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x05ee_d0f7_ab1e);
        let mut uniform = |lo: f64, hi: f64| {
            lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        };
        let mut dict = PoseDict::new();
        for (f, pose) in self.fixed.iter().zip(&layout) {
            dict.insert(f.name.clone(), Pose::from_isometry(pose).quantized());
        }
        let mut taken: Vec<(Vector3<f64>, f64)> = self
            .fixed
            .iter()
            .zip(&layout)
            .map(|(f, p)| (p.translation.vector, f.footprint_m))
            .collect();
        for e in &self.entities {
            let radius = 0.045;
            let mut found = None;
            for _ in 0..TRIES {
                let p = Vector3::new(
                    uniform(self.spawn[0][0], self.spawn[0][1]),
                    uniform(self.spawn[1][0], self.spawn[1][1]),
                    0.0005 - e.bottom_m,
                );
                if taken.iter().all(|(q, r)| (p - q).xy().norm() >= r + radius) {
                    found = Some(p);
                    break;
                }
            }
            let p = found.ok_or(SceneError::NoLayout(TRIES))?;
            taken.push((p, radius));
            let pose = e.frame_at(at_yaw(
                p,
                uniform(-std::f64::consts::PI, std::f64::consts::PI),
            ));
            dict.insert(e.name.clone(), Pose::from_isometry(&pose).quantized());
        }
        Ok(dict)
    }

    /// The arm's home joints: the suction tip above the table, out of the heightmap.
    pub fn home_joints(&self) -> Joints {
        let reference = [
            0.0,
            -std::f64::consts::FRAC_PI_2,
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
            0.0,
        ];
        let tip = kinematics::tip_pose(Vector3::new(0.2, 0.0, 0.45), 0.0);
        kinematics::inverse_nearest(&kinematics::base_from_tip(&tip), &reference)
            .unwrap_or(reference)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn river(overrides: &[&str]) -> Result<SceneModel, SceneError> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let overrides: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
        let job = JobFile::load(&path, &overrides).expect("loads");
        SceneModel::new(&job, &job.compile().expect("compiles"))
    }

    #[test]
    fn a_colour_draws_the_asset_in_it_and_a_bad_one_is_refused_at_its_key() {
        let model = river(&[
            "scene.entities.human.colour=\"blue\"",
            "scene.fixed.1.colour=[0.35, 0.66, 0.31]",
        ])
        .expect("a scene");
        let human = &model.entities[0];
        assert_eq!(human.name, "human");
        let blue = assets::library::colour(&leap_common::job_file::Colour::Named("blue".into()))
            .expect("in the palette");
        assert!(human.asset.body().visuals.iter().all(|p| p.color == blue));
        assert!(
            model.fixed[1]
                .asset
                .body()
                .visuals
                .iter()
                .all(|p| p.color == [0.35, 0.66, 0.31])
        );
        // The others keep their own.
        assert_ne!(model.entities[1].asset.body().visuals[0].color, blue);
        for (set, fragment) in [
            ("scene.entities.human.colour=\"mauve\"", "no colour `mauve`"),
            ("scene.fixed.0.colour=[2.0, 0.0, 0.0]", "each from 0 to 1"),
        ] {
            let why = river(&[set]).expect_err("refused").to_string();
            assert!(why.contains(fragment), "{why}");
            assert!(why.contains("river.toml") || why.contains("--set"), "{why}");
        }
    }

    #[test]
    fn a_slot_turned_by_yaw_deg_turns_what_lands_there_and_a_bad_list_is_refused() {
        let model = river(&["scene.positions.boat.yaw_deg=[90.0, 0.0]"]).expect("a scene");
        let boat = model
            .task
            .positions
            .iter()
            .position(|p| p.named.name == "boat")
            .expect("boat");
        let layout = vec![Isometry3::identity(); model.fixed.len()];
        let turned = model.slot(&layout, boat, 0);
        assert!((Pose::from_isometry(&turned).yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(
            Pose::from_isometry(&model.slot(&layout, boat, 1))
                .yaw()
                .abs()
                < 1e-12
        );
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let why = JobFile::load(&path, &["scene.positions.boat.yaw_deg=[90.0]".to_string()])
            .expect_err("refused at load")
            .to_string();
        assert!(why.contains("has 2 slots and 1 yaw_deg values"), "{why}");
    }
}
