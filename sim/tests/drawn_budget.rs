//! Meshes drawn at the scene's triangle budget (`[scene] drawn_triangles`):
//! River with the human as a 19,800-face ball, red above and blue below, drawn
//! at the default budget (1,000) and in full. The three camera views agree where the
//! ball is (colour and depth), the drawn scene has at most the budget's
//! triangles for it, and collision is the mesh as loaded.

use std::path::Path;

use leap_common::job_file::JobFile;
use leap_sim::render::{self, Image};
use leap_sim::runner::Simulator;

fn simulator(job: &Path, set: &[&str]) -> Simulator {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    Simulator::new(&JobFile::load(job, &set).expect("job loads")).expect("simulator builds")
}

/// Pixels whose colour differs by more than 24 in some channel, or whose
/// depth differs by more than 2 mm, in `mask` (all where `None`).
fn differing(a: &Image, b: &Image, mask: Option<&[bool]>) -> (usize, Vec<bool>) {
    let mut out = vec![false; a.depth.len()];
    for (k, o) in out.iter_mut().enumerate() {
        let colour = (0..3).any(|c| a.rgb[3 * k + c].abs_diff(b.rgb[3 * k + c]) > 24);
        let depth = (a.depth[k] - b.depth[k]).abs() > 2e-3;
        *o = (colour || depth) && mask.is_none_or(|m| m[k]);
    }
    (out.iter().filter(|&&d| d).count(), out)
}

#[test]
fn a_high_poly_ball_drawn_at_the_budget_looks_as_drawn_in_full() {
    let dir = tempfile::tempdir().expect("temp dir");
    let job = leap_fixtures::mesh::river_with_a_ball(dir.path());
    let budget = simulator(&job, &[]);
    let full = simulator(&job, &["scene.drawn_triangles=1000000"]);
    let human = budget
        .model
        .entities
        .iter()
        .position(|e| e.name == "human")
        .expect("human");
    let loaded = budget.model.entities[human].asset.body().visuals[0].clone();
    let leap_sim::assets::Shape::Mesh(m) = &loaded.shape else {
        panic!("a mesh")
    };
    assert_eq!(m.triangles.len(), 19_800);

    let joints = budget.model.home_joints();
    let cameras = render::ravens_cameras();
    let (mut ball_pixels, mut off) = (0, 0);
    for seed in 0..3 {
        let poses = budget
            .spawn(budget.machine.initial_state, seed)
            .expect("spawns");
        let drawn = render::scene_mesh(&budget.model, &poses, &joints);
        let whole = render::scene_mesh(&full.model, &poses, &joints);
        let saved = whole.triangles.len() - drawn.triangles.len();
        assert!(
            saved >= 19_800 - leap_sim::model::DEFAULT_DRAWN_TRIANGLES as usize,
            "the ball drawn within the default budget: {saved} fewer"
        );
        let mut without = poses.clone();
        without.remove("human");
        let empty = render::scene_mesh(&budget.model, &without, &joints);
        for camera in &cameras {
            let (a, b) = (
                render::render_camera(&drawn, camera),
                render::render_camera(&whole, camera),
            );
            let (n, ball) = differing(&b, &render::render_camera(&empty, camera), None);
            let (d, _) = differing(&a, &b, Some(&ball));
            ball_pixels += n;
            off += d;
        }
    }
    assert!(
        ball_pixels > 1_000,
        "the ball is seen: {ball_pixels} pixels"
    );
    let share = off as f64 / ball_pixels as f64;
    println!(
        "{off} of {ball_pixels} ball pixels differ ({:.2}%)",
        100.0 * share
    );
    assert!(
        share <= 0.05,
        "{:.2}% of the ball's pixels differ",
        100.0 * share
    );

    // Collision reads the mesh as loaded, whatever the budget: a move of the
    // ball runs step for step alike.
    let t = budget
        .machine
        .transitions
        .iter()
        .find(|t| t.goal.contains("human"))
        .expect("a move of the human");
    let dict = budget.spawn(t.from, 0).expect("spawns");
    let (a, b) = (
        budget.run_transition(t.id, &dict).expect("runs"),
        full.run_transition(t.id, &dict).expect("runs"),
    );
    assert_eq!((a.sim_steps, &a.poses), (b.sim_steps, &b.poses));
}
