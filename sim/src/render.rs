//! CPU rendering: the scene as triangles ([`scene_mesh`]), rasterised with a depth
//! buffer into the three Ravens RealSense views ([`render_camera`]) and, with an
//! orthographic top-down projection, into the heightmap and colour map the
//! Transporter consumes ([`render_heightmap`]). PNG export for both (through
//! [`crate::encode`]).
//!
//! Rasterising (rather than ray casting every pixel, ~150 ms a view) keeps three
//! 640x480 views within a few milliseconds each.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use leap_scene::assets::{Part, Rgb, Shape};
use leap_scene::kinematics::{Joints, world_from_base};
use leap_scene::model::SceneModel;
use leap_scene::pose::PoseDict;

/// Triangles in world coordinates with one colour each.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertices, three per triangle.
    pub triangles: Vec<[Point3<f64>; 3]>,
    /// Colour per triangle (already shaded).
    pub colors: Vec<[u8; 3]>,
}

/// Light direction (towards the light), from above and in front of the robot.
fn light() -> Vector3<f64> {
    Vector3::new(0.3, 0.2, 1.0).normalize()
}

impl Mesh {
    fn push(&mut self, tri: [Point3<f64>; 3], color: Rgb) {
        let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
        let lambert = if n.norm() > 0.0 {
            n.normalize().dot(&light()).abs()
        } else {
            0.0
        };
        let shade = 0.45 + 0.55 * lambert;
        let c = color.map(|v| (v * shade * 255.0).round().clamp(0.0, 255.0) as u8);
        self.triangles.push(tri);
        self.colors.push(c);
    }

    /// Adds a primitive at `pose`.
    pub fn add_part(&mut self, pose: &Isometry3<f64>, part: &Part) {
        let frame = pose * part.origin;
        let at = |x: f64, y: f64, z: f64| frame * Point3::new(x, y, z);
        match part.shape {
            Shape::Box(s) => {
                let h = [s[0] / 2.0, s[1] / 2.0, s[2] / 2.0];
                let corner = |i: usize| {
                    at(
                        if i & 1 == 0 { -h[0] } else { h[0] },
                        if i & 2 == 0 { -h[1] } else { h[1] },
                        if i & 4 == 0 { -h[2] } else { h[2] },
                    )
                };
                for face in [
                    [0, 1, 3, 2],
                    [4, 6, 7, 5],
                    [0, 4, 5, 1],
                    [2, 3, 7, 6],
                    [0, 2, 6, 4],
                    [1, 5, 7, 3],
                ] {
                    let [a, b, c, d] = face.map(corner);
                    self.push([a, b, c], part.color);
                    self.push([a, c, d], part.color);
                }
            }
            Shape::Cylinder { radius, length } => {
                const N: usize = 24;
                let h = length / 2.0;
                let rim = |k: usize, z: f64| {
                    let a = 2.0 * std::f64::consts::PI * k as f64 / N as f64;
                    at(radius * a.cos(), radius * a.sin(), z)
                };
                for k in 0..N {
                    let (a0, a1, b0, b1) = (rim(k, -h), rim(k + 1, -h), rim(k, h), rim(k + 1, h));
                    self.push([a0, a1, b1], part.color);
                    self.push([a0, b1, b0], part.color);
                    self.push([at(0.0, 0.0, h), b0, b1], part.color);
                    self.push([at(0.0, 0.0, -h), a1, a0], part.color);
                }
            }
            Shape::Sphere(r) => {
                const LAT: usize = 8;
                const LON: usize = 12;
                let p = |i: usize, j: usize| {
                    let th = std::f64::consts::PI * i as f64 / LAT as f64;
                    let ph = 2.0 * std::f64::consts::PI * j as f64 / LON as f64;
                    at(
                        r * th.sin() * ph.cos(),
                        r * th.sin() * ph.sin(),
                        r * th.cos(),
                    )
                };
                for i in 0..LAT {
                    for j in 0..LON {
                        self.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)], part.color);
                        self.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)], part.color);
                    }
                }
            }
        }
    }
}

/// The table colour.
const TABLE: Rgb = [0.78, 0.76, 0.72];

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

/// A pinhole camera (OpenCV frame: x right, y down, z forward).
#[derive(Clone, Debug)]
pub struct Camera {
    /// Name, used in file names.
    pub name: &'static str,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Focal length, pixels.
    pub fx: f64,
    /// Focal length, pixels.
    pub fy: f64,
    /// Principal point, pixels.
    pub cx: f64,
    /// Principal point, pixels.
    pub cy: f64,
    /// Camera pose in the world.
    pub world_from_camera: Isometry3<f64>,
    /// Depth range, metres.
    pub z_range: [f64; 2],
}

/// The three Ravens RealSense D415 views (front, left, right), 480x640.
pub fn ravens_cameras() -> [Camera; 3] {
    let camera = |name, position: [f64; 3], euler: [f64; 3]| Camera {
        name,
        width: 640,
        height: 480,
        fx: 450.0,
        fy: 450.0,
        cx: 320.0,
        cy: 240.0,
        world_from_camera: Isometry3::from_parts(
            Translation3::new(position[0], position[1], position[2]),
            // pybullet's Euler convention: R = Rz(yaw) Ry(pitch) Rx(roll).
            UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]),
        ),
        z_range: [0.01, 10.0],
    };
    use std::f64::consts::PI;
    [
        camera("front", [1.0, 0.0, 0.75], [PI / 4.0, PI, -PI / 2.0]),
        camera("left", [0.0, 0.5, 0.75], [PI / 4.5, PI, PI / 4.0]),
        camera("right", [0.0, -0.5, 0.75], [PI / 4.5, PI, 3.0 * PI / 4.0]),
    ]
}

/// An RGB-D image.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// RGB, row-major.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis, metres (0 where nothing was hit).
    pub depth: Vec<f32>,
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
    }
}

/// Workspace bounds of the heightmap (Ravens): x, y, z ranges in metres.
pub const BOUNDS: [[f64; 2]; 3] = [[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]];
/// Metres per heightmap pixel.
pub const PIXEL_M: f64 = 0.003125;

/// A top-down heightmap and colour map: 320 rows (y) x 160 columns (x).
#[derive(Clone, Debug, PartialEq)]
pub struct Heightmap {
    /// Rows (along y).
    pub rows: usize,
    /// Columns (along x).
    pub cols: usize,
    /// Height above the table, metres, row-major.
    pub height: Vec<f32>,
    /// RGB, row-major.
    pub rgb: Vec<u8>,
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

/// What the policy sees before an action: the heightmap and colour map, and the
/// three camera views when asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The fused top-down view.
    pub heightmap: Heightmap,
    /// Front, left and right RGB-D images (empty unless requested).
    pub cameras: Vec<(&'static str, Image)>,
}

/// Renders the observation of a scene with the arm at `joints`.
pub fn observe(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    with_cameras: bool,
) -> Observation {
    let mesh = scene_mesh(model, poses, joints);
    let cameras = if with_cameras {
        ravens_cameras()
            .iter()
            .map(|c| (c.name, render_camera(&mesh, c)))
            .collect()
    } else {
        Vec::new()
    };
    Observation {
        heightmap: render_heightmap(&mesh),
        cameras,
    }
}

impl Observation {
    /// PNG files: `heightmap.png` (16-bit, mm), `heightmap_preview.png` (8-bit),
    /// `colormap.png`, and per camera `NAME_rgb.png` and `NAME_depth.png` (16-bit, mm).
    pub fn pngs(&self) -> Vec<(String, Vec<u8>)> {
        let h = &self.heightmap;
        let mut files = vec![
            (
                "heightmap.png".to_string(),
                png_depth(h.cols, h.rows, &h.height, 1e-3),
            ),
            ("heightmap_preview.png".to_string(), png_height_preview(h)),
            ("colormap.png".to_string(), png_rgb(h.cols, h.rows, &h.rgb)),
        ];
        for (name, image) in &self.cameras {
            files.push((
                format!("{name}_rgb.png"),
                png_rgb(image.width, image.height, &image.rgb),
            ));
            files.push((
                format!("{name}_depth.png"),
                png_depth(image.width, image.height, &image.depth, 1e-3),
            ));
        }
        files
    }
}

pub use crate::encode::{png_depth, png_rgb};

/// An 8-bit preview of heights for people: 0 m black, the workspace top white.
pub fn png_height_preview(map: &Heightmap) -> Vec<u8> {
    let grey: Vec<u8> = map
        .height
        .iter()
        .map(|&h| {
            ((f64::from(h) / BOUNDS[2][1]) * 255.0 * 4.0)
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect();
    crate::encode::png_grey(map.cols, map.rows, &grey)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block_mesh(x: f64, y: f64, size: f64) -> Mesh {
        let mut mesh = Mesh::default();
        mesh.add_part(
            &Isometry3::identity(),
            &Part {
                origin: Isometry3::translation(x, y, size / 2.0),
                shape: Shape::Box([size, size, size]),
                color: [1.0, 0.0, 0.0],
            },
        );
        mesh
    }

    #[test]
    fn heightmap_sees_a_block_where_it_is() {
        let map = render_heightmap(&block_mesh(0.5, 0.0, 0.04));
        assert_eq!((map.rows, map.cols), (320, 160));
        let row = ((0.0 - BOUNDS[1][0]) / PIXEL_M) as usize;
        let col = ((0.5 - BOUNDS[0][0]) / PIXEL_M) as usize;
        assert!((map.height[row * map.cols + col] - 0.04).abs() < 1e-6);
        assert_eq!(map.height[0], 0.0);
        let covered = map.height.iter().filter(|&&h| h > 0.03).count();
        let expected = (0.04 / PIXEL_M).powi(2);
        assert!(
            (covered as f64 - expected).abs() < 2.0 * 0.04 / PIXEL_M * 2.0,
            "{covered} vs {expected}"
        );
    }

    #[test]
    fn front_camera_sees_the_block_at_its_depth() {
        let [front, ..] = ravens_cameras();
        let image = render_camera(&block_mesh(0.5, 0.0, 0.04), &front);
        // Project the block's top centre and compare depth there.
        let p = front.world_from_camera.inverse() * Point3::new(0.5, 0.0, 0.04);
        let (u, v) = (
            (front.fx * p.x / p.z + front.cx) as usize,
            (front.fy * p.y / p.z + front.cy) as usize,
        );
        let d = image.depth[v * 640 + u];
        assert!((f64::from(d) - p.z).abs() < 0.01, "depth {d} vs {}", p.z);
        assert_eq!(image.rgb[(v * 640 + u) * 3 + 1], 0, "the block is red");
    }

    #[test]
    fn png_encodes() {
        let bytes = png_depth(2, 1, &[0.5, 1.0], 0.001);
        assert_eq!(&bytes[1..4], b"PNG");
    }
}
