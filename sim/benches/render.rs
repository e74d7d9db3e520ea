//! Rendering benchmark: the three RealSense views and the heightmap of Hanoi,
//! River and Chess scenes, timed separately, the new renderer against the one it
//! replaced (`tests/reference`), one core; and whole observations (scene mesh,
//! three views, heightmap), fresh (`observe`) or into kept buffers (`observe_into`). Target: three 640x480 views <= 6 ms.
//! `table` is the three views with the table drawn in every frame, as before
//! each camera kept its view of it, and `3cams new` starts from that copy;
//! both into kept images (the other columns allocate theirs).
//! Run: `cargo bench -p leap-sim --bench render` (`LEAP_BENCH_SCENES`, default 8
//! scenes a task; `LEAP_BENCH_REPEATS`, default 10 calls a scene, the fastest
//! kept; `LEAP_BENCH_TASKS`, default hanoi,river,chess,hanoi-ravens).

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_sim::render;
use leap_sim::runner::Simulator;

#[path = "../tests/reference/mod.rs"]
mod reference;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Milliseconds per call of `f`, for each item the fastest of `repeats` calls
/// (the least disturbed by other processes sharing the cores), averaged over items.
fn time<T>(items: &[T], repeats: usize, mut f: impl FnMut(&T)) -> f64 {
    let total: f64 = items
        .iter()
        .map(|item| {
            (0..repeats)
                .map(|_| {
                    let t = Instant::now();
                    f(item);
                    t.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    total * 1e3 / items.len() as f64
}

fn main() {
    let scenes = env("LEAP_BENCH_SCENES", 8);
    let repeats = env("LEAP_BENCH_REPEATS", 10);
    println!(
        "{:<12} {:>9} {:>6} | {:>9} {:>9} {:>9} {:>6} | {:>9} {:>9} {:>6} | {:>8} {:>8} {:>8}",
        "task",
        "tris o/n",
        "scenes",
        "3cams old",
        "table",
        "3cams new",
        "ratio",
        "hmap old",
        "hmap new",
        "ratio",
        "mesh",
        "observe",
        "reusing"
    );
    let cameras = render::ravens_cameras();
    let tasks = std::env::var("LEAP_BENCH_TASKS")
        .unwrap_or_else(|_| "hanoi,river,chess,hanoi-ravens".into());
    for name in tasks.split(',') {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../jobs/{name}.toml"));
        let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
        let inputs: Vec<_> = sim
            .machine
            .transitions
            .iter()
            .take(scenes)
            .enumerate()
            .map(|(i, t)| {
                let world = sim.world(&sim.spawn(t.from, i as u64).expect("spawn"));
                (world.poses(&sim.model), world.joints)
            })
            .collect();
        let old_meshes: Vec<_> = inputs
            .iter()
            .map(|(poses, joints)| reference::scene_mesh(&sim.model, poses, joints))
            .collect();
        let meshes: Vec<_> = inputs
            .iter()
            .map(|(poses, joints)| render::scene_mesh(&sim.model, poses, joints))
            .collect();
        let mesh_ms = time(&inputs, repeats, |(poses, joints)| {
            black_box(render::scene_mesh(&sim.model, poses, joints));
        });
        // The three images live together, as in an observation.
        let cams_old = time(&old_meshes, repeats, |m| {
            black_box(cameras.each_ref().map(|c| reference::render_camera(m, c)));
        });
        let drawn: Vec<render::Mesh> = meshes
            .iter()
            .map(|m| render::Mesh {
                background: 0,
                ..m.clone()
            })
            .collect();
        // Both into kept images (a build's shard job keeps its buffers), so
        // that only the drawing differs.
        let mut images: [render::Image; 3] = Default::default();
        let mut into = |m: &render::Mesh| {
            for (c, image) in cameras.iter().zip(images.iter_mut()) {
                render::render_camera_into(m, c, image);
            }
            black_box(&images);
        };
        let cams_drawn = time(&drawn, repeats, &mut into);
        let cams_new = time(&meshes, repeats, &mut into);
        let hmap_old = time(&old_meshes, repeats, |m| {
            black_box(reference::render_heightmap(m));
        });
        let hmap_new = time(&meshes, repeats, |m| {
            black_box(render::render_heightmap(m));
        });
        let observe = time(&inputs, repeats, |(poses, joints)| {
            black_box(render::observe(&sim.model, poses, joints, true));
        });
        // One observation's buffers reused, as a caller keeping one would.
        let mut kept = render::Observation::default();
        let observe_into = time(&inputs, repeats, |(poses, joints)| {
            render::observe_into(&sim.model, poses, joints, true, &mut kept);
            black_box(&kept);
        });
        let tris =
            |m: &[render::Mesh]| m.iter().map(|m| m.triangles.len()).sum::<usize>() / m.len();
        println!(
            "{:<12} {:>9} {:>6} | {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>5.1}x | {:>6.2} ms {:>6.2} ms {:>5.1}x | {:>5.2} ms {:>5.2} ms {:>5.2} ms",
            name,
            format!("{}/{}", tris(&old_meshes), tris(&meshes)),
            meshes.len(),
            cams_old,
            cams_drawn,
            cams_new,
            cams_old / cams_new,
            hmap_old,
            hmap_new,
            hmap_old / hmap_new,
            mesh_ms,
            observe,
            observe_into
        );
    }
}
