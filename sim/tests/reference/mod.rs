//! The renderer as it was before the rasteriser was rewritten (commit 3732c4c,
//! `sim/src/render.rs`), copied verbatim apart from names: the reference the new
//! renderer's images are compared with (`tests/render_reference.rs`) and timed
//! against (`benches/render.rs`). The scene's triangles as they were too (the
//! table as 100 whole boxes), through `Mesh::add_part`, which since only changed
//! the order of a box face's corners (now counter-clockwise from outside, which
//! this rasteriser does not look at). Per triangle: f64 camera transform, near-plane
//! clipping, bounding box; per pixel of the box: three edge functions with a
//! division each, a closure, a perspective-correct depth.

#![allow(dead_code)]

use nalgebra::{Isometry3, Vector3};

use leap_sim::assets::{Part, Shape};
use leap_sim::kinematics::{Joints, world_from_base};
use leap_sim::model::SceneModel;
use leap_sim::pose::PoseDict;
use leap_sim::render::{BOUNDS, Camera, Heightmap, Image, Mesh, PIXEL_M};

/// The table colour.
const TABLE: [f64; 3] = [0.78, 0.76, 0.72];

/// Triangles of the whole scene: table, fixed objects, entities and the arm at `joints`.
pub fn scene_mesh(model: &SceneModel, poses: &PoseDict, joints: &Joints) -> Mesh {
    let mut mesh = Mesh::default();
    // The table as a grid of tiles, so near-plane clipping stays local.
    for i in 0..10 {
        for j in 0..10 {
            let x = -0.5 + 0.2 * i as f64;
            let y = -1.0 + 0.2 * j as f64;
            let tile = Part {
                origin: Isometry3::translation(x + 0.1, y + 0.1, -0.0005),
                shape: Shape::Box([0.2, 0.2, 0.001]),
                color: TABLE,
            };
            mesh.add_part(&Isometry3::identity(), &tile);
        }
    }
    for f in &model.fixed {
        if let Some(p) = poses.get(&f.name) {
            for part in &f.asset.body().visuals {
                mesh.add_part(&p.isometry(), part);
            }
        }
    }
    for e in &model.entities {
        if let Some(p) = poses.get(&e.name) {
            for part in &e.asset.body().visuals {
                mesh.add_part(&p.isometry(), part);
            }
        }
    }
    let links = model.arm.link_poses(joints);
    for (link, pose) in model.arm.links.iter().zip(&links) {
        let world = world_from_base() * pose;
        for part in &link.visuals {
            mesh.add_part(&world, part);
        }
    }
    mesh
}

/// Clips a camera-frame triangle against the near plane (Sutherland-Hodgman).
fn clip_near(tri: [Vector3<f64>; 3], near: f64) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let (a, b) = (tri[i], tri[(i + 1) % 3]);
        let (ina, inb) = (a.z >= near, b.z >= near);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let t = (near - a.z) / (b.z - a.z);
            out.push(a + (b - a) * t);
        }
    }
    out
}

/// Rasterises one screen-space triangle; `visit(index, weights)` gets covered pixels.
fn raster(p: [[f64; 2]; 3], width: usize, height: usize, mut visit: impl FnMut(usize, [f64; 3])) {
    let area =
        (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
    if area.abs() < 1e-12 {
        return;
    }
    let min_x = p
        .iter()
        .map(|v| v[0])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0) as usize;
    let max_x = (p
        .iter()
        .map(|v| v[0])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as isize)
        .clamp(0, width as isize) as usize;
    let min_y = p
        .iter()
        .map(|v| v[1])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0) as usize;
    let max_y = (p
        .iter()
        .map(|v| v[1])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as isize)
        .clamp(0, height as isize) as usize;
    let edge = |a: [f64; 2], b: [f64; 2], x: f64, y: f64| {
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
    };
    for y in min_y..max_y {
        let py = y as f64 + 0.5;
        for x in min_x..max_x {
            let px = x as f64 + 0.5;
            let w0 = edge(p[1], p[2], px, py) / area;
            let w1 = edge(p[2], p[0], px, py) / area;
            let w2 = 1.0 - w0 - w1;
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                visit(y * width + x, [w0, w1, w2]);
            }
        }
    }
}

/// Renders a perspective RGB-D view.
pub fn render_camera(mesh: &Mesh, camera: &Camera) -> Image {
    let (w, h) = (camera.width, camera.height);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![f32::INFINITY; w * h];
    let camera_from_world = camera.world_from_camera.inverse();
    for (tri, color) in mesh.triangles.iter().zip(&mesh.colors) {
        let c = tri.map(|v| (camera_from_world * v).coords);
        if c.iter().all(|v| v.z < camera.z_range[0]) || c.iter().all(|v| v.z > camera.z_range[1]) {
            continue;
        }
        let poly = clip_near(c, camera.z_range[0]);
        for k in 1..poly.len().saturating_sub(1) {
            let verts = [poly[0], poly[k], poly[k + 1]];
            let screen = verts.map(|v| {
                [
                    camera.fx * v.x / v.z + camera.cx,
                    camera.fy * v.y / v.z + camera.cy,
                ]
            });
            let inv_z = verts.map(|v| 1.0 / v.z);
            raster(screen, w, h, |i, b| {
                // Perspective-correct depth: 1/z is linear in screen space.
                let z = (1.0 / (b[0] * inv_z[0] + b[1] * inv_z[1] + b[2] * inv_z[2])) as f32;
                if z < depth[i] {
                    depth[i] = z;
                    rgb[i * 3..i * 3 + 3].copy_from_slice(color);
                }
            });
        }
    }
    for d in &mut depth {
        if !d.is_finite() || f64::from(*d) > camera.z_range[1] {
            *d = 0.0;
        }
    }
    Image {
        width: w,
        height: h,
        rgb,
        depth,
        over: None,
    }
}

/// Renders the orthographic top-down heightmap: highest point wins; geometry above
/// the workspace's z range (the arm at home) is left out, as Ravens does.
pub fn render_heightmap(mesh: &Mesh) -> Heightmap {
    let cols = ((BOUNDS[0][1] - BOUNDS[0][0]) / PIXEL_M).round() as usize;
    let rows = ((BOUNDS[1][1] - BOUNDS[1][0]) / PIXEL_M).round() as usize;
    let mut height = vec![f32::NEG_INFINITY; rows * cols];
    let mut rgb = vec![0u8; rows * cols * 3];
    for (tri, color) in mesh.triangles.iter().zip(&mesh.colors) {
        if tri.iter().all(|v| v.z > BOUNDS[2][1]) {
            continue;
        }
        let screen = tri.map(|v| {
            [
                (v.x - BOUNDS[0][0]) / PIXEL_M,
                (v.y - BOUNDS[1][0]) / PIXEL_M,
            ]
        });
        let z = tri.map(|v| v.z);
        raster(screen, cols, rows, |i, b| {
            let h = b[0] * z[0] + b[1] * z[1] + b[2] * z[2];
            if h <= BOUNDS[2][1] && h as f32 > height[i] {
                height[i] = h as f32;
                rgb[i * 3..i * 3 + 3].copy_from_slice(color);
            }
        });
    }
    for v in &mut height {
        *v = if v.is_finite() {
            (*v - BOUNDS[2][0] as f32).max(0.0)
        } else {
            0.0
        };
    }
    Heightmap {
        rows,
        cols,
        height,
        rgb,
    }
}
