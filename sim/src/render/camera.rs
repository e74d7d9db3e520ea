//! Perspective RGB-D views: the Ravens cameras, their images, and drawing a
//! scene's mesh over each camera's cached view of the background.

use std::cell::RefCell;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use leap_scene::kinematics::Joints;
use leap_scene::model::SceneModel;
use leap_scene::pose::PoseDict;

use super::mesh::{Mesh, cylinder_sides, scene_mesh_with};
use super::raster::{Setup, clip_near, pack, unpack, with_colors};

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
/// (one per camera, in order), reusing their buffers; cylinders with as many
/// sides as the widest camera needs ([`cylinder_sides`]).
pub fn views_into(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    cameras: &[Camera],
    views: &mut Vec<(&'static str, Image)>,
) {
    let width = cameras.iter().map(|c| c.width).max().unwrap_or(0);
    let mesh = scene_mesh_with(model, poses, joints, cylinder_sides(width));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::mesh::tests::block_mesh;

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
}
