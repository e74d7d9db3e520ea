//! The renderer against the one it replaced (`reference`, the scene's triangles
//! and the rasteriser as of commit 3732c4c): every task, several scenes, the arm at home and reaching low
//! over the table, all three cameras and the heightmap; and depth in millimetres
//! in the PNGs.
//!
//! Tolerance, per image: at most 0.5 % of pixels may differ (coverage, colour, or
//! depth / height by more than 1 mm), and a differing pixel must lie on an edge
//! (a pixel of its 3x3 neighbourhood has another colour or coverage in either
//! image) - rounding decides which of two triangles owns a pixel centre on their
//! common edge or silhouette, and ties between coincident surfaces. Where both
//! renderers cover a pixel with the same colour, depths agree within 1 mm and on
//! average within 1 um (float rounding, f32 versus f64 arithmetic).

mod reference;

use nalgebra::{Isometry3, Point3, Vector3};

use leap_sim::assets::{Part, Shape};
use leap_sim::kinematics::{self, Joints};
use leap_sim::render::{self, BOUNDS, Mesh, PIXEL_M};

mod support;
use support::simulator;

/// At most this share of an image's pixels may differ.
const MAX_DIFFERING: f64 = 0.005;
/// Depth (cameras) or height (heightmap) closer than this is the same, metres.
const DEPTH_TOLERANCE_M: f32 = 1e-3;
/// Mean depth difference allowed over agreeing pixels, metres: f32 resolves
/// 0.1 um at 1-2 m; a shift of a fifth of a pixel already averages 10 um.
const MEAN_DEPTH_TOLERANCE_M: f64 = 1e-6;

/// How two images of one view differ.
#[derive(Debug)]
struct Diff {
    pixels: usize,
    differing: usize,
    off_edge: usize,
    mean_depth_m: f64,
}

/// Compares `new` with `old`: colour per pixel (3 bytes) and depth (0 = nothing).
fn compare(width: usize, height: usize, old: (&[u8], &[f32]), new: (&[u8], &[f32])) -> Diff {
    let n = width * height;
    assert_eq!((old.0.len(), old.1.len()), (3 * n, n));
    assert_eq!((new.0.len(), new.1.len()), (3 * n, n));
    let key = |img: (&[u8], &[f32]), i: usize| {
        (
            [img.0[3 * i], img.0[3 * i + 1], img.0[3 * i + 2]],
            img.1[i] > 0.0,
        )
    };
    let same =
        |i: usize| key(old, i) == key(new, i) && (old.1[i] - new.1[i]).abs() <= DEPTH_TOLERANCE_M;
    let on_edge = |i: usize| {
        let (x, y) = ((i % width) as isize, (i / width) as isize);
        (-1..=1).any(|dy| {
            (-1..=1).any(|dx| {
                let (u, v) = (x + dx, y + dy);
                if u < 0 || v < 0 || u >= width as isize || v >= height as isize {
                    return false;
                }
                let j = v as usize * width + u as usize;
                key(old, j) != key(old, i) || key(new, j) != key(new, i)
            })
        })
    };
    let (mut differing, mut off_edge, mut sum, mut agreeing) = (0, 0, 0.0f64, 0usize);
    for i in 0..n {
        if same(i) {
            if old.1[i] > 0.0 {
                sum += f64::from((old.1[i] - new.1[i]).abs());
                agreeing += 1;
            }
        } else {
            differing += 1;
            off_edge += usize::from(!on_edge(i));
        }
    }
    Diff {
        pixels: n,
        differing,
        off_edge,
        mean_depth_m: sum / agreeing.max(1) as f64,
    }
}

fn check(what: &str, diff: &Diff) {
    eprintln!("{what}: {diff:?}");
    assert!(
        diff.differing as f64 <= MAX_DIFFERING * diff.pixels as f64,
        "{what}: {} of {} pixels differ ({:?})",
        diff.differing,
        diff.pixels,
        diff
    );
    assert_eq!(
        diff.off_edge, 0,
        "{what}: pixels differ off edges: {diff:?}"
    );
    assert!(
        diff.mean_depth_m <= MEAN_DEPTH_TOLERANCE_M,
        "{what}: depth off on average: {diff:?}"
    );
}

/// Renders `old_mesh` with the reference and `mesh` with the renderer and checks
/// that they agree.
fn compare_mesh(what: &str, old_mesh: &Mesh, mesh: &Mesh) {
    for camera in render::ravens_cameras() {
        let old = reference::render_camera(old_mesh, &camera);
        let new = render::render_camera(mesh, &camera);
        assert_eq!((new.width, new.height), (old.width, old.height));
        let diff = compare(
            old.width,
            old.height,
            (&old.rgb, &old.depth),
            (&new.rgb, &new.depth),
        );
        check(&format!("{what} {}", camera.name), &diff);
    }
    let old = reference::render_heightmap(old_mesh);
    let new = render::render_heightmap(mesh);
    assert_eq!((new.rows, new.cols), (old.rows, old.cols));
    let diff = compare(
        old.cols,
        old.rows,
        (&old.rgb, &old.height),
        (&new.rgb, &new.height),
    );
    check(&format!("{what} heightmap"), &diff);
}

/// The arm reaching down to a point over the table (through its suction tip).
fn reaching(home: &Joints, x: f64, y: f64, z: f64) -> Joints {
    let tip = kinematics::tip_pose(Vector3::new(x, y, z), 0.4);
    kinematics::inverse_nearest(&kinematics::base_from_tip(&tip), home).expect("reachable")
}

#[test]
fn new_renderer_matches_the_reference() {
    for name in ["hanoi", "river", "chess"] {
        let sim = simulator(name);
        let transitions = &sim.machine.transitions;
        for k in 0..3 {
            let t = &transitions[k * transitions.len() / 3];
            let seed = 11 * k as u64 + 3;
            let world = sim.world(&sim.spawn(t.from, seed).expect("spawn"));
            let poses = world.poses(&sim.model);
            let home = world.joints;
            let low = reaching(&home, 0.45 + 0.05 * k as f64, -0.15 + 0.15 * k as f64, 0.06);
            let mut maps = Vec::new();
            for (arm, joints) in [("home", home), ("low", low)] {
                let old = reference::scene_mesh(&sim.model, &poses, &joints);
                let mesh = render::scene_mesh(&sim.model, &poses, &joints);
                compare_mesh(
                    &format!("{name} t{} seed {seed} arm {arm}", t.id),
                    &old,
                    &mesh,
                );
                maps.push(render::render_heightmap(&mesh).height);
            }
            // The low arm is in the heightmap (the one at home is above it).
            let moved = maps[0].iter().zip(&maps[1]).filter(|(a, b)| a != b).count();
            assert!(
                moved > maps[0].len() / 100,
                "{name}: the arm moved {moved} pixels"
            );
        }
    }
}

/// A red cube of side `size` on the table tiles at (`x`, `y`), as `scene_mesh` lays the table.
fn block_on_table(x: f64, y: f64, size: f64) -> Mesh {
    let mut mesh = Mesh::default();
    for i in 0..10 {
        for j in 0..10 {
            let tile = Part {
                origin: Isometry3::translation(
                    -0.4 + 0.2 * f64::from(i),
                    -0.9 + 0.2 * f64::from(j),
                    -0.0005,
                ),
                shape: Shape::Box([0.2, 0.2, 0.001]),
                color: [0.78, 0.76, 0.72],
            };
            mesh.add_part(&Isometry3::identity(), &tile);
        }
    }
    mesh.add_part(
        &Isometry3::identity(),
        &Part {
            origin: Isometry3::translation(x, y, size / 2.0),
            shape: Shape::Box([size, size, size]),
            color: [1.0, 0.0, 0.0],
        },
    );
    mesh.closed = true;
    mesh
}

/// Geometry through the near plane: a box around the left camera (seen from
/// inside) and a rod through the front camera's near plane; triangles facing away
/// can then be seen, so culling must stand down, and clipping is exercised.
#[test]
fn near_plane_crossings_match_the_reference() {
    let [front, left, _] = render::ravens_cameras();
    let mut mesh = block_on_table(0.5, 0.1, 0.04);
    let around_left = Part {
        origin: left.world_from_camera * Isometry3::translation(0.0, 0.0, 0.1),
        shape: Shape::Box([0.5, 0.4, 0.3]),
        color: [0.1, 0.6, 0.9],
    };
    let through_front = Part {
        origin: front.world_from_camera * Isometry3::translation(0.05, 0.02, 0.1),
        shape: Shape::Cylinder {
            radius: 0.02,
            length: 0.4,
        },
        color: [0.9, 0.8, 0.1],
    };
    for part in [&around_left, &through_front] {
        mesh.add_part(&Isometry3::identity(), part);
    }
    compare_mesh("near-plane crossings", &mesh, &mesh);
    // The box's inside fills the left view; the rod is in the front view.
    let image = render::render_camera(&mesh, &left);
    let blue = image.rgb.chunks_exact(3).filter(|c| c[2] > c[0]).count();
    assert!(
        blue > image.width * image.height / 2,
        "{blue} pixels of the box"
    );
}

/// Decodes a 16-bit grey PNG.
fn decode_u16(bytes: &[u8]) -> (usize, usize, Vec<u16>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    assert_eq!(
        (info.color_type, info.bit_depth),
        (png::ColorType::Grayscale, png::BitDepth::Sixteen)
    );
    let values = buf[..info.buffer_size()]
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    (info.width as usize, info.height as usize, values)
}

#[test]
fn depth_pngs_are_in_millimetres() {
    let mesh = block_on_table(0.5, 0.1, 0.04);
    compare_mesh("block on table", &mesh, &mesh);
    for camera in render::ravens_cameras() {
        let image = render::render_camera(&mesh, &camera);
        let (w, h, mm) = decode_u16(&render::png_depth(
            image.width,
            image.height,
            &image.depth,
            1e-3,
        ));
        assert_eq!((w, h), (640, 480));
        let camera_from_world = camera.world_from_camera.inverse();
        // The block's top centre, and a point of the table beside it.
        for (what, world) in [
            ("block top", Point3::new(0.5, 0.1, 0.04)),
            ("table", Point3::new(0.4, -0.2, 0.0)),
        ] {
            let p = camera_from_world * world;
            let (u, v) = (
                camera.fx * p.x / p.z + camera.cx,
                camera.fy * p.y / p.z + camera.cy,
            );
            let (u, v) = (u.floor() as usize, v.floor() as usize);
            // The exact depth at that pixel's centre: its ray meets the surface's plane.
            let ray = Vector3::new(
                (u as f64 + 0.5 - camera.cx) / camera.fx,
                (v as f64 + 0.5 - camera.cy) / camera.fy,
                1.0,
            );
            let up = camera_from_world * Vector3::z();
            let z = up.dot(&p.coords) / up.dot(&ray);
            let got = mm[v * w + u];
            assert!(
                (f64::from(got) - z * 1e3).abs() <= 0.5 + 1e-6,
                "{} {what}: {got} mm in the PNG, {:.2} mm expected",
                camera.name,
                z * 1e3
            );
            assert!((400..2000).contains(&got), "{} {what}: {got}", camera.name);
        }
    }
    let map = render::render_heightmap(&mesh);
    let (w, _, mm) = decode_u16(&render::png_depth(map.cols, map.rows, &map.height, 1e-3));
    let at = |x: f64, y: f64| {
        mm[((y - BOUNDS[1][0]) / PIXEL_M) as usize * w + ((x - BOUNDS[0][0]) / PIXEL_M) as usize]
    };
    assert_eq!(at(0.5, 0.1), 40, "the block's top, mm above the table");
    assert_eq!(at(0.4, -0.2), 0, "the table");
}

/// A camera starts from its cached view of the background (the table, with
/// the arm when at home): the same pixels, bit for bit, as drawing it with
/// everything else (every task, mesh assets too).
#[test]
fn the_cached_table_gives_the_same_pixels() {
    for name in ["hanoi", "river", "chess", "hanoi-ravens"] {
        let sim = simulator(name);
        let t = &sim.machine.transitions[1];
        let world = sim.world(&sim.spawn(t.from, 5).expect("spawn"));
        let poses = world.poses(&sim.model);
        let home = world.joints;
        let low = reaching(&home, 0.5, 0.05, 0.06);
        let mut backgrounds = Vec::new();
        for joints in [home, low] {
            let cached = render::scene_mesh(&sim.model, &poses, &joints);
            assert!(cached.background > 0);
            backgrounds.push(cached.background);
            let plain = Mesh {
                background: 0,
                ..cached.clone()
            };
            for camera in render::ravens_cameras() {
                // Twice: the first draws the cache, the second reads it.
                for _ in 0..2 {
                    let a = render::render_camera(&cached, &camera);
                    let b = render::render_camera(&plain, &camera);
                    assert!(a == b, "{name}: {} view differs", camera.name);
                }
            }
        }
        // The arm joins the table at home only: elsewhere it moves from scene to scene.
        assert!(backgrounds[0] > backgrounds[1], "{name}: {backgrounds:?}");
    }
}

/// An image rendered into again and again over the cached table (as a worker
/// does) puts back only the pixels its last scene drew, so it must end up as a
/// fresh render would; and outside its overlay's spans it is the bare table.
#[test]
fn an_image_drawn_into_again_matches_a_fresh_one() {
    let sim = simulator("river");
    let camera = &render::ravens_cameras()[0];
    let mut kept = render::Image::default();
    let mut scenes = 0;
    for t in sim.machine.transitions.iter().take(6) {
        let world = sim.world(&sim.spawn(t.from, 3).expect("spawn"));
        let poses = world.poses(&sim.model);
        let home = world.joints;
        for joints in [home, reaching(&home, 0.45, -0.1, 0.05)] {
            let mesh = render::scene_mesh(&sim.model, &poses, &joints);
            render::render_camera_into(&mesh, camera, &mut kept);
            let plain = Mesh {
                background: 0,
                ..mesh.clone()
            };
            assert!(
                kept == render::render_camera(&plain, camera),
                "scene {scenes}"
            );
            let over = kept.over.as_ref().expect("drawn over the table");
            let w = kept.width;
            for (y, &[x0, x1]) in over.spans.iter().enumerate() {
                for x in (0..x0).chain(x1.max(x0)..w) {
                    let i = y * w + x;
                    assert_eq!(
                        kept.rgb[3 * i..3 * i + 3],
                        over.background.rgb[3 * i..3 * i + 3]
                    );
                    assert_eq!(kept.depth[i].to_bits(), over.background.depth[i].to_bits());
                }
            }
            scenes += 1;
        }
    }
    assert_eq!(scenes, 12);
}
