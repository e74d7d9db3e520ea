//! A camera view into its row's PNGs and the feature statistics, at the cost
//! of what the scene drew over its background.
//!
//! Every view of a build is its camera's view of the scene's background (the
//! bare table and the arm at home) with the rest drawn over some spans of rows
//! (`render::Image::over`, a few percent of the pixels). The background's view
//! is prepared once per process (its depth in millimetres, its Paeth-filtered
//! rows and their DEFLATE code, its statistics backdrop); each image then
//! converts, filters, codes and sums only its spans
//! (`leap_sim::deflate_rows`). The bytes and statistics are those of encoding
//! the whole image (tested against it below).

use std::sync::{Arc, Mutex, MutexGuard};

use leap_dataset::schema::CameraImages;
use leap_dataset::stats::{Backdrop, Moments};
use leap_sim::deflate_rows::CodedRows;
use leap_sim::encode;
use leap_sim::render::{BackgroundImage, Image};

/// One camera's view of a background, prepared for the images drawn over it.
struct Prepared {
    background: Arc<BackgroundImage>,
    depth_mm: Vec<u16>,
    depth_be: Vec<u8>,
    rgb_rows: CodedRows,
    depth_rows: CodedRows,
    rgb_backdrop: Backdrop<u8>,
    depth_backdrop: Backdrop<u16>,
    /// Working copies of the background's depth, each equal to it but for the
    /// spans of the image it last held: an image writes its spans into one and
    /// puts the background back where the last one drew, instead of copying the
    /// whole view (two copies and fresh pages cost more than its spans' work).
    scratch: Mutex<Vec<DepthScratch>>,
}

/// A view's depth in millimetres and as a PNG's bytes, the background's outside `spans`.
struct DepthScratch {
    mm: Vec<u16>,
    be: Vec<u8>,
    spans: Vec<[usize; 2]>,
}

/// Prepared background views, shared by a process's encoding threads.
static PREPARED: Mutex<Vec<Arc<Prepared>>> = Mutex::new(Vec::new());

/// The lock's contents even if a thread panicked holding it: both locks here
/// guard caches whose every state is usable.
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|e| e.into_inner())
}

fn prepared(background: &Arc<BackgroundImage>, width: usize) -> Arc<Prepared> {
    let mut cache = lock(&PREPARED);
    if let Some(found) = cache
        .iter()
        .find(|p| Arc::ptr_eq(&p.background, background))
    {
        return Arc::clone(found);
    }
    // A view no renderer holds any more (its thread ended) is not asked for again.
    cache.retain(|p| Arc::strong_count(&p.background) > 1);
    let depth_mm = encode::units(&background.depth, 1e-3);
    let depth_be = encode::big_endian(&depth_mm);
    let entry = Arc::new(Prepared {
        background: Arc::clone(background),
        rgb_rows: encode::coded_base(width, 3, &background.rgb),
        depth_rows: encode::coded_base(width, 2, &depth_be),
        depth_be,
        rgb_backdrop: Backdrop::new(&background.rgb, width, 3),
        depth_backdrop: Backdrop::new(&depth_mm, width, 1),
        depth_mm,
        scratch: Mutex::new(Vec::new()),
    });
    cache.push(Arc::clone(&entry));
    entry
}

/// The PNGs of camera `name`'s `image`, its colour and depth (in millimetres)
/// added to `rgb_stats` and `depth_stats`.
pub fn encode_camera(
    name: &str,
    image: &Image,
    rgb_stats: &mut Moments,
    depth_stats: &mut Moments,
) -> CameraImages {
    encode_camera_with(name, image, rgb_stats, Some(depth_stats), true)
}

/// [`encode_camera`], the colour PNG left empty unless `colour_png` (a
/// trajectory's colour frames may go to a video instead) and the depth PNG
/// without `depth_stats` (a trajectory without depth frames).
pub fn encode_camera_with(
    name: &str,
    image: &Image,
    rgb_stats: &mut Moments,
    depth_stats: Option<&mut Moments>,
    colour_png: bool,
) -> CameraImages {
    let (w, h) = (image.width, image.height);
    let Some(over) = image.over.as_ref().filter(|o| o.spans.len() == h && w > 0) else {
        rgb_stats.add_image(&image.rgb, 3, 1.0 / 255.0);
        let depth_png = depth_stats.map_or_else(Vec::new, |stats| {
            let depth = encode::units(&image.depth, 1e-3);
            stats.add_image(&depth, 1, 1.0);
            encode::png_units(w, h, &depth)
        });
        return CameraImages {
            name: name.to_string(),
            rgb_png: if colour_png {
                encode::png_rgb(w, h, &image.rgb)
            } else {
                Vec::new()
            },
            depth_png,
        };
    };
    let view = prepared(&over.background, w);
    rgb_stats.add_image_over(&image.rgb, &over.spans, &view.rgb_backdrop, 1.0 / 255.0);
    CameraImages {
        name: name.to_string(),
        rgb_png: if colour_png {
            encode::png_rgb_over(w, &image.rgb, &view.rgb_rows, &over.spans)
        } else {
            Vec::new()
        },
        depth_png: depth_stats.map_or_else(Vec::new, |stats| {
            depth_png_over(&view, w, &image.depth, &over.spans, stats)
        }),
    }
}

/// The depth PNG of an image `w` pixels wide drawn over `view` in `spans`,
/// its millimetres added to `stats`.
fn depth_png_over(
    view: &Prepared,
    w: usize,
    metres: &[f32],
    spans: &[[usize; 2]],
    stats: &mut Moments,
) -> Vec<u8> {
    let taken = lock(&view.scratch).pop();
    let mut scratch = taken.unwrap_or_else(|| DepthScratch {
        mm: view.depth_mm.clone(),
        be: view.depth_be.clone(),
        spans: Vec::new(),
    });
    let DepthScratch {
        mm: depth,
        be: depth_be,
        spans: drawn,
    } = &mut scratch;
    // The background back where the last image drew, then this image's spans.
    for (y, &[x0, x1]) in drawn.iter().enumerate() {
        let (i0, i1) = (y * w + x0, y * w + x1.max(x0));
        depth[i0..i1].copy_from_slice(&view.depth_mm[i0..i1]);
        depth_be[2 * i0..2 * i1].copy_from_slice(&view.depth_be[2 * i0..2 * i1]);
    }
    drawn.clear();
    drawn.extend_from_slice(spans);
    for (y, &[x0, x1]) in spans.iter().enumerate() {
        let (i0, i1) = (y * w + x0, y * w + x1.max(x0));
        encode::units_into(&metres[i0..i1], 1e-3, &mut depth[i0..i1]);
        for (out, v) in depth_be[2 * i0..2 * i1]
            .chunks_exact_mut(2)
            .zip(&depth[i0..i1])
        {
            out.copy_from_slice(&v.to_be_bytes());
        }
    }
    stats.add_image_over(depth, spans, &view.depth_backdrop, 1.0);
    let png = encode::png_bytes_over(w, depth_be, &view.depth_rows, spans);
    lock(&view.scratch).push(scratch);
    png
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_common::job_file::JobFile;
    use leap_sim::render;
    use leap_sim::runner::Simulator;

    /// Views drawn over their background encode to the bytes and statistics of the
    /// same views encoded whole (their overlay dropped), scene after scene.
    #[test]
    fn views_over_the_table_encode_as_whole_images() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml");
        let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
        let mut observation = render::Observation::default();
        let (mut fast, mut whole) = (
            [Moments::default(), Moments::default()],
            [Moments::default(), Moments::default()],
        );
        for t in sim.machine.transitions.iter().take(4) {
            let world = sim.world(&sim.spawn(t.from, 1).expect("spawn"));
            let poses = world.poses(&sim.model);
            render::observe_into(&sim.model, &poses, &world.joints, true, &mut observation);
            for (name, image) in &observation.cameras {
                assert!(image.over.is_some(), "drawn over the background");
                let [r, d] = &mut fast;
                let a = encode_camera(name, image, r, d);
                let plain = Image {
                    over: None,
                    ..image.clone()
                };
                let [r, d] = &mut whole;
                let b = encode_camera(name, &plain, r, d);
                assert_eq!(a, b, "{name}");
            }
        }
        assert_eq!(fast, whole);
        assert_eq!(fast[0].frames, 12);
    }

    /// Without depth, a view drawn over its background gives the colour PNG
    /// and statistics of the whole image, no depth PNG, and no depth work
    /// left behind for the next view that has depth.
    #[test]
    fn views_without_depth_encode_their_colour_as_whole_images() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let sim = Simulator::new(&JobFile::load(&path, &[]).expect("job")).expect("simulator");
        let mut observation = render::Observation::default();
        let (mut fast, mut whole) = (Moments::default(), Moments::default());
        for (k, t) in sim.machine.transitions.iter().take(3).enumerate() {
            let world = sim.world(&sim.spawn(t.from, k as u64).expect("spawn"));
            let poses = world.poses(&sim.model);
            render::observe_into(&sim.model, &poses, &world.joints, true, &mut observation);
            for (name, image) in &observation.cameras {
                assert!(image.over.is_some(), "drawn over the background");
                let a = encode_camera_with(name, image, &mut fast, None, true);
                let plain = Image {
                    over: None,
                    ..image.clone()
                };
                let b = encode_camera_with(name, &plain, &mut whole, None, true);
                assert!(a.depth_png.is_empty() && b.depth_png.is_empty());
                assert_eq!(a.rgb_png, b.rgb_png, "{name}");
                assert_eq!(
                    a.rgb_png,
                    encode::png_rgb(image.width, image.height, &image.rgb)
                );
                // With depth after views without it: the whole image's bytes.
                let (mut r, mut d) = (Moments::default(), Moments::default());
                let with_depth = encode_camera(name, image, &mut r, &mut d);
                let (mut r2, mut d2) = (Moments::default(), Moments::default());
                assert_eq!(with_depth, encode_camera(name, &plain, &mut r2, &mut d2));
                assert_eq!((r, d), (r2, d2));
            }
        }
        assert_eq!(fast, whole);
        assert_eq!(fast.frames, 9);
    }
}
