//! The camera views' encoding alone (`camera_encoding::encode_camera`: the
//! colour and depth PNGs of one view and their feature statistics), over the
//! views of 16 scenes a task taken in turn, as a build meets them.
//! Run: `cargo bench -p leap-worker --bench camera_encoding`.

use std::path::Path;
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_dataset::stats::Moments;
use leap_sim::render;
use leap_sim::runner::Simulator;
use leap_worker::camera_encoding::encode_camera;

const SCENES: usize = 16;
const ROUNDS: usize = 30;

fn main() {
    println!("task       views  ms per view   kB per view");
    for name in ["river", "chess", "hanoi", "hanoi-ravens"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../jobs/{name}.toml"));
        let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
        let observations: Vec<_> = sim
            .machine
            .transitions
            .iter()
            .take(SCENES)
            .enumerate()
            .map(|(i, t)| {
                let world = sim.world(&sim.spawn(t.from, i as u64).expect("spawn"));
                render::observe(&sim.model, &world.poses(&sim.model), &world.joints, true)
            })
            .collect();
        let (mut rgb, mut depth) = (Moments::default(), Moments::default());
        // One round first: the table views are prepared once per process.
        let mut bytes = 0;
        for o in &observations {
            for (camera, image) in &o.cameras {
                let encoded = encode_camera(camera, image, &mut rgb, &mut depth);
                bytes += encoded.rgb_png.len() + encoded.depth_png.len();
            }
        }
        let views = observations.iter().map(|o| o.cameras.len()).sum::<usize>();
        let started = Instant::now();
        for _ in 0..ROUNDS {
            for o in &observations {
                for (camera, image) in &o.cameras {
                    std::hint::black_box(encode_camera(camera, image, &mut rgb, &mut depth));
                }
            }
        }
        let per_view = started.elapsed().as_secs_f64() / (ROUNDS * views) as f64;
        println!(
            "{name:<12} {views:>4} {:>12.3} {:>13.1}",
            per_view * 1e3,
            bytes as f64 / views as f64 / 1e3
        );
    }
}
