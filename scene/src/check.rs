//! The scene checked before any build, without physics (so the coordinator,
//! which links no simulator, runs it too): every slot an entity may stand in
//! is on its fixed object, two entities that a state puts on one set never
//! overlap in any two of its slots, and every slot can be reached by the arm
//! from above wherever its fixed object spawns. Each problem names the
//! entity, the slot and the numbers; `[scene] check = "warn"` turns the
//! refusal into warnings. Whether a scene comes to rest needs physics
//! (`leap_sim::settling`, which the coordinator has the worker program run):
//! its problems are judged here too.
//!
//! Entities are compared as the convex hulls of their collision parts (a
//! primitive is its own hull): exact for convex objects, and on the safe side
//! for others, which never lose a neighbour's room to their hollows.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::shape::SharedShape;

use leap_common::job_file::{JobFile, SceneCheck};
use leap_common::smsl::Smsl;

use crate::assets::Shape;
use crate::kinematics::{base_from_tip, inverse, tip_pose};
use crate::model::{EntityModel, PositionModel, SceneError, SceneModel};
use crate::surface::primitive_shape;

/// Overlap two neighbours may have before it counts: contact solvers keep
/// resting bodies this far apart anyway.
pub const OVERLAP_TOLERANCE_M: f64 = 0.001;
/// How high above a slot the expert starts its descent (`sim::expert::APPROACH_M`).
pub const APPROACH_M: f64 = 0.32;

/// One thing the check found (a worker program sends the ones that need
/// physics to a coordinator as JSON).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Problem {
    /// The job file key it is about (for the line).
    pub key: String,
    /// What is wrong, with the numbers, and what to do.
    pub message: String,
    /// Whether every build meets it (refused by default), or only some
    /// scenes (a slot out of reach for some spawns): always a warning.
    pub certain: bool,
}

/// Checks `model`'s scene for the states of `machine`, judged by [`judge`].
pub fn check_scene(
    job: &JobFile,
    model: &SceneModel,
    machine: &Smsl,
) -> Result<Vec<Problem>, SceneError> {
    judge(job, problems(model, machine))
}

/// What `problems` do to a build of `job`. With `[scene] check = "refuse"`
/// (the default) the first problem every build would meet refuses it at its
/// line, saying how many more there are; the others, and with `"warn"` every
/// problem, come back to be shown as warnings. The physics part of the check
/// (`leap_sim::settling`) is judged here too.
pub fn judge(job: &JobFile, problems: Vec<Problem>) -> Result<Vec<Problem>, SceneError> {
    let mode = job
        .spec
        .scene
        .as_ref()
        .map_or_else(SceneCheck::default, |s| s.check);
    let certain: Vec<&Problem> = problems.iter().filter(|p| p.certain).collect();
    match (mode, certain.first()) {
        (SceneCheck::Refuse, Some(first)) => {
            let more = match certain.len() - 1 {
                0 => String::new(),
                n => format!(" ({n} more problems like it)"),
            };
            Err(SceneError::Job(job.error_at_key(
                &first.key,
                format!(
                    "{}{more}; or set `[scene] check = \"warn\"` to build anyway",
                    first.message
                ),
            )))
        }
        _ => Ok(problems),
    }
}

/// Every problem of the scene, in position order.
pub fn problems(model: &SceneModel, machine: &Smsl) -> Vec<Problem> {
    let shapes: Vec<Vec<(Pose, SharedShape)>> = model.entities.iter().map(hull_parts).collect();
    let mut out = Vec::new();
    for (p, position) in model.positions.iter().enumerate() {
        let name = &model.task.positions[p].named.name;
        let key = format!("scene.positions.{name}.slots");
        let fixed = &model.fixed[position.fixed];
        for (k, slot) in position.slots.iter().enumerate() {
            let off = slot.xy().norm();
            if off > fixed.surface.footprint + 1e-9 {
                out.push(Problem {
                    key: key.clone(),
                    message: format!(
                        "slot {} of `{name}` is {off:.3} m from the centre of `{}`, which reaches only {:.3} m: the slot is off its object; move it in",
                        k + 1,
                        fixed.name,
                        fixed.surface.footprint
                    ),
                    certain: true,
                });
            }
        }
        if !position.stacked {
            out.extend(overlaps(model, machine, p, &shapes, &key));
        }
        out.extend(out_of_reach(model, machine, p, &key));
    }
    out
}

/// Pairs of entities some state puts on set `p` that overlap in two of its slots.
fn overlaps(
    model: &SceneModel,
    machine: &Smsl,
    p: usize,
    shapes: &[Vec<(Pose, SharedShape)>],
    key: &str,
) -> Vec<Problem> {
    let position = &model.positions[p];
    let name = &model.task.positions[p].named.name;
    let mut together = std::collections::BTreeSet::new();
    for state in &machine.states {
        let here = indices(model, &state.placement[p]);
        for (i, &a) in here.iter().enumerate() {
            for &b in &here[i + 1..] {
                together.insert((a.min(b), a.max(b)));
            }
        }
    }
    let mut out = Vec::new();
    for (a, b) in together {
        // The deepest overlap over every pair of slots, either way round.
        let mut worst: Option<(f64, usize, usize)> = None;
        for i in 0..position.slots.len() {
            for j in 0..position.slots.len() {
                if i == j {
                    continue;
                }
                let depth = overlap(
                    &shapes[a],
                    &at_slot(&model.entities[a], position, i),
                    &shapes[b],
                    &at_slot(&model.entities[b], position, j),
                );
                if depth > OVERLAP_TOLERANCE_M && worst.is_none_or(|w| depth > w.0) {
                    worst = Some((depth, i, j));
                }
            }
        }
        if let Some((depth, i, j)) = worst {
            let apart = (position.slots[i] - position.slots[j]).xy().norm();
            out.push(Problem {
                key: key.to_string(),
                message: format!(
                    "`{}` in slot {} and `{}` in slot {} of `{name}` overlap by {:.1} mm (the slots are {apart:.3} m apart, and some state puts both there): space the slots at least {:.3} m apart, or use smaller objects",
                    model.entities[a].name,
                    i + 1,
                    model.entities[b].name,
                    j + 1,
                    depth * 1000.0,
                    apart + depth
                ),
                certain: true,
            });
        }
    }
    out
}

/// The model's indices of entities named in a state.
fn indices(model: &SceneModel, names: &[String]) -> Vec<usize> {
    names
        .iter()
        .filter_map(|n| model.entities.iter().position(|e| &e.name == n))
        .collect()
}

/// Where an entity stands in a slot, in its fixed object's frame: upright,
/// turned like the object and the slot, its body's centre over the slot and its lowest
/// point on it (as [`SceneModel::place`] puts it).
fn at_slot(entity: &EntityModel, position: &PositionModel, k: usize) -> Isometry3<f64> {
    let slot = position.slots[k];
    entity.frame_at(Isometry3::new(
        Vector3::new(slot.x, slot.y, slot.z - entity.bottom_m),
        Vector3::z() * position.yaws[k],
    ))
}

/// How deep two entities at these poses overlap (0 apart or touching).
fn overlap(
    a: &[(Pose, SharedShape)],
    at_a: &Isometry3<f64>,
    b: &[(Pose, SharedShape)],
    at_b: &Isometry3<f64>,
) -> f64 {
    let (at_a, at_b) = (crate::pose::parry_of(at_a), crate::pose::parry_of(at_b));
    let mut deepest: f64 = 0.0;
    for (pa, sa) in a {
        for (pb, sb) in b {
            let contact = parry3d::query::contact(&(at_a * pa), &**sa, &(at_b * pb), &**sb, 0.0);
            if let Ok(Some(c)) = contact {
                deepest = deepest.max(-f64::from(c.dist));
            }
        }
    }
    deepest
}

/// An entity's collision parts as convex shapes in its frame: primitives as
/// they are, a mesh as its convex hull.
fn hull_parts(entity: &EntityModel) -> Vec<(Pose, SharedShape)> {
    entity
        .asset
        .body()
        .collisions
        .iter()
        .filter_map(|part| {
            if let Some((at, shape)) = primitive_shape(part, 1.0) {
                return Some((crate::pose::parry_of(&at), shape));
            }
            let Shape::Mesh(mesh) = &part.shape else {
                return None;
            };
            let points: Vec<Vector> = mesh
                .hull_vertices()
                .iter()
                .map(|v| {
                    let p = part.origin * Point3::from(*v);
                    Vector::new(p.x as f32, p.y as f32, p.z as f32)
                })
                .collect();
            SharedShape::convex_hull(&points).map(|s| (Pose::IDENTITY, s))
        })
        .collect()
}

/// Spawn poses sampled per slot for the reach check: a grid over the spawn
/// area (inset by the footprint, as spawning does) at both ends and the
/// middle of the yaw range.
const REACH_GRID: usize = 5;

/// Slots of `p` the arm cannot reach from above, at the height of the
/// highest stack a state puts there (a set's tallest entity) and
/// [`APPROACH_M`] above it, for some of
/// the sampled spawns of its fixed object: refused when for all of them (no
/// build gets there), a warning with the share of them otherwise (those
/// scenes' demos fail).
fn out_of_reach(model: &SceneModel, machine: &Smsl, p: usize, key: &str) -> Vec<Problem> {
    let position = &model.positions[p];
    let name = &model.task.positions[p].named.name;
    let fixed = &model.fixed[position.fixed];
    let r = fixed.footprint_m;
    let [[x0, x1], [y0, y1]] = model.spawn;
    let inset = |lo: f64, hi: f64| [lo + r, (hi - r).max(lo + r)];
    let ([xa, xb], [ya, yb]) = (inset(x0, x1), inset(y0, y1));
    let along = |lo: f64, hi: f64, i: usize| lo + (hi - lo) * i as f64 / (REACH_GRID - 1) as f64;
    let yaws = [
        fixed.yaw[0],
        (fixed.yaw[0] + fixed.yaw[1]) / 2.0,
        fixed.yaw[1],
    ];
    let spawns: Vec<(f64, f64, f64)> = (0..REACH_GRID)
        .flat_map(|i| (0..REACH_GRID).map(move |j| (i, j)))
        .flat_map(|(i, j)| yaws.map(|yaw| (along(xa, xb, i), along(ya, yb, j), yaw)))
        .collect();
    // A stack's pieces are on one another; a set's stand side by side.
    let stack_m = machine
        .states
        .iter()
        .map(|s| {
            let heights = indices(model, &s.placement[p])
                .into_iter()
                .map(|e| model.entities[e].height_m);
            if position.stacked {
                heights.sum::<f64>()
            } else {
                heights.fold(0.0, f64::max)
            }
        })
        .fold(0.0, f64::max);
    let mut out = Vec::new();
    for (k, slot) in position.slots.iter().enumerate() {
        let misses: Vec<_> = spawns
            .iter()
            .filter_map(|&(x, y, yaw)| {
                let frame = Isometry3::from_parts(
                    Vector3::new(x, y, -fixed.surface.bottom).into(),
                    nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                );
                let at = frame * Point3::from(*slot);
                [stack_m + APPROACH_M, stack_m]
                    .into_iter()
                    .find_map(|above| {
                        let tip = tip_pose(Vector3::new(at.x, at.y, at.z + above), yaw);
                        inverse(&base_from_tip(&tip))
                            .is_empty()
                            .then_some((x, y, yaw, at, above))
                    })
            })
            .collect();
        let Some(&(x, y, yaw, at, above)) = misses.first() else {
            continue;
        };
        let share = misses.len() as f64 / spawns.len() as f64;
        let how = if misses.len() == spawns.len() {
            "is out of the arm's reach wherever".to_string()
        } else {
            format!(
                "is out of the arm's reach for {:.0}% of the places",
                100.0 * share
            )
        };
        out.push(Problem {
            key: key.to_string(),
            message: format!(
                "slot {} of `{name}` {how} `{}` may spawn (with it at ({x:.2}, {y:.2}) turned {:.0} degrees, the slot is at ({:.2}, {:.2}) and the suction tip cannot get {above:.2} m above it, the top of the highest stack there plus the approach); narrow [scene.spawn] or move the slot in",
                k + 1,
                fixed.name,
                yaw.to_degrees(),
                at.x,
                at.y
            ),
            certain: misses.len() == spawns.len(),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checked(job: &JobFile) -> Vec<Problem> {
        let task = job.compile().expect("compiles");
        let machine = leap_common::smsl::plan(&task).expect("plans");
        let model = SceneModel::new(job, &task).expect("a scene");
        problems(&model, &machine)
    }

    /// The shipped job file `name` with `--set` overrides.
    fn shipped(name: &str, overrides: &[&str]) -> JobFile {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../jobs")
            .join(name);
        let overrides: Vec<String> = overrides.iter().map(|o| o.to_string()).collect();
        JobFile::load(&path, &overrides).expect("loads")
    }

    /// Every job file shipped in `jobs/`: nothing refused (warnings shown).
    #[test]
    fn the_shipped_scenes_pass() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .expect("jobs/")
            .map(|e| {
                e.expect("an entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned()
            })
            .filter(|n| n.ends_with(".toml"))
            .collect();
        names.sort();
        assert!(names.len() >= 8, "{names:?}");
        for name in names {
            let job = shipped(&name, &[]);
            if job.spec.scene.is_none() {
                continue;
            }
            let found = checked(&job);
            for p in &found {
                eprintln!("{name}: {}", p.message);
            }
            assert!(found.iter().all(|p| !p.certain), "{name}: {found:#?}");
        }
    }

    fn river(overrides: &[&str]) -> JobFile {
        shipped("river.toml", overrides)
    }

    fn refusal(job: &JobFile) -> String {
        match judge(job, checked(job)) {
            Err(e) => e.to_string(),
            Ok(found) => panic!("not refused: {found:#?}"),
        }
    }

    #[test]
    fn neighbours_that_overlap_in_a_set_are_refused_with_the_spacing_they_need() {
        // The boat's two slots 2 cm apart: the tokens there are wider.
        let why = refusal(&river(&[
            "scene.positions.boat.slots=[[0.01, 0.0, 0.01], [-0.01, 0.0, 0.01]]",
        ]));
        assert!(why.contains("of `boat` overlap by"), "{why}");
        assert!(why.contains("the slots are 0.020 m apart"), "{why}");
        assert!(why.contains("space the slots at least"), "{why}");
        assert!(
            why.contains("scene.positions.boat.slots"),
            "the line: {why}"
        );
        assert!(why.contains("check = \"warn\""), "{why}");
    }

    #[test]
    fn a_slot_off_its_object_is_refused() {
        let why = refusal(&river(&[
            "scene.positions.boat.slots=[[0.3, 0.0, 0.01], [-0.03, 0.0, 0.01]]",
        ]));
        assert!(
            why.contains("slot 1 of `boat` is 0.300 m from the centre of `boat`"),
            "{why}"
        );
        assert!(why.contains("the slot is off its object"), "{why}");
    }

    #[test]
    fn slots_out_of_reach_are_refused_when_no_spawn_reaches_them_and_warned_of_otherwise() {
        // High above the boat: beyond the arm wherever it spawns.
        let why = refusal(&river(&[
            "scene.positions.boat.slots=[[0.03, 0.0, 0.7], [-0.03, 0.0, 0.7]]",
        ]));
        assert!(
            why.contains("is out of the arm's reach wherever `boat`"),
            "{why}"
        );
        assert!(why.contains("narrow [scene.spawn]"), "{why}");
        // Lower, reached from part of the area only: built, with a warning.
        let job = river(&["scene.positions.boat.slots=[[0.03, 0.0, 0.2], [-0.03, 0.0, 0.2]]"]);
        let found = checked(&job);
        assert!(
            found
                .iter()
                .any(|p| !p.certain && p.message.contains("% of the places")),
            "{found:#?}"
        );
    }

    #[test]
    fn warn_lets_a_refused_scene_build_and_says_the_same() {
        let job = river(&[
            "scene.positions.boat.slots=[[0.01, 0.0, 0.01], [-0.01, 0.0, 0.01]]",
            "scene.check=\"warn\"",
        ]);
        let found = judge(&job, checked(&job)).expect("warned, not refused");
        assert!(
            found.iter().any(|p| p.message.contains("overlap by")),
            "{found:#?}"
        );
    }
}
