//! H.264 encoding of trajectory frames: the front camera's colour frames of
//! recorded River demos at the default 256x192 and 10 fps, encoded an
//! episode per encoder (as a trajectory build does) at the pinned settings
//! and at others; per frame the time, the bytes, and the quality (PSNR of
//! OpenH264's own decoding against the rendered frame).
//! Run: `cargo bench -p leap-sim --bench h264` (`LEAP_BENCH_DEMOS`, default 12).

use std::path::Path;
use std::time::Instant;

use leap_common::ids::TransitionId;
use leap_common::job_file::JobFile;
use leap_sim::h264::{Complexity, EpisodeVideo, Settings};
use leap_sim::render;
use leap_sim::runner::Simulator;

const SIZE: (usize, usize) = (256, 192);
const FPS: u32 = 10;

/// Every demo's front-camera frames, RGB8.
fn episodes(n: usize) -> Vec<Vec<Vec<u8>>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
    let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
    let cameras = render::ravens_cameras_at(SIZE.0, SIZE.1);
    let mut views = Vec::new();
    (0..n)
        .map(|k| {
            let t = k % sim.machine.transitions.len();
            let start = sim
                .spawn(sim.machine.transitions[t].from, k as u64)
                .expect("spawn");
            let world = sim.world(&start);
            let (_, frames) = sim
                .execute_recorded(TransitionId(t as u32), world, u64::from(480 / FPS), true)
                .expect("demo");
            frames
                .iter()
                .map(|f| {
                    let poses = f.poses(&sim.model, &start);
                    render::views_into(&sim.model, &poses, &f.joints, &cameras[..1], &mut views);
                    views[0].1.rgb.clone()
                })
                .collect()
        })
        .collect()
}

fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (255.0f64.powi(2) / mse.max(1e-9)).log10()
}

fn main() {
    let n = std::env::var("LEAP_BENCH_DEMOS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12);
    let episodes = episodes(n);
    let frames: usize = episodes.iter().map(Vec::len).sum();
    println!(
        "{n} River demos, {frames} front-camera frames at {}x{}, {FPS} fps",
        SIZE.0, SIZE.1
    );
    println!(
        "{:<34} {:>9} {:>10} {:>9}",
        "settings", "ms/frame", "bytes/fr", "PSNR dB"
    );
    let variants = [
        ("pinned (g 2, low, no analysis)", Settings::PINNED),
        (
            "g 2, medium, analysis (defaults)",
            Settings {
                complexity: Complexity::Medium,
                analysis: true,
                ..Settings::PINNED
            },
        ),
        (
            "g 2, low, analysis",
            Settings {
                analysis: true,
                ..Settings::PINNED
            },
        ),
        (
            "g 10, medium, analysis",
            Settings {
                keyframe_interval: 10,
                complexity: Complexity::Medium,
                analysis: true,
            },
        ),
        (
            "g 10, low, no analysis",
            Settings {
                keyframe_interval: 10,
                complexity: Complexity::Low,
                analysis: false,
            },
        ),
    ];
    for (name, settings) in variants {
        let mut seconds = 0.0;
        let mut bytes = 0usize;
        let mut quality = 0.0;
        for episode in &episodes {
            let mut video = EpisodeVideo::with(SIZE.0, SIZE.1, FPS, settings).expect("encoder");
            let started = Instant::now();
            let units: Vec<Vec<u8>> = episode
                .iter()
                .map(|rgb| video.encode(rgb).expect("frame"))
                .collect();
            seconds += started.elapsed().as_secs_f64();
            bytes += units.iter().map(Vec::len).sum::<usize>();
            let mut decoder = openh264::decoder::Decoder::new().expect("decoder");
            let mut rgb = vec![0u8; SIZE.0 * SIZE.1 * 3];
            for (unit, original) in units.iter().zip(episode) {
                let yuv = decoder
                    .decode(unit)
                    .expect("decodes")
                    .expect("a picture per frame");
                yuv.write_rgb8(&mut rgb);
                quality += psnr(&rgb, original);
            }
        }
        println!(
            "{name:<34} {:>9.2} {:>10.0} {:>9.1}",
            seconds * 1e3 / frames as f64,
            bytes as f64 / frames as f64,
            quality / frames as f64
        );
    }
}
