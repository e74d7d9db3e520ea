//! CPU rendering: the scene as triangles ([`scene_mesh`]), rasterised with a depth
//! buffer into the three Ravens RealSense views ([`render_camera`]) and, with an
//! orthographic top-down projection, into the heightmap and colour map the
//! Transporter consumes ([`render_heightmap`]). PNG export for both (through
//! [`crate::encode`]).
//!
//! The rasteriser fills each triangle span by span (the pixel centres of a row
//! inside its three edges), testing depth before writing colour, and skips
//! triangles facing away from the view where the mesh's parts are closed; three
//! 640x480 views take about 5 ms on one core, 1.5 ms a view, a third of it
//! allocating and faulting in the fresh images ([`observe_into`] reuses them).
//! `benches/render.rs` times it; `tests/render_reference.rs` compares its images
//! with the rasteriser it replaced.

use std::cell::RefCell;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use leap_scene::assets::{Part, Rgb, Shape};
use leap_scene::kinematics::{Joints, world_from_base};
use leap_scene::model::SceneModel;
use leap_scene::pose::PoseDict;

/// Triangles in world coordinates with one colour each.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertices, three per triangle; [`Mesh::add_part`] winds them counter-clockwise
    /// seen from outside the part.
    pub triangles: Vec<[Point3<f64>; 3]>,
    /// Colour per triangle (already shaded).
    pub colors: Vec<[u8; 3]>,
    /// Per triangle, whether it belongs to a closed surface wound
    /// counter-clockwise seen from outside (every primitive, and a mesh that
    /// is closed), so that a camera outside it may skip it when it faces away.
    /// A triangle without an entry is drawn from both sides.
    pub cullable: Vec<bool>,
    /// Whether back faces may be skipped at all ([`scene_mesh`] sets it; `false` draws all).
    pub closed: bool,
    /// How many leading triangles are the same from scene to scene: the table,
    /// and the arm when it is at home, as every observation of a build has it
    /// ([`scene_mesh`] puts them first). A camera draws them once per thread
    /// and starts each frame from a copy (0: draw everything).
    pub background: usize,
}

/// Light direction (towards the light), from above and in front of the robot.
fn light() -> Vector3<f64> {
    Vector3::new(0.3, 0.2, 1.0).normalize()
}

impl Mesh {
    fn push(&mut self, tri: [Point3<f64>; 3], color: Rgb) {
        self.push_with(tri, color, true);
    }

    fn push_with(&mut self, tri: [Point3<f64>; 3], color: Rgb, cullable: bool) {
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
        self.cullable.push(cullable);
    }

    /// Whether triangle `i` may be skipped when it faces away.
    fn cullable(&self, i: usize) -> bool {
        self.cullable.get(i).copied().unwrap_or(false)
    }

    /// Adds a primitive at `pose`.
    pub fn add_part(&mut self, pose: &Isometry3<f64>, part: &Part) {
        let frame = pose * part.origin;
        let at = |x: f64, y: f64, z: f64| frame * Point3::new(x, y, z);
        match &part.shape {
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
                    // The corners go round each face clockwise seen from outside.
                    let [a, b, c, d] = face.map(corner);
                    self.push([a, c, b], part.color);
                    self.push([a, d, c], part.color);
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
            Shape::Mesh(m) => {
                let points: Vec<Point3<f64>> = m
                    .vertices
                    .iter()
                    .map(|v| frame * Point3::from(*v))
                    .collect();
                for (k, t) in m.triangles.iter().enumerate() {
                    let color = m.colors.as_ref().map_or(part.color, |c| c[k]);
                    self.push_with(t.map(|i| points[i as usize]), color, m.closed);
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

/// The table, x in [-0.5, 1.5] m, y in [-1, 1] m, top at z = 0, as a grid of
/// 0.2 m tiles so that near-plane clipping stays local: the tiles' tops and
/// bottoms and the grid's outer sides, a closed surface. The sides between two
/// tiles are left out: they are inside the table, never seen, and for a camera
/// they would be most of the rows to rasterise.
fn table() -> Mesh {
    static TABLE_MESH: std::sync::OnceLock<Mesh> = std::sync::OnceLock::new();
    TABLE_MESH
        .get_or_init(|| {
            let mut tiles = Mesh::default();
            for i in 0..10 {
                for j in 0..10 {
                    let x = -0.5 + 0.2 * i as f64;
                    let y = -1.0 + 0.2 * j as f64;
                    let tile = Part {
                        origin: Isometry3::translation(x + 0.1, y + 0.1, -0.0005),
                        shape: Shape::Box([0.2, 0.2, 0.001]),
                        color: TABLE,
                    };
                    tiles.add_part(&Isometry3::identity(), &tile);
                }
            }
            let inside = |v: f64, lo: f64, hi: f64| (v - lo).abs() > 1e-9 && (v - hi).abs() > 1e-9;
            let mut table = Mesh::default();
            for (tri, color) in tiles.triangles.iter().zip(&tiles.colors) {
                let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
                let between = (n.x.abs() > n.y.abs().max(n.z.abs()) && inside(tri[0].x, -0.5, 1.5))
                    || (n.y.abs() > n.x.abs().max(n.z.abs()) && inside(tri[0].y, -1.0, 1.0));
                if !between {
                    table.triangles.push(*tri);
                    table.colors.push(*color);
                    table.cullable.push(true);
                }
            }
            table
        })
        .clone()
}

/// Triangles of the whole scene: table, the arm at `joints`, fixed objects and entities.
pub fn scene_mesh(model: &SceneModel, poses: &PoseDict, joints: &Joints) -> Mesh {
    let mut mesh = table();
    mesh.background = mesh.triangles.len();
    // The arm next: at home it is the same in every scene (fixed objects move
    // with the layout), and most of what a camera draws over the table.
    let links = model.arm.link_poses(joints);
    for (link, pose) in model.arm.links.iter().zip(&links) {
        let world = world_from_base() * pose;
        for part in &link.visuals {
            mesh.add_part(&world, part);
        }
    }
    if joints.map(f64::to_bits) == model.home_joints().map(f64::to_bits) {
        mesh.background = mesh.triangles.len();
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
    mesh.closed = true;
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

/// The Ravens views at `width` x `height` pixels: the same poses and field
/// of view, the intrinsics scaled (trajectory frames at a policy's size).
pub fn ravens_cameras_at(width: usize, height: usize) -> [Camera; 3] {
    ravens_cameras().map(|mut c| {
        let sx = width as f64 / c.width as f64;
        let sy = height as f64 / c.height as f64;
        c.fx *= sx;
        c.cx *= sx;
        c.fy *= sy;
        c.cy *= sy;
        c.width = width;
        c.height = height;
        c
    })
}

/// The views of `cameras` of a scene with the arm at `joints` into `views`
/// (one per camera, in order), reusing their buffers.
pub fn views_into(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    cameras: &[Camera],
    views: &mut Vec<(&'static str, Image)>,
) {
    let mesh = scene_mesh(model, poses, joints);
    views.truncate(cameras.len());
    for (k, camera) in cameras.iter().enumerate() {
        if k == views.len() {
            views.push((camera.name, Image::default()));
        }
        let (name, image) = &mut views[k];
        *name = camera.name;
        render_camera_into(&mesh, camera, image);
    }
}

/// An RGB-D image.
#[derive(Clone, Debug, Default)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// RGB, row-major.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis, metres (0 where nothing was hit).
    pub depth: Vec<f32>,
    /// Where the image differs from its camera's view of the scene's
    /// background (the bare table, with the arm when at home), when it was
    /// drawn over that view: encoders redo only those pixels. Whoever
    /// changes `rgb` or `depth` must clear it.
    pub over: Option<Overlay>,
}

/// Images are equal when their pixels are: [`Image::over`] only says how they
/// were made.
impl PartialEq for Image {
    fn eq(&self, other: &Image) -> bool {
        (self.width, self.height) == (other.width, other.height)
            && self.rgb == other.rgb
            && self.depth == other.depth
    }
}

/// An image drawn over a camera's view of the background: which pixels may differ.
#[derive(Clone, Debug)]
pub struct Overlay {
    /// The background alone, as this camera sees it (kept per camera and thread).
    pub background: Arc<BackgroundImage>,
    /// Per row, the pixels `[start, end)` drawn over the background (empty
    /// where `start >= end`); every pixel outside them is the background's.
    pub spans: Vec<[usize; 2]>,
}

/// The finished image of a scene's background (the bare table, with the arm
/// when at home) from one camera.
#[derive(Debug)]
pub struct BackgroundImage {
    /// RGB, row-major.
    pub rgb: Vec<u8>,
    /// Depth, metres.
    pub depth: Vec<f32>,
}

/// Clips a camera-frame triangle against the near plane (Sutherland-Hodgman): the
/// polygon (up to four corners) and its length.
fn clip_near(tri: &[Vector3<f64>; 3], near: f64) -> ([Vector3<f64>; 4], usize) {
    let mut out = [Vector3::zeros(); 4];
    let mut n = 0;
    for i in 0..3 {
        let (a, b) = (tri[i], tri[(i + 1) % 3]);
        let (ina, inb) = (a.z >= near, b.z >= near);
        if ina {
            out[n] = a;
            n += 1;
        }
        if ina != inb {
            let t = (near - a.z) / (b.z - a.z);
            out[n] = a + (b - a) * t;
            n += 1;
        }
    }
    (out, n)
}

/// A screen-space triangle set up for rasterising: its pixel rows and, per row,
/// the span of pixel centres inside all three edges; an attribute (depth or
/// height) that is affine in screen space, as a plane through its vertices.
struct Setup {
    p0: [f64; 2],
    /// Per edge not parallel to x, the pixel-centre bound along x of a row at
    /// `py`, `x = c0 + c1 py`, and whether it bounds from below.
    bounds: [(f64, f64, bool); 3],
    n_bounds: usize,
    /// Per edge parallel to x: inside where `s (py - ay) >= 0`.
    flats: [(f64, f64); 3],
    n_flats: usize,
    rows: [usize; 2],
    cols: [usize; 2],
    /// The attribute: `value(px, py) = v0 + ax (px - p0x) + ay (py - p0y)`.
    plane: [f64; 3],
}

/// `ceil(v)` of a non-negative `v` without the libm call.
#[inline]
fn ceil_non_negative(v: f64) -> usize {
    let t = v as usize;
    t + usize::from((t as f64) < v)
}

impl Setup {
    /// `None` when it is degenerate or covers no pixel centre of the `width` x `height` grid.
    fn new(p: [[f64; 2]; 3], value: [f64; 3], width: usize, height: usize) -> Option<Setup> {
        let area =
            (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
        if area.abs() < 1e-12 {
            return None;
        }
        let (lo_x, hi_x) = (
            p[0][0].min(p[1][0]).min(p[2][0]),
            p[0][0].max(p[1][0]).max(p[2][0]),
        );
        let (lo_y, hi_y) = (
            p[0][1].min(p[1][1]).min(p[2][1]),
            p[0][1].max(p[1][1]).max(p[2][1]),
        );
        // The same bounding box as a per-pixel loop, in whole pixels.
        let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
        let cols = [clamp(lo_x.floor(), width), clamp(hi_x.ceil(), width)];
        let rows = [clamp(lo_y.floor(), height), clamp(hi_y.ceil(), height)];
        if cols[0] >= cols[1] || rows[0] >= rows[1] {
            return None;
        }
        let s = area.signum();
        let mut setup = Setup {
            p0: p[0],
            bounds: [(0.0, 0.0, false); 3],
            n_bounds: 0,
            flats: [(0.0, 0.0); 3],
            n_flats: 0,
            rows,
            cols,
            plane: [0.0; 3],
        };
        for (a, b) in [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])] {
            // Inside: s ((bx - ax) (py - ay) - (by - ay) (px - ax)) >= 0.
            let (dx, dy) = (s * (b[0] - a[0]), s * (b[1] - a[1]));
            if dy == 0.0 {
                setup.flats[setup.n_flats] = (dx, a[1]);
                setup.n_flats += 1;
            } else {
                // px = ax + dx / dy (py - ay), pixel x = px - 0.5; from below when dy < 0.
                let c1 = dx / dy;
                setup.bounds[setup.n_bounds] = (a[0] - c1 * a[1] - 0.5, c1, dy < 0.0);
                setup.n_bounds += 1;
            }
        }
        let (d1, d2) = (
            [value[1] - value[0], p[1][0] - p[0][0], p[1][1] - p[0][1]],
            [value[2] - value[0], p[2][0] - p[0][0], p[2][1] - p[0][1]],
        );
        setup.plane = [
            value[0],
            (d1[0] * d2[2] - d2[0] * d1[2]) / area,
            (d2[0] * d1[1] - d1[0] * d2[1]) / area,
        ];
        Some(setup)
    }

    /// Pixel centres `x0..x1` of row `y` inside the triangle (empty: `x0 >= x1`).
    #[inline]
    fn span(&self, y: usize) -> (usize, usize) {
        let py = y as f64 + 0.5;
        for &(dx, ay) in &self.flats[..self.n_flats] {
            if dx * (py - ay) < 0.0 {
                return (0, 0);
            }
        }
        // Bounds on pixel x, both inclusive.
        let (mut lo, mut hi) = (self.cols[0] as f64, self.cols[1] as f64 - 1.0);
        for &(c0, c1, below) in &self.bounds[..self.n_bounds] {
            let x = c0 + c1 * py;
            if below {
                lo = lo.max(x);
            } else {
                hi = hi.min(x);
            }
        }
        if hi < lo {
            return (0, 0);
        }
        // Both are within [0, width) here: casts truncate, i.e. floor.
        (ceil_non_negative(lo), hi as usize + 1)
    }

    /// The attribute at the centre of pixel (`x`, `y`) and its step per pixel along x.
    #[inline]
    fn value(&self, x: usize, y: usize) -> (f64, f64) {
        let [v0, ax, ay] = self.plane;
        (
            v0 + ax * (x as f64 + 0.5 - self.p0[0]) + ay * (y as f64 + 0.5 - self.p0[1]),
            ax,
        )
    }
}

/// A colour packed into a pixel word.
fn pack(c: [u8; 3]) -> u32 {
    u32::from_le_bytes([c[0], c[1], c[2], 0])
}

thread_local! {
    /// Packed colour per pixel, kept between renders on a thread (fresh pages
    /// cost more than the drawing): read only where the depth buffer says a
    /// triangle was drawn, so it is never cleared.
    static COLORS: RefCell<Vec<u32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with the thread's colour buffer of `n` pixels (stale contents).
fn with_colors<R>(n: usize, f: impl FnOnce(&mut [u32]) -> R) -> R {
    COLORS.with_borrow_mut(|colors| {
        if colors.len() < n {
            colors.resize(n, 0);
        }
        f(&mut colors[..n])
    })
}

/// Packed colours to RGB bytes in `rgb`, black where `drawn(value)` is false.
fn unpack(colors: &[u32], values: &[f32], drawn: impl Fn(f32) -> bool, rgb: &mut [u8]) {
    assert!(values.len() == colors.len() && rgb.len() == colors.len() * 3);
    let word = |c: u32, v: f32| if drawn(v) { c & 0xff_ffff } else { 0 };
    // Four pixels into twelve bytes at a time.
    let mut out = rgb.chunks_exact_mut(12);
    let (mut c, mut v) = (colors.chunks_exact(4), values.chunks_exact(4));
    for ((out, c), v) in (&mut out).zip(&mut c).zip(&mut v) {
        let (a, b) = (word(c[0], v[0]), word(c[1], v[1]));
        let (c, d) = (word(c[2], v[2]), word(c[3], v[3]));
        out[..4].copy_from_slice(&(a | b << 24).to_le_bytes());
        out[4..8].copy_from_slice(&(b >> 8 | c << 16).to_le_bytes());
        out[8..].copy_from_slice(&(c >> 16 | d << 8).to_le_bytes());
    }
    let rest = out.into_remainder().chunks_exact_mut(3);
    for ((out, &c), &v) in rest.zip(c.remainder()).zip(v.remainder()) {
        out.copy_from_slice(&word(c, v).to_le_bytes()[..3]);
    }
}

/// Renders a perspective RGB-D view.
///
/// Each triangle is transformed once, clipped against the near plane, and filled
/// span by span (pixel centres inside all three edges, no per-pixel edge tests);
/// the depth test on `1/z`, affine in screen space, comes before the colour is
/// written. For a [`Mesh::closed`] mesh, triangles facing away from the camera are
/// skipped unless some triangle crosses the near plane (then the camera could see
/// into a clipped part, so every triangle is drawn).
pub fn render_camera(mesh: &Mesh, camera: &Camera) -> Image {
    let mut image = Image::default();
    render_camera_into(mesh, camera, &mut image);
    image
}

/// [`render_camera`] into `image`, reusing its buffers: fresh pages cost about as
/// much as drawing them, so a caller rendering many frames may keep one.
pub fn render_camera_into(mesh: &Mesh, camera: &Camera, image: &mut Image) {
    let (w, h) = (camera.width, camera.height);
    let near = camera.z_range[0];
    let camera_from_world = camera.world_from_camera.inverse().to_homogeneous();
    let rotation = camera_from_world.fixed_view::<3, 3>(0, 0).into_owned();
    let shift = Vector3::new(
        camera_from_world[(0, 3)],
        camera_from_world[(1, 3)],
        camera_from_world[(2, 3)],
    );
    let to_camera = |v: &Point3<f64>| rotation * v.coords + shift;
    let depth_axis = rotation.row(2).transpose();
    let crosses_near = mesh.triangles.iter().any(|t| {
        let behind = t
            .iter()
            .filter(|v| depth_axis.dot(&v.coords) + shift.z < near)
            .count();
        behind > 0 && behind < 3
    });
    let cull = mesh.closed && !crosses_near;

    // Per pixel: 1/z of the nearest surface (0: none) and its packed colour.
    image.width = w;
    image.height = h;
    let background = mesh.background.min(mesh.triangles.len());
    let depth_of = |v: f32| depth_from_inverse(v, camera);
    if cull && background > 0 {
        // The background as this camera sees it, drawn as a full pass would
        // have drawn it first: only what the other triangles cover is redone, and
        // only those pixels are written into the image and put back after.
        background_view(mesh, background, camera, &to_camera, |view| {
            let mut spans = vec![[usize::MAX, 0]; h];
            draw_camera(
                mesh,
                background,
                camera,
                &to_camera,
                cull,
                &mut view.inv_depth,
                &mut view.colors,
                &mut spans,
            );
            for span in &mut spans {
                if span[0] >= span[1] {
                    *span = [0, 0];
                }
            }
            let finished = &view.finished;
            // The image is the background's view but for the spans of its last
            // render over the same view: put those back, else copy it whole.
            let previous = image.over.take().filter(|o| {
                Arc::ptr_eq(&o.background, finished)
                    && image.rgb.len() == 3 * w * h
                    && image.depth.len() == w * h
            });
            match &previous {
                Some(o) => {
                    for (y, &[x0, x1]) in o.spans.iter().enumerate() {
                        let (i0, i1) = (y * w + x0, y * w + x1);
                        image.rgb[3 * i0..3 * i1].copy_from_slice(&finished.rgb[3 * i0..3 * i1]);
                        image.depth[i0..i1].copy_from_slice(&finished.depth[i0..i1]);
                    }
                }
                None => {
                    image.rgb.clear();
                    image.rgb.extend_from_slice(&finished.rgb);
                    image.depth.clear();
                    image.depth.extend_from_slice(&finished.depth);
                }
            }
            for (y, &[x0, x1]) in spans.iter().enumerate() {
                let (i0, i1) = (y * w + x0, y * w + x1);
                unpack(
                    &view.colors[i0..i1],
                    &view.inv_depth[i0..i1],
                    |v| v > 0.0,
                    &mut image.rgb[3 * i0..3 * i1],
                );
                for (d, &v) in image.depth[i0..i1].iter_mut().zip(&view.inv_depth[i0..i1]) {
                    *d = depth_of(v);
                }
                // The buffers go back to the background alone for the next render.
                view.inv_depth[i0..i1].copy_from_slice(&view.bare_inv_depth[i0..i1]);
                view.colors[i0..i1].copy_from_slice(&view.bare_colors[i0..i1]);
            }
            image.over = Some(Overlay {
                background: Arc::clone(finished),
                spans,
            });
        });
        return;
    }
    image.over = None;
    let inv_depth = &mut image.depth;
    inv_depth.clear();
    inv_depth.resize(w * h, 0.0);
    // Every byte is written below.
    image.rgb.resize(w * h * 3, 0);
    with_colors(w * h, |color| {
        draw_camera(mesh, 0, camera, &to_camera, cull, inv_depth, color, &mut []);
        unpack(color, inv_depth, |v| v > 0.0, &mut image.rgb);
    });
    for v in &mut image.depth {
        *v = depth_of(*v);
    }
}

/// Depth from the buffer's 1/z: 0 where nothing was drawn or beyond the far plane.
fn depth_from_inverse(v: f32, camera: &Camera) -> f32 {
    let z = 1.0 / v;
    if v > 0.0 && z <= camera.z_range[1] as f32 {
        z
    } else {
        0.0
    }
}

thread_local! {
    /// Per camera, its views of the background (see [`background_view`]).
    static BACKGROUND_VIEWS: RefCell<Vec<(Vec<u64>, BackgroundView)>> = const { RefCell::new(Vec::new()) };
}

/// Background views kept per camera and thread: the table with the arm at
/// home for a build, the table alone for scenes with the arm elsewhere.
const VIEWS_PER_CAMERA: usize = 2;

/// The background as one camera sees it: what drawing it leaves in the
/// buffers (kept bare, and a working copy that renders draw over and put
/// back), and the image and depth that finishing it gives.
struct BackgroundView {
    /// The triangles drawn, compared with a scene's background before reuse:
    /// the arm's pose is part of it, and a process may serve several job files.
    mesh: Mesh,
    bare_inv_depth: Vec<f32>,
    bare_colors: Vec<u32>,
    inv_depth: Vec<f32>,
    colors: Vec<u32>,
    finished: Arc<BackgroundImage>,
}

/// Whether `view` holds the first `n` triangles of `mesh`, bit for bit.
fn same_background(view: &Mesh, mesh: &Mesh, n: usize) -> bool {
    let bits = |t: &[Point3<f64>; 3]| t.map(|p| [p.x, p.y, p.z].map(f64::to_bits));
    view.triangles.len() == n
        && view.colors[..] == mesh.colors[..n]
        && view.cullable[..] == mesh.cullable[..n.min(mesh.cullable.len())]
        && view
            .triangles
            .iter()
            .zip(&mesh.triangles)
            .all(|(a, b)| bits(a) == bits(b))
}

/// Runs `f` with the background (the first `background` triangles of `mesh`)
/// as `camera` sees it with back faces skipped, drawn on this thread's first
/// use of that background.
fn background_view(
    mesh: &Mesh,
    background: usize,
    camera: &Camera,
    to_camera: &impl Fn(&Point3<f64>) -> Vector3<f64>,
    f: impl FnOnce(&mut BackgroundView),
) {
    let pose = camera.world_from_camera;
    let key: Vec<u64> = [
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        camera.z_range[0],
        camera.z_range[1],
        pose.translation.x,
        pose.translation.y,
        pose.translation.z,
        pose.rotation.i,
        pose.rotation.j,
        pose.rotation.k,
        pose.rotation.w,
    ]
    .iter()
    .map(|v| v.to_bits())
    .chain([camera.width as u64, camera.height as u64])
    .collect();
    BACKGROUND_VIEWS.with_borrow_mut(|views| {
        let found = views
            .iter()
            .position(|(k, v)| *k == key && same_background(&v.mesh, mesh, background));
        let index = found.unwrap_or_else(|| {
            // The oldest view of this camera makes room.
            if views.iter().filter(|(k, _)| *k == key).count() >= VIEWS_PER_CAMERA {
                let oldest = views.iter().position(|(k, _)| *k == key);
                views.remove(oldest.expect("a view of this camera"));
            }
            let n = camera.width * camera.height;
            let (mut inv_depth, mut colors) = (vec![0.0; n], vec![0u32; n]);
            let drawn = Mesh {
                triangles: mesh.triangles[..background].to_vec(),
                colors: mesh.colors[..background].to_vec(),
                cullable: mesh.cullable[..background.min(mesh.cullable.len())].to_vec(),
                closed: true,
                background: 0,
            };
            draw_camera(
                &drawn,
                0,
                camera,
                to_camera,
                true,
                &mut inv_depth,
                &mut colors,
                &mut [],
            );
            let mut rgb = vec![0u8; 3 * n];
            unpack(&colors, &inv_depth, |v| v > 0.0, &mut rgb);
            let depth = inv_depth
                .iter()
                .map(|&v| depth_from_inverse(v, camera))
                .collect();
            views.push((
                key,
                BackgroundView {
                    mesh: drawn,
                    bare_inv_depth: inv_depth.clone(),
                    bare_colors: colors.clone(),
                    inv_depth,
                    colors,
                    finished: Arc::new(BackgroundImage { rgb, depth }),
                },
            ));
            views.len() - 1
        });
        f(&mut views[index].1);
    });
}

/// Draws the triangles of `mesh` from `first` on, taken to the camera frame by
/// `to_camera`, into `inv_depth` (1/z, nearest wins) and `color`; widens
/// `dirty[y]` (`[start, end)` of row `y`) to every span it fills.
#[allow(clippy::too_many_arguments)]
fn draw_camera(
    mesh: &Mesh,
    first: usize,
    camera: &Camera,
    to_camera: &impl Fn(&Point3<f64>) -> Vector3<f64>,
    cull: bool,
    inv_depth: &mut [f32],
    color: &mut [u32],
    dirty: &mut [[usize; 2]],
) {
    let (w, h) = (camera.width, camera.height);
    let [near, far] = camera.z_range;
    let project = |v: &Vector3<f64>| {
        [
            camera.fx * v.x / v.z + camera.cx,
            camera.fy * v.y / v.z + camera.cy,
        ]
    };
    for (i, (tri, rgb)) in mesh
        .triangles
        .iter()
        .zip(&mesh.colors)
        .enumerate()
        .skip(first)
    {
        let c = &tri.map(|v| to_camera(&v));
        if c.iter().all(|v| v.z < near) || c.iter().all(|v| v.z > far) {
            continue;
        }
        // Wound counter-clockwise seen from outside: the camera (the origin) is
        // behind the plane when the normal points away from it.
        if cull && mesh.cullable(i) && (c[1] - c[0]).cross(&(c[2] - c[0])).dot(&c[0]) > 0.0 {
            continue;
        }
        let packed = pack(*rgb);
        let (poly, n) = if c.iter().all(|v| v.z >= near) {
            ([c[0], c[1], c[2], Vector3::zeros()], 3)
        } else {
            clip_near(c, near)
        };
        for k in 1..n.saturating_sub(1) {
            let verts = [poly[0], poly[k], poly[k + 1]];
            let Some(t) = Setup::new(verts.map(|v| project(&v)), verts.map(|v| 1.0 / v.z), w, h)
            else {
                continue;
            };
            for y in t.rows[0]..t.rows[1] {
                let (x0, x1) = t.span(y);
                if x0 >= x1 {
                    continue;
                }
                if let Some(d) = dirty.get_mut(y) {
                    *d = [d[0].min(x0), d[1].max(x1)];
                }
                let (v0, step) = t.value(x0, y);
                let (v0, step) = (v0 as f32, step as f32);
                let row = y * w;
                let depths = &mut inv_depth[row + x0..row + x1];
                let colors = &mut color[row + x0..row + x1];
                // Branch-free so that it vectorises; spans are at most `w` < 2^24 long.
                for (k, (d, c)) in depths.iter_mut().zip(colors.iter_mut()).enumerate() {
                    let v = v0 + step * (k as i32) as f32;
                    let nearer = v > *d;
                    *d = if nearer { v } else { *d };
                    *c = if nearer { packed } else { *c };
                }
            }
        }
    }
}

/// Workspace bounds of the heightmap (Ravens): x, y, z ranges in metres.
pub const BOUNDS: [[f64; 2]; 3] = [[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]];
/// Metres per heightmap pixel.
pub const PIXEL_M: f64 = 0.003125;

/// A top-down heightmap and colour map: 320 rows (y) x 160 columns (x).
#[derive(Clone, Debug, Default, PartialEq)]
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
    let mut map = Heightmap::default();
    render_heightmap_into(mesh, &mut map);
    map
}

/// [`render_heightmap`] into `map`, reusing its buffers.
pub fn render_heightmap_into(mesh: &Mesh, map: &mut Heightmap) {
    let cols = ((BOUNDS[0][1] - BOUNDS[0][0]) / PIXEL_M).round() as usize;
    let rows = ((BOUNDS[1][1] - BOUNDS[1][0]) / PIXEL_M).round() as usize;
    map.rows = rows;
    map.cols = cols;
    let height = &mut map.height;
    height.clear();
    height.resize(rows * cols, f32::NEG_INFINITY);
    // Every byte is written below.
    map.rgb.resize(rows * cols * 3, 0);
    with_colors(rows * cols, |color| {
        draw_heightmap(mesh, cols, rows, height, color);
        unpack(color, height, f32::is_finite, &mut map.rgb);
    });
    for v in height {
        *v = if v.is_finite() {
            (*v - BOUNDS[2][0] as f32).max(0.0)
        } else {
            0.0
        };
    }
}

/// Draws `mesh` from above into `height` (highest wins, up to the workspace's
/// top) and `color`, a `cols` x `rows` grid.
fn draw_heightmap(mesh: &Mesh, cols: usize, rows: usize, height: &mut [f32], color: &mut [u32]) {
    let top = BOUNDS[2][1];
    // Seen from above, a closed surface's highest point is on a triangle facing
    // up, so those facing down may be skipped - unless a closed part reaches
    // through the top over the workspace (then its inside shows).
    let through_top = mesh.triangles.iter().any(|t| {
        let (lo, hi) = t
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v.z), hi.max(v.z))
            });
        let over = |axis: usize| {
            t.iter().any(|v| v[axis] >= BOUNDS[axis][0])
                && t.iter().any(|v| v[axis] <= BOUNDS[axis][1])
        };
        lo <= top && hi > top && over(0) && over(1)
    });
    let cull = mesh.closed && !through_top;
    for (i, (tri, rgb)) in mesh.triangles.iter().zip(&mesh.colors).enumerate() {
        if tri.iter().all(|v| v.z > top) {
            continue;
        }
        if cull && mesh.cullable(i) && (tri[1] - tri[0]).cross(&(tri[2] - tri[0])).z < 0.0 {
            continue;
        }
        let screen = tri.map(|v| {
            [
                (v.x - BOUNDS[0][0]) / PIXEL_M,
                (v.y - BOUNDS[1][0]) / PIXEL_M,
            ]
        });
        let Some(t) = Setup::new(screen, tri.map(|v| v.z), cols, rows) else {
            continue;
        };
        let packed = pack(*rgb);
        // Below the top everywhere: no per-pixel test against it.
        let below = tri.iter().all(|v| v.z <= top);
        for y in t.rows[0]..t.rows[1] {
            let (x0, x1) = t.span(y);
            if x0 >= x1 {
                continue;
            }
            let (v0, step) = t.value(x0, y);
            let row = y * cols;
            let heights = &mut height[row + x0..row + x1];
            let colors = &mut color[row + x0..row + x1];
            for (k, (d, c)) in heights.iter_mut().zip(colors.iter_mut()).enumerate() {
                let v = v0 + step * f64::from(k as i32);
                if (below || v <= top) && v as f32 > *d {
                    *d = v as f32;
                    *c = packed;
                }
            }
        }
    }
}

/// What the policy sees before an action: the heightmap and colour map, and the
/// three camera views when asked for.
#[derive(Clone, Debug, Default, PartialEq)]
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
    let mut observation = Observation::default();
    observe_into(model, poses, joints, with_cameras, &mut observation);
    observation
}

/// [`observe`] into `observation`, reusing its images' buffers (a caller
/// rendering one observation after another saves allocating and faulting in
/// some 6 MB each time).
pub fn observe_into(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    with_cameras: bool,
    observation: &mut Observation,
) {
    let mesh = scene_mesh(model, poses, joints);
    if with_cameras {
        let cameras = ravens_cameras();
        observation.cameras.truncate(cameras.len());
        for (k, camera) in cameras.iter().enumerate() {
            if k == observation.cameras.len() {
                observation.cameras.push((camera.name, Image::default()));
            }
            let (name, image) = &mut observation.cameras[k];
            *name = camera.name;
            render_camera_into(&mesh, camera, image);
        }
    } else {
        observation.cameras.clear();
    }
    render_heightmap_into(&mesh, &mut observation.heightmap);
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

    /// A background is reused only when its triangles are the same, bit for
    /// bit: one as long as the cached one but moved is drawn anew, and each
    /// camera keeps at most [`VIEWS_PER_CAMERA`] views.
    #[test]
    fn a_moved_background_is_not_taken_for_the_cached_one() {
        let [front, ..] = ravens_cameras();
        let scene = |x: f64| {
            let mut mesh = block_mesh(x, 0.0, 0.05);
            mesh.background = mesh.triangles.len();
            let other = block_mesh(0.45, 0.1, 0.03);
            mesh.triangles.extend(other.triangles);
            mesh.colors.extend(other.colors);
            mesh.cullable.extend(other.cullable);
            mesh.closed = true;
            mesh
        };
        for x in [0.5, 0.55, 0.5, 0.6, 0.55] {
            let mesh = scene(x);
            let fast = render_camera(&mesh, &front);
            assert!(fast.over.is_some(), "drawn over its background");
            let plain = render_camera(
                &Mesh {
                    background: 0,
                    ..mesh.clone()
                },
                &front,
            );
            assert!(fast == plain, "the background at x = {x}");
        }
        let kept = BACKGROUND_VIEWS.with_borrow(|views| views.len());
        assert_eq!(kept, VIEWS_PER_CAMERA);
    }

    /// Back-face culling relies on it: every primitive is closed and wound
    /// counter-clockwise seen from outside, whatever its pose.
    #[test]
    fn parts_are_wound_outwards() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.1),
            UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
        );
        for shape in [
            Shape::Box([0.05, 0.02, 0.3]),
            Shape::Cylinder {
                radius: 0.03,
                length: 0.1,
            },
            Shape::Sphere(0.04),
        ] {
            let part = Part {
                origin: Isometry3::translation(0.01, 0.02, -0.03),
                shape: shape.clone(),
                color: [0.5, 0.5, 0.5],
            };
            let mut mesh = Mesh::default();
            mesh.add_part(&pose, &part);
            let centre = pose * part.origin * Point3::origin();
            let mut edges = std::collections::BTreeMap::new();
            for t in &mesh.triangles {
                let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
                if n.norm() < 1e-12 {
                    continue;
                }
                let mid = (t[0].coords + t[1].coords + t[2].coords) / 3.0;
                assert!(n.dot(&(mid - centre.coords)) > 0.0, "{shape:?} inward");
                // Closed: every directed edge has its reverse in another triangle.
                for k in 0..3 {
                    let key = |a: &Point3<f64>, b: &Point3<f64>| {
                        format!("{:.9?} {:.9?}", a.coords.as_slice(), b.coords.as_slice())
                    };
                    *edges.entry(key(&t[k], &t[(k + 1) % 3])).or_insert(0) += 1;
                    *edges.entry(key(&t[(k + 1) % 3], &t[k])).or_insert(0) -= 1;
                }
            }
            assert!(edges.values().all(|&v| v == 0), "{shape:?} not closed");
        }
    }

    #[test]
    fn png_encodes() {
        let bytes = png_depth(2, 1, &[0.5, 1.0], 0.001);
        assert_eq!(&bytes[1..4], b"PNG");
    }
}
