//! The state classifier: reads the symbolic state back from geometry. An entity is
//! at the position whose slot is nearest its body's centre in x and y (within
//! [`CAPTURE_M`]), among the slots not above its lowest point; of slots equally
//! near (to the millimetre: a pyramid's apex over its base's middle), the
//! highest it rests above. A stack is ordered by the height of each entity's
//! lowest point.

use crate::model::{CAPTURE_M, SceneModel};
use crate::pose::PoseDict;

/// A slot more than this above an entity's lowest point cannot hold it.
const ABOVE_M: f64 = 0.01;

/// The position whose slot is nearest to `at` in x/y, if within
/// [`CAPTURE_M`], for an entity whose lowest point is at height `bottom`.
fn nearest_position(
    model: &SceneModel,
    layout: &[nalgebra::Isometry3<f64>],
    at: &nalgebra::Vector3<f64>,
    bottom: f64,
) -> Option<usize> {
    let mut best: Option<((i64, f64, f64), f64, usize)> = None;
    for (p, pos) in model.positions.iter().enumerate() {
        for k in 0..pos.slots.len() {
            let slot = model.slot(layout, p, k).translation.vector;
            let rise = bottom - slot.z;
            if rise < -ABOVE_M {
                continue;
            }
            let d = (slot - at).xy().norm();
            // Nearer to the millimetre first, then the slot it rests least
            // above, then the nearer.
            let score = ((d * 1000.0).round() as i64, rise.abs(), d);
            // Tuples compare in that order.
            if best.is_none_or(|(b, _, _)| score < b) {
                best = Some((score, d, p));
            }
        }
    }
    best.filter(|(_, d, _)| *d <= CAPTURE_M).map(|(_, _, p)| p)
}

/// Per position, the entities seen there bottom to top; `None` if some entity is
/// at no position (fallen off, dropped between slots).
pub fn observe(model: &SceneModel, poses: &PoseDict) -> Option<Vec<Vec<u8>>> {
    let layout = model.layout_of(poses);
    let mut stacks: Vec<Vec<(f64, u8)>> = vec![Vec::new(); model.positions.len()];
    for (i, e) in model.entities.iter().enumerate() {
        let frame = poses.get(&e.name)?.isometry();
        let at = frame.translation.vector;
        let p = nearest_position(model, &layout, &e.body(&frame), at.z + e.bottom_m)?;
        // Ordered by the lowest point, wherever each entity's frame sits.
        stacks[p].push((at.z + e.bottom_m, i as u8));
    }
    Some(
        stacks
            .into_iter()
            .map(|mut s| {
                s.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                s.into_iter().map(|(_, e)| e).collect()
            })
            .collect(),
    )
}

/// The position entity `e` is at (nearest slot within [`CAPTURE_M`]), if any.
pub fn position_of(model: &SceneModel, poses: &PoseDict, e: usize) -> Option<usize> {
    let entity = &model.entities[e];
    let frame = poses.get(&entity.name)?.isometry();
    let bottom = frame.translation.z + entity.bottom_m;
    nearest_position(model, &model.layout_of(poses), &entity.body(&frame), bottom)
}

/// Canonical form for comparison: sets sorted by entity, stacks as they are,
/// and every member of a kind of interchangeable pieces written as its kind's
/// first member (which cross lies where is not part of a state).
pub fn normalize(model: &SceneModel, stacks: &[Vec<u8>]) -> Vec<Vec<u8>> {
    stacks
        .iter()
        .zip(&model.positions)
        .map(|(s, p)| {
            let mut s: Vec<u8> = s.iter().map(|&e| model.task.representative(e)).collect();
            if !p.stacked {
                s.sort_unstable();
            }
            s
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_common::job_file::JobFile;

    /// The pyramid's goal placed as the scene model places it reads back as
    /// itself: the apex over the base's middle square is the apex, and each
    /// base block is not taken for the layer above it.
    #[test]
    fn a_slot_standing_over_another_holds_what_rests_on_its_level() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../jobs/stack-block-pyramid-seq.toml");
        let job = JobFile::load(&path, &[]).expect("loads");
        let task = job.compile().expect("compiles");
        let machine = leap_common::smsl::plan(&task).expect("plans");
        let model = SceneModel::new(&job, &task).expect("a scene");
        let goal = machine.goal_state.expect("a goal");
        let stacks: Vec<Vec<u8>> = machine.states[goal.0 as usize]
            .placement
            .iter()
            .map(|names| {
                names
                    .iter()
                    .map(|n| {
                        model
                            .entities
                            .iter()
                            .position(|e| &e.name == n)
                            .expect("an entity") as u8
                    })
                    .collect()
            })
            .collect();
        let layout = model.random_layout(3).expect("a layout");
        let poses = model.place(&layout, &stacks).expect("placed");
        assert_eq!(observe(&model, &poses), Some(stacks));
    }
}
