//! PNG encoding benchmark: the images of real observations (the heightmap,
//! colour map and three 640x480 RGB-D views of Hanoi, River and Chess scenes)
//! encoded at each of the png crate's settings; time per observation and bytes.
//! A second table takes the three camera views alone, RGB and depth apart,
//! against the alternatives to a 16-bit depth PNG: the samples raw under zstd
//! (what a `uint16` array column of a zstd Parquet shard would cost), and
//! other row filters per kind of image, and for colour two other lossless
//! codecs that Pillow (so HF `datasets` and LeRobot) decodes: QOI and WebP
//! (lossless; 8-bit only, so depth stays a PNG). Whole images here: a build
//! encodes only what its scene drew over the background (`cargo bench -p
//! leap-worker --bench camera_encoding`).
//! Run: `cargo bench -p leap-sim --bench encode`.

use std::path::Path;
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_sim::encode::{self, Setting};
use leap_sim::render::{self, Observation};
use leap_sim::runner::Simulator;

fn observations(name: &str, n: usize) -> Vec<Observation> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../jobs/{name}.toml"));
    let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
    sim.machine
        .transitions
        .iter()
        .take(n)
        .enumerate()
        .map(|(i, t)| {
            let world = sim.world(&sim.spawn(t.from, i as u64).expect("spawn"));
            render::observe(&sim.model, &world.poses(&sim.model), &world.joints, true)
        })
        .collect()
}

/// Every image of an observation at `compression`: (seconds, bytes).
fn encode_all(obs: &Observation, compression: Setting) -> (f64, usize) {
    use png::{BitDepth, ColorType};
    let started = Instant::now();
    let h = &obs.heightmap;
    let mut bytes = encode::encode(
        h.cols,
        h.rows,
        ColorType::Rgb,
        BitDepth::Eight,
        &h.rgb,
        compression,
    )
    .len();
    let units = encode::depth_units(&h.height, 1e-3);
    bytes += encode::encode(
        h.cols,
        h.rows,
        ColorType::Grayscale,
        BitDepth::Sixteen,
        &units,
        compression,
    )
    .len();
    for (_, image) in &obs.cameras {
        bytes += encode::encode(
            image.width,
            image.height,
            ColorType::Rgb,
            BitDepth::Eight,
            &image.rgb,
            compression,
        )
        .len();
        let units = encode::depth_units(&image.depth, 1e-3);
        bytes += encode::encode(
            image.width,
            image.height,
            ColorType::Grayscale,
            BitDepth::Sixteen,
            &units,
            compression,
        )
        .len();
    }
    (started.elapsed().as_secs_f64(), bytes)
}

/// How the colour views are coded.
#[derive(Clone, Copy)]
enum Colour {
    Png(Setting),
    Qoi,
    /// WebP lossless, the encoder's default parameters.
    Webp,
}

/// The three views of an observation: RGB as `rgb` codes it, depth as a
/// 16-bit PNG at `depth`, or (`None`) raw little-endian samples under zstd at
/// `level`.
fn encode_views(
    obs: &Observation,
    rgb: Colour,
    depth: Option<Setting>,
    level: i32,
) -> (f64, usize) {
    use png::{BitDepth, ColorType};
    let started = Instant::now();
    let mut bytes = 0;
    for (_, image) in &obs.cameras {
        let (w, h) = (image.width, image.height);
        bytes += match rgb {
            Colour::Png(setting) => {
                encode::encode(w, h, ColorType::Rgb, BitDepth::Eight, &image.rgb, setting).len()
            }
            Colour::Qoi => qoi::encode_to_vec(&image.rgb, w as u32, h as u32)
                .expect("qoi")
                .len(),
            Colour::Webp => {
                let mut out = Vec::new();
                image_webp::WebPEncoder::new(&mut out)
                    .encode(&image.rgb, w as u32, h as u32, image_webp::ColorType::Rgb8)
                    .expect("webp");
                out.len()
            }
        };
        let units = encode::depth_units(&image.depth, 1e-3);
        bytes += match depth {
            Some(d) => {
                encode::encode(w, h, ColorType::Grayscale, BitDepth::Sixteen, &units, d).len()
            }
            None => {
                let raw: Vec<u8> = units.iter().flat_map(|u| u.to_le_bytes()).collect();
                zstd::bulk::compress(&raw, level).expect("zstd").len()
            }
        };
    }
    (started.elapsed().as_secs_f64(), bytes)
}

fn views_table() {
    let paeth = Setting::FDEFLATE_PAETH;
    let with = |filter| Setting {
        deflate: png::DeflateCompression::FdeflateUltraFast,
        filter,
    };
    println!();
    println!(
        "{:<7} {:<34} {:>12} {:>12}",
        "task", "three views: rgb / depth", "per demo", "bytes"
    );
    for name in ["hanoi", "river", "chess", "hanoi-ravens"] {
        let obs = observations(name, 20);
        let png = Colour::Png(paeth);
        for (label, rgb, depth, level) in [
            ("png paeth / png paeth (used)", png, Some(paeth), 0),
            ("png paeth / png up", png, Some(with(png::Filter::Up)), 0),
            ("png paeth / png sub", png, Some(with(png::Filter::Sub)), 0),
            (
                "png sub / png up",
                Colour::Png(with(png::Filter::Sub)),
                Some(with(png::Filter::Up)),
                0,
            ),
            ("png paeth / raw u16 + zstd 1", png, None, 1),
            ("png paeth / raw u16 + zstd 3", png, None, 3),
            ("png paeth / raw u16 + zstd -3", png, None, -3),
            ("qoi / png paeth", Colour::Qoi, Some(paeth), 0),
            ("webp lossless / png paeth", Colour::Webp, Some(paeth), 0),
        ] {
            let (mut secs, mut bytes) = (0.0, 0usize);
            for o in &obs {
                let (s, b) = encode_views(o, rgb, depth, level);
                secs += s;
                bytes += b;
            }
            println!(
                "{name:<7} {label:<34} {:>9.2} ms {:>9.0} kB",
                secs / obs.len() as f64 * 1e3,
                bytes as f64 / obs.len() as f64 / 1e3
            );
        }
    }
}

fn main() {
    println!(
        "{:<7} {:<14} {:>12} {:>12} {:>10}",
        "task", "compression", "per demo", "bytes", "vs default"
    );
    for name in ["hanoi", "river", "chess"] {
        let obs = observations(name, 20);
        let mut default = (0.0, 0.0);
        for (label, c) in [
            ("zlib 6", Setting::DEFAULT),
            ("zlib 1", Setting::LEVEL1),
            ("fdeflate", Setting::FDEFLATE_ADAPTIVE),
            ("fdefl paeth", Setting::FDEFLATE_PAETH),
            ("fdefl sub", Setting::FDEFLATE_SUB),
            ("stored", Setting::NONE),
        ] {
            let (mut secs, mut bytes) = (0.0, 0usize);
            for o in &obs {
                let (s, b) = encode_all(o, c);
                secs += s;
                bytes += b;
            }
            let (ms, kb) = (
                secs / obs.len() as f64 * 1e3,
                bytes as f64 / obs.len() as f64 / 1e3,
            );
            if label == "zlib 6" {
                default = (ms, kb);
            }
            println!(
                "{name:<7} {label:<14} {ms:>9.1} ms {kb:>9.0} kB {:>5.1}x time, {:.2}x size{}",
                default.0 / ms,
                kb / default.1,
                if format!("{c:?}") == format!("{:?}", encode::SETTING) {
                    "  <- used"
                } else {
                    ""
                }
            );
        }
    }
    views_table();
}
