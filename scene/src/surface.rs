//! Where an upright object's surfaces are, from its collision geometry: the
//! lowest point (what rests on the table or on the entity below), the highest,
//! the point a suction cup should touch, and the footprint used for spawning.
//!
//! Bodies of primitives are measured exactly. A body with a mesh is measured
//! on a grid over it, seen from above (rays cast down at its primitives, its
//! meshes' triangles drawn onto the grid): the grasp point is
//! on the highest surface, where the cup is farthest from any edge of it (the
//! middle of a ring's rim, the centre of a lid), nearest the frame's axis on a
//! tie. No bounding box stands in for a surface.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query::Ray;
use parry3d::shape::SharedShape;

use crate::assets::{Link, Part, Shape};

/// What an object's geometry says about how it is handled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Lowest point of the collision geometry above the frame (metres; 0 for
    /// leap's own assets, whose frame sits at the bottom face's centre).
    pub bottom: f64,
    /// Highest point of the collision geometry above the frame.
    pub top: f64,
    /// Farthest point of the geometry (drawn or colliding) from the frame's z axis.
    pub footprint: f64,
    /// The middle of the collision geometry's extent in x and y, in the frame
    /// (z = 0): where the body is, wherever its frame sits. 0 for bodies
    /// centred on their frame (within [`CENTRED_M`]), as leap's own are.
    pub centre: Vector3<f64>,
}

/// A body whose extent's middle is this near its frame's axis is centred on
/// it: what floats leave of a symmetric mesh does not move its placements.
pub const CENTRED_M: f64 = 1e-6;

/// Grid spacing of the grasp search, metres (finer for small objects, see [`grid`]).
const GRID_M: f64 = 0.0005;
/// Grid points along a side at most: big meshes get a coarser grid.
const GRID_MAX: usize = 256;
/// How far below the highest point a surface still counts as the top.
const FLAT_M: f64 = 0.001;

impl Surface {
    /// The surfaces of a rigid body (its collision parts; its visuals too for the footprint).
    pub fn of(body: &Link) -> Surface {
        let [bottom, top] = body
            .collisions
            .iter()
            .map(vertical_range)
            .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], [b, t]| {
                [lo.min(b), hi.max(t)]
            });
        let footprint = body
            .collisions
            .iter()
            .chain(&body.visuals)
            .map(reach)
            .fold(0.0, f64::max);
        Surface {
            bottom: if bottom.is_finite() { bottom } else { 0.0 },
            top: if top.is_finite() { top } else { 0.0 },
            footprint,
            centre: centre_of(&body.collisions),
        }
    }

    /// The suction point of `body` (the one this was measured on), in its
    /// frame; only an entity needs it, and a mesh's takes a grid seen from above.
    pub fn grasp(&self, body: &Link) -> Vector3<f64> {
        let parts = &body.collisions;
        if parts.iter().any(|p| matches!(p.shape, Shape::Mesh(_))) {
            grid_grasp(parts, self.top, self.centre)
        } else {
            primitive_grasp(parts)
        }
    }

    /// Stacking height: top less bottom.
    pub fn height(&self) -> f64 {
        self.top - self.bottom
    }
}

/// Lowest and highest z of a part in its link's frame (exact for primitives
/// at any orientation; a mesh's vertices).
fn vertical_range(p: &Part) -> [f64; 2] {
    let r = p.origin.rotation.to_rotation_matrix();
    let r = r.matrix();
    let z = p.origin.translation.z;
    // Upright (or upside down), a primitive's half height is half its size,
    // exactly: leap's own assets stand so, and their numbers must not move.
    let upright = is_upright(p);
    let half = match &p.shape {
        Shape::Box(s) if upright => s[2] / 2.0,
        Shape::Box(s) => {
            r[(2, 0)].abs() * s[0] / 2.0
                + r[(2, 1)].abs() * s[1] / 2.0
                + r[(2, 2)].abs() * s[2] / 2.0
        }
        Shape::Cylinder { length, .. } if upright => length / 2.0,
        Shape::Cylinder { radius, length } => {
            let az = r[(2, 2)];
            az.abs() * length / 2.0 + radius * (1.0 - az * az).max(0.0).sqrt()
        }
        Shape::Sphere(radius) => *radius,
        Shape::Mesh(m) => {
            return m
                .vertices
                .iter()
                .map(|v| (p.origin * Point3::from(*v)).z)
                .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], z| {
                    [lo.min(z), hi.max(z)]
                });
        }
    };
    [z - half, z + half]
}

/// Whether a part stands upright (or upside down): its z axis is the frame's.
fn is_upright(p: &Part) -> bool {
    (p.origin.rotation.to_rotation_matrix().matrix()[(2, 2)].abs() - 1.0).abs() < 1e-12
}

/// A box part's eight corners, in its link's frame.
fn box_corners<'a>(p: &'a Part, s: &'a [f64; 3]) -> impl Iterator<Item = Point3<f64>> + 'a {
    (0..8).map(move |i| {
        p.origin
            * Point3::new(
                if i & 1 == 0 { -s[0] } else { s[0] } / 2.0,
                if i & 2 == 0 { -s[1] } else { s[1] } / 2.0,
                if i & 4 == 0 { -s[2] } else { s[2] } / 2.0,
            )
    })
}

/// The middle of the parts' extent in x and y (snapped to the axis within
/// [`CENTRED_M`]).
fn centre_of(parts: &[Part]) -> Vector3<f64> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut take = |p: Point3<f64>| {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    };
    for p in parts {
        let c = p.origin.translation.vector;
        let around = |r: f64, take: &mut dyn FnMut(Point3<f64>)| {
            for (dx, dy) in [(-r, -r), (r, r)] {
                take(Point3::new(c.x + dx, c.y + dy, c.z));
            }
        };
        match &p.shape {
            Shape::Box(s) => box_corners(p, s).for_each(&mut take),
            // Upright cylinders and balls exactly; a tilted cylinder within its reach.
            Shape::Cylinder { radius, length } => {
                around(
                    if is_upright(p) {
                        *radius
                    } else {
                        radius.hypot(length / 2.0)
                    },
                    &mut take,
                );
            }
            Shape::Sphere(radius) => around(*radius, &mut take),
            Shape::Mesh(m) => m
                .vertices
                .iter()
                .for_each(|v| take(p.origin * Point3::from(*v))),
        }
    }
    if !(lo[0].is_finite() && hi[0].is_finite()) {
        return Vector3::zeros();
    }
    let snap = |v: f64| if v.abs() < CENTRED_M { 0.0 } else { v };
    Vector3::new(
        snap((lo[0] + hi[0]) / 2.0),
        snap((lo[1] + hi[1]) / 2.0),
        0.0,
    )
}

/// Farthest distance of a part from the frame's z axis (an upper bound for
/// tilted primitives).
fn reach(p: &Part) -> f64 {
    let centre = p.origin.translation.vector.xy().norm();
    match &p.shape {
        Shape::Box(s) => box_corners(p, s)
            .map(|c| c.coords.xy().norm())
            .fold(0.0, f64::max),
        Shape::Cylinder { radius, length } => centre + radius.hypot(length / 2.0),
        Shape::Sphere(radius) => centre + radius,
        Shape::Mesh(m) => m
            .vertices
            .iter()
            .map(|v| (p.origin * Point3::from(*v)).coords.xy().norm())
            .fold(0.0, f64::max),
    }
}

/// Bodies of primitives: the top centre of the highest part, nearest the
/// frame's axis on a tie (on a ring of boxes, the middle of a segment's top).
fn primitive_grasp(parts: &[Part]) -> Vector3<f64> {
    let mut best: Option<(f64, f64, Vector3<f64>)> = None;
    for p in parts {
        let top = vertical_range(p)[1];
        let xy = p.origin.translation.vector.xy().norm();
        let candidate = (
            top,
            xy,
            Vector3::new(p.origin.translation.x, p.origin.translation.y, top),
        );
        best = match best {
            Some(b) if b.0 > top + 1e-9 || ((b.0 - top).abs() <= 1e-9 && b.1 <= xy) => Some(b),
            _ => Some(candidate),
        };
    }
    best.map_or(Vector3::zeros(), |b| b.2)
}

/// A primitive as parry's shape in units of `scale` per metre (what the
/// simulator collides with), and where it sits in its part's frame: parry's
/// cylinders stand along y, a URDF's along z. `None` for a mesh.
pub fn primitive_shape(part: &Part, scale: f32) -> Option<(Isometry3<f64>, SharedShape)> {
    Some(match &part.shape {
        Shape::Box(s) => (
            part.origin,
            SharedShape::cuboid(
                s[0] as f32 / 2.0 * scale,
                s[1] as f32 / 2.0 * scale,
                s[2] as f32 / 2.0 * scale,
            ),
        ),
        Shape::Cylinder { radius, length } => {
            let z_from_y = Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                nalgebra::UnitQuaternion::from_axis_angle(
                    &Vector3::x_axis(),
                    std::f64::consts::FRAC_PI_2,
                ),
            );
            (
                part.origin * z_from_y,
                SharedShape::cylinder(*length as f32 / 2.0 * scale, *radius as f32 * scale),
            )
        }
        Shape::Sphere(r) => (part.origin, SharedShape::ball(*r as f32 * scale)),
        Shape::Mesh(_) => return None,
    })
}

/// The grid the grasp search casts on: spacing and the index range per axis,
/// with the frame's axis on a grid point.
fn grid(parts: &[Part]) -> (f64, [[i64; 2]; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in parts {
        let r = reach(p);
        let c = p.origin.translation.vector;
        for k in 0..2 {
            lo[k] = lo[k].min(c[k] - r);
            hi[k] = hi[k].max(c[k] + r);
        }
    }
    let side = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(GRID_M);
    let step = GRID_M.max(side / GRID_MAX as f64);
    let range = |k: usize| [(lo[k] / step).floor() as i64, (hi[k] / step).ceil() as i64];
    (step, [range(0), range(1)])
}

/// The grasp point on a grid seen from above: the point of the top surface
/// farthest from its edges, nearest the body's centre on a tie (the grid
/// point nearest it: a centred body's is the frame's axis).
fn grid_grasp(parts: &[Part], top: f64, centre: Vector3<f64>) -> Vector3<f64> {
    let (step, [xs, ys]) = grid(parts);
    let (nx, ny) = ((xs[1] - xs[0] + 1) as usize, (ys[1] - ys[0] + 1) as usize);
    let mut height = vec![f64::NEG_INFINITY; nx * ny];
    // Primitives by rays; meshes drawn from above ([`draw_from_above`]): what
    // a ray down at a grid point hits first is the highest triangle over it,
    // without a search tree over a scan's every triangle.
    let primitives: Vec<(Pose, SharedShape)> = parts
        .iter()
        .filter_map(|p| primitive_shape(p, 1.0))
        .map(|(at, shape)| (crate::pose::parry_of(&at), shape))
        .collect();
    if !primitives.is_empty() {
        let start = top as f32 + 0.01;
        for (j, y) in (ys[0]..=ys[1]).enumerate() {
            for (i, x) in (xs[0]..=xs[1]).enumerate() {
                let ray = Ray::new(
                    Vector::new((x as f64 * step) as f32, (y as f64 * step) as f32, start),
                    Vector::new(0.0, 0.0, -1.0),
                );
                let hit = primitives
                    .iter()
                    .filter_map(|(pose, s)| s.cast_ray(pose, &ray, f32::MAX, true))
                    .fold(f32::INFINITY, f32::min);
                if hit.is_finite() {
                    height[j * nx + i] = f64::from(start - hit);
                }
            }
        }
    }
    for p in parts {
        if let Shape::Mesh(m) = &p.shape {
            draw_from_above(p, m, step, [xs[0], ys[0]], [nx, ny], &mut height);
        }
    }
    let highest = height.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !highest.is_finite() {
        return Vector3::new(0.0, 0.0, top);
    }
    let on_top: Vec<bool> = height.iter().map(|&h| h >= highest - FLAT_M).collect();
    let (cx, cy) = (
        (centre.x / step).round() as i64,
        (centre.y / step).round() as i64,
    );
    let clearance = distance_to_outside(&on_top, nx, ny);
    let mut best: Option<(i64, i64, usize)> = None;
    for j in 0..ny {
        for i in 0..nx {
            let k = j * nx + i;
            if !on_top[k] {
                continue;
            }
            let (x, y) = (xs[0] + i as i64 - cx, ys[0] + j as i64 - cy);
            // Larger clearance first, then nearer the centre (squared grid units).
            let score = (clearance[k], -(x * x + y * y));
            if best.is_none_or(|(c, d, _)| score > (c, d)) {
                best = Some((score.0, score.1, k));
            }
        }
    }
    let Some((_, _, k)) = best else {
        return Vector3::new(0.0, 0.0, top);
    };
    let (i, j) = (k % nx, k / nx);
    Vector3::new(
        (xs[0] + i as i64) as f64 * step,
        (ys[0] + j as i64) as f64 * step,
        height[k],
    )
}

/// Raises each grid point of `height` (point (i, j) at ((x0 + i) step,
/// (y0 + j) step) in the link's frame) to the highest of `mesh`'s triangles
/// over it, at `part`'s pose: a triangle covers the points inside it or on
/// its edges, seen from above; one seen edge-on covers none (the faces
/// beside it do).
fn draw_from_above(
    part: &Part,
    mesh: &crate::assets::mesh::MeshShape,
    step: f64,
    [x0, y0]: [i64; 2],
    [nx, ny]: [usize; 2],
    height: &mut [f64],
) {
    let at: Vec<Point3<f64>> = mesh
        .vertices
        .iter()
        .map(|v| part.origin * Point3::from(*v))
        .collect();
    let cell =
        |v: f64, origin: i64, n: usize| (v / step - origin as f64).clamp(0.0, n as f64 - 1.0);
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| at[i as usize]);
        let area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
        if area == 0.0 {
            continue;
        }
        let (lo_x, hi_x) = (a.x.min(b.x).min(c.x), a.x.max(b.x).max(c.x));
        let (lo_y, hi_y) = (a.y.min(b.y).min(c.y), a.y.max(b.y).max(c.y));
        let (i0, i1) = (
            cell(lo_x, x0, nx).ceil() as usize,
            cell(hi_x, x0, nx).floor() as usize,
        );
        let (j0, j1) = (
            cell(lo_y, y0, ny).ceil() as usize,
            cell(hi_y, y0, ny).floor() as usize,
        );
        for j in j0..=j1 {
            let y = (y0 + j as i64) as f64 * step;
            for i in i0..=i1 {
                let x = (x0 + i as i64) as f64 * step;
                // Barycentric weights, of the triangle's sign where inside.
                let wa = (b.x - x) * (c.y - y) - (c.x - x) * (b.y - y);
                let wb = (c.x - x) * (a.y - y) - (a.x - x) * (c.y - y);
                let wc = area - wa - wb;
                let inside = if area > 0.0 {
                    wa >= 0.0 && wb >= 0.0 && wc >= 0.0
                } else {
                    wa <= 0.0 && wb <= 0.0 && wc <= 0.0
                };
                if inside {
                    let z = (wa * a.z + wb * b.z + wc * c.z) / area;
                    let k = j * nx + i;
                    height[k] = height[k].max(z);
                }
            }
        }
    }
}

/// Per cell, the squared distance (in cells) to the nearest cell outside the
/// mask or beyond the grid (Felzenszwalb and Huttenlocher's exact transform,
/// one pass per axis).
fn distance_to_outside(inside: &[bool], nx: usize, ny: usize) -> Vec<i64> {
    const FAR: i64 = i64::MAX / 4;
    // Columns: distance along y to an outside cell, the grid's border counting as outside.
    let mut column = vec![0i64; nx * ny];
    for i in 0..nx {
        let mut last: i64 = -1;
        for j in 0..ny {
            if !inside[j * nx + i] {
                last = j as i64;
            }
            column[j * nx + i] = j as i64 - last;
        }
        let mut next = ny as i64;
        for j in (0..ny).rev() {
            if !inside[j * nx + i] {
                next = j as i64;
            }
            let d = column[j * nx + i].min(next - j as i64);
            column[j * nx + i] = d * d;
        }
    }
    // Rows: the lower envelope of parabolas, with the border beyond both ends.
    let mut out = vec![FAR; nx * ny];
    let mut v = vec![0usize; nx];
    let mut z = vec![0f64; nx + 1];
    for j in 0..ny {
        let f = |i: usize| column[j * nx + i] as f64;
        let mut k = 0usize;
        v[0] = 0;
        z[0] = f64::NEG_INFINITY;
        z[1] = f64::INFINITY;
        for q in 1..nx {
            let meet = |p: usize| {
                ((f(q) + (q * q) as f64) - (f(p) + (p * p) as f64)) / (2.0 * (q as f64 - p as f64))
            };
            // z[0] is minus infinity, so k never passes below 0.
            let mut s = meet(v[k]);
            while s <= z[k] {
                k -= 1;
                s = meet(v[k]);
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
        }
        k = 0;
        for q in 0..nx {
            while z[k + 1] < q as f64 {
                k += 1;
            }
            let p = v[k];
            let d = (q as i64 - p as i64).pow(2) + column[j * nx + p];
            // The grid's left and right borders are outside too.
            let border = (q as i64 + 1).min(nx as i64 - q as i64).pow(2);
            out[j * nx + q] = d.min(border);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::MeshShape;
    use std::sync::Arc;

    /// An annulus (inner 15 mm, outer 30 mm, 10 mm thick, centred on its
    /// frame like Ravens' disks) as a closed triangle mesh.
    fn annulus() -> MeshShape {
        const N: u32 = 64;
        let (r0, r1, h) = (0.015, 0.030, 0.005);
        let mut vertices = Vec::new();
        for k in 0..N {
            let a = 2.0 * std::f64::consts::PI * f64::from(k) / f64::from(N);
            let (c, s) = (a.cos(), a.sin());
            vertices.extend([
                [r0 * c, r0 * s, -h],
                [r1 * c, r1 * s, -h],
                [r0 * c, r0 * s, h],
                [r1 * c, r1 * s, h],
            ]);
        }
        let mut triangles = Vec::new();
        for k in 0..N {
            let a = |i: u32| 4 * k + i;
            let b = |i: u32| 4 * ((k + 1) % N) + i;
            // Top (outward +z), bottom (-z), outer wall, inner wall.
            triangles.extend([
                [a(2), a(3), b(3)],
                [a(2), b(3), b(2)],
                [a(0), b(1), a(1)],
                [a(0), b(0), b(1)],
                [a(1), b(1), b(3)],
                [a(1), b(3), a(3)],
                [a(0), a(2), b(2)],
                [a(0), b(2), b(0)],
            ]);
        }
        MeshShape {
            file: "annulus.obj".into(),
            vertices,
            triangles,
            colors: None,
            closed: true,
            digest: String::new(),
            uvs: None,
        }
    }

    #[test]
    fn a_rings_grasp_is_the_middle_of_its_rim_seen_from_above() {
        let body = Link {
            collisions: vec![Part {
                origin: Isometry3::identity(),
                shape: Shape::Mesh(Arc::new(annulus())),
                color: [0.5; 3],
            }],
            ..Link::default()
        };
        let s = Surface::of(&body);
        let grasp = s.grasp(&body);
        assert!((s.bottom + 0.005).abs() < 1e-12 && (s.top - 0.005).abs() < 1e-12);
        assert!((s.height() - 0.01).abs() < 1e-12);
        let r = grasp.xy().norm();
        assert!((r - 0.0225).abs() < 0.0008, "mid-rim, at {r}");
        assert!((grasp.z - 0.005).abs() < 1e-5, "on top: {}", grasp.z);
        assert!((s.footprint - 0.030).abs() < 1e-9);
        assert!(annulus().volume() > 0.0);
    }

    #[test]
    fn a_body_off_its_frame_has_its_centre_and_grasp_on_the_body() {
        let ring = |at: [f64; 2]| {
            let mut m = annulus();
            for v in &mut m.vertices {
                v[0] += at[0];
                v[1] += at[1];
            }
            Link {
                collisions: vec![Part {
                    origin: Isometry3::identity(),
                    shape: Shape::Mesh(Arc::new(m)),
                    color: [0.5; 3],
                }],
                ..Link::default()
            }
        };
        // Centred: exactly on the axis, whatever the floats of its vertices.
        assert_eq!(Surface::of(&ring([0.0, 0.0])).centre, Vector3::zeros());
        let body = ring([0.05, -0.02]);
        let s = Surface::of(&body);
        assert!(
            (s.centre - Vector3::new(0.05, -0.02, 0.0)).norm() < 1e-9,
            "{}",
            s.centre
        );
        let grasp = s.grasp(&body);
        let r = (grasp - s.centre).xy().norm();
        assert!((r - 0.0225).abs() < 0.0008, "mid-rim of the body, at {r}");
        // A box beside its frame: the box's middle.
        let beside = Link {
            collisions: vec![Part {
                origin: Isometry3::translation(0.04, 0.025, 0.01),
                shape: Shape::Box([0.03, 0.02, 0.02]),
                color: [0.5; 3],
            }],
            ..Link::default()
        };
        let c = Surface::of(&beside).centre;
        assert!((c - Vector3::new(0.04, 0.025, 0.0)).norm() < 1e-12, "{c}");
    }

    #[test]
    fn primitives_are_measured_exactly_at_any_turn() {
        let lying = Part {
            origin: Isometry3::from_parts(
                nalgebra::Translation3::new(0.0, 0.0, 0.02),
                nalgebra::UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.3),
            ),
            shape: Shape::Cylinder {
                radius: 0.02,
                length: 0.1,
            },
            color: [0.5; 3],
        };
        let s = Surface::of(&Link {
            collisions: vec![lying],
            ..Link::default()
        });
        assert!(
            (s.bottom - 0.0).abs() < 1e-12 && (s.top - 0.04).abs() < 1e-12,
            "{s:?}"
        );
    }

    #[test]
    fn the_distance_transform_is_exact() {
        let (nx, ny) = (7, 5);
        let inside: Vec<bool> = (0..nx * ny).map(|k| k != 2 * nx + 3).collect();
        let d = distance_to_outside(&inside, nx, ny);
        for j in 0..ny {
            for i in 0..nx {
                let brute = [(3i64, 2i64)]
                    .iter()
                    .map(|(x, y)| (i as i64 - x).pow(2) + (j as i64 - y).pow(2))
                    .chain([
                        (i as i64 + 1).pow(2),
                        (nx as i64 - i as i64).pow(2),
                        (j as i64 + 1).pow(2),
                        (ny as i64 - j as i64).pow(2),
                    ])
                    .min()
                    .unwrap_or(0);
                assert_eq!(d[j * nx + i], brute, "({i}, {j})");
            }
        }
    }
}
