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

/// The least drift reported, whatever the tolerance: 1 mm, as the scene
/// check lets neighbours overlap.
pub const LEAST_DRIFT_M: f64 = leap_scene::check::OVERLAP_TOLERANCE_M;

/// Entities of `dict` (a scene of `state`) that, left alone for
/// [`SETTLE_S`], moved farther from their placed pose than half the success
/// tolerance (at least [`LEAST_DRIFT_M`]), or have not come to rest.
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
    // A job's tolerance may be far finer than contacts settle (they sink an
    // entity by micrometres): rolling is what this looks for.
    let limit = (model.tolerance.position_m / 2.0).max(LEAST_DRIFT_M);
    let limit_is = if limit > LEAST_DRIFT_M {
        format!("half the success tolerance ({limit:.3} m)")
    } else {
        format!("{LEAST_DRIFT_M} m (half the success tolerance, at least that)")
    };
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
                    "`{}` placed on `{position}` (state {state_name}) moved {drift:.3} m in the {SETTLE_S} s after it was placed, before the arm touched it{still}, more than {limit_is}: it does not come to rest where it is placed (a round object on a flat surface rolls); give it a flat bottom, or a slot that holds it (a bowl, a rim)",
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

/// States that together put every entity at every place some state of the
/// machine puts it (each position's slot, or level of a stack), taken in the
/// machine's order while they add one, at most `most` of them.
pub fn covering_states(sim: &Simulator, most: usize) -> Vec<StateId> {
    let mut seen = std::collections::BTreeSet::new();
    let mut out = Vec::new();
    for state in &sim.machine.states {
        if out.len() >= most {
            break;
        }
        let mut adds = false;
        for (p, stack) in sim.stacks(state.id).iter().enumerate() {
            for (k, &e) in stack.iter().enumerate() {
                adds |= seen.insert((e, p, k));
            }
        }
        if adds {
            out.push(state.id);
        }
    }
    out
}

/// At most this many states are settled by the check before a build.
pub const SAMPLED_STATES: usize = 64;

/// The part of the check before a build that needs physics: the spawn at
/// `seed` of each covering state ([`covering_states`]) left alone as
/// [`unsettled`] leaves it; the first problem found for each entity (a
/// build's every demo meets the same entity in the same places). Spawns that
/// cannot be made are the static check's to report.
pub fn unsettled_sample(sim: &Simulator, seed: u64) -> Vec<Problem> {
    unsettled_in(sim, &covering_states(sim, SAMPLED_STATES), seed)
}

/// [`unsettled_sample`] over `states`.
pub fn unsettled_in(sim: &Simulator, states: &[StateId], seed: u64) -> Vec<Problem> {
    let mut out: Vec<Problem> = Vec::new();
    for &state in states {
        let Ok(dict) = sim.spawn(state, seed) else {
            continue;
        };
        for p in unsettled(sim, state, &dict) {
            if !out.iter().any(|q| q.key == p.key) {
                out.push(Problem {
                    message: format!("{} (seed {seed})", p.message),
                    ..p
                });
            }
        }
    }
    out
}

/// [`unsettled_sample`] of the scene whose job file and assets `inputs`
/// encode (a coordinator's `SceneFiles`), read from the cache
/// ([`crate::disk_cache`], kind `settled`) where this program settled the
/// same inputs at `seed` before: a rebuild, a resume or a nightly build of
/// an unchanged job does not load and settle its scenes again. `sim` builds
/// the simulator on a miss.
pub fn unsettled_sample_cached<E>(
    inputs: &[u8],
    seed: u64,
    sim: impl FnOnce() -> Result<Simulator, E>,
) -> Result<Vec<Problem>, E> {
    unsettled_sample_in(
        crate::disk_cache::folder("settled").as_deref(),
        inputs,
        seed,
        sim,
    )
}

fn unsettled_sample_in<E>(
    dir: Option<&std::path::Path>,
    inputs: &[u8],
    seed: u64,
    sim: impl FnOnce() -> Result<Simulator, E>,
) -> Result<Vec<Problem>, E> {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    // Another build of the program may settle differently: its stamp is
    // part of the key.
    h.update(format!("settled 1\n{}\n{seed}\n", program_stamp()));
    h.update(inputs);
    let key = leap_common::identity::hex(&h.finalize());
    let file = dir.map(|d| d.join(format!("{key}.json")));
    let cached = file
        .as_ref()
        .and_then(|f| crate::disk_cache::read(f, &key, MAX_CACHED_BYTES))
        .and_then(|json| serde_json::from_str::<Vec<Problem>>(&json).ok());
    if let Some(problems) = cached {
        return Ok(problems);
    }
    let problems = unsettled_sample(&sim()?, seed);
    if let (Some(file), Ok(json)) = (&file, serde_json::to_string(&problems)) {
        // A cache that cannot be written costs time, never a result.
        let _ = crate::disk_cache::write(file, &key, &json);
    }
    Ok(problems)
}

/// At most one problem per entity, each a sentence: far below this.
const MAX_CACHED_BYTES: u64 = 1 << 20;

/// This program's build: its path, size and modification time (a rebuilt
/// binary is another program), cheap to take at every start.
fn program_stamp() -> String {
    let Ok(exe) = std::env::current_exe() else {
        return String::new();
    };
    let Ok(meta) = std::fs::metadata(&exe) else {
        return exe.display().to_string();
    };
    let modified = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    format!("{} {} {modified}", exe.display(), meta.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    fn river() -> Simulator {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let job = leap_common::job_file::JobFile::load(&path, &[]).expect("river loads");
        Simulator::new(&job).expect("river builds")
    }

    fn places(sim: &Simulator, states: &[StateId]) -> BTreeSet<(u8, usize, usize)> {
        states
            .iter()
            .flat_map(|&s| {
                sim.stacks(s)
                    .iter()
                    .enumerate()
                    .flat_map(|(p, stack)| stack.iter().enumerate().map(move |(k, &e)| (e, p, k)))
            })
            .collect()
    }

    #[test]
    fn the_covering_states_put_every_entity_everywhere_the_machine_does() {
        let sim = river();
        let all: Vec<StateId> = sim.machine.states.iter().map(|s| s.id).collect();
        let covering = covering_states(&sim, SAMPLED_STATES);
        assert_eq!(places(&sim, &covering), places(&sim, &all));
        assert!(
            covering.len() < all.len(),
            "{} of {}",
            covering.len(),
            all.len()
        );
        assert_eq!(covering[0], all[0], "the first state always adds");
        // Capped: the first states only.
        assert_eq!(covering_states(&sim, 3), covering[..3].to_vec());
    }

    #[test]
    fn shipped_river_settles_in_every_sampled_scene() {
        assert_eq!(unsettled_sample(&river(), 0), Vec::new());
    }

    #[test]
    fn a_tolerance_finer_than_contacts_settle_is_no_rolling() {
        // Contacts sink an entity by micrometres: not what the check is for.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let fine = ["scene.tolerance.position_m=0.000000001".to_string()];
        let job = leap_common::job_file::JobFile::load(&path, &fine).expect("river loads");
        let sim = Simulator::new(&job).expect("river builds");
        assert_eq!(unsettled_sample(&sim, 0), Vec::new());
    }

    #[test]
    fn a_cached_answer_is_read_back_and_other_inputs_are_settled_again() {
        let dir = tempfile::tempdir().expect("temp dir");
        let dir = Some(dir.path());
        let built = std::cell::Cell::new(0);
        let sim = || -> Result<Simulator, ()> {
            built.set(built.get() + 1);
            Ok(river())
        };
        assert_eq!(unsettled_sample_in(dir, b"river", 0, sim), Ok(Vec::new()));
        assert_eq!(unsettled_sample_in(dir, b"river", 0, sim), Ok(Vec::new()));
        assert_eq!(built.get(), 1, "the second answer came from the cache");
        assert_eq!(unsettled_sample_in(dir, b"river", 1, sim), Ok(Vec::new()));
        assert_eq!(unsettled_sample_in(dir, b"river-2", 0, sim), Ok(Vec::new()));
        assert_eq!(built.get(), 3, "another seed or input is settled again");
    }
}
