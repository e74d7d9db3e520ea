//! The scene as triangles: the table, the arm at its joints, fixed objects
//! and entities, each triangle with its colour and whether it may be culled.

use nalgebra::{Isometry3, Point3, Vector3};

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
    pub(super) fn cullable(&self, i: usize) -> bool {
        self.cullable.get(i).copied().unwrap_or(false)
    }

    /// Adds a primitive at `pose`.
    pub fn add_part(&mut self, pose: &Isometry3<f64>, part: &Part) {
        self.add_part_with(pose, part, CYLINDER_SIDES);
    }

    /// [`Mesh::add_part`], a cylinder drawn as a prism of `sides` sides.
    fn add_part_with(&mut self, pose: &Isometry3<f64>, part: &Part, sides: usize) {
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
                let n = sides.max(3);
                let h = length / 2.0;
                let rim = |k: usize, z: f64| {
                    let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                    at(radius * a.cos(), radius * a.sin(), z)
                };
                for k in 0..n {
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

/// Sides of a drawn cylinder in the Ravens views (640 pixels wide) and the heightmap.
const CYLINDER_SIDES: usize = 24;

/// The sides a cylinder is drawn with in images `width` pixels wide: as
/// many per pixel of width as in the Ravens views, at least 12 (a multiple
/// of 4). The prism's edge then stays as far inside the circle in pixels:
/// at 256 pixels, half the triangles of the arm (most of what is drawn over
/// the table) for a rim within a third of a pixel of the circle.
pub(super) fn cylinder_sides(width: usize) -> usize {
    (CYLINDER_SIDES * width)
        .div_ceil(640)
        .clamp(12, CYLINDER_SIDES)
        .next_multiple_of(4)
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
    scene_mesh_with(model, poses, joints, CYLINDER_SIDES)
}

/// [`scene_mesh`] with cylinders of `sides` sides ([`cylinder_sides`]).
pub(super) fn scene_mesh_with(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    sides: usize,
) -> Mesh {
    let mut mesh = table();
    mesh.background = mesh.triangles.len();
    // The arm next: at home it is the same in every scene (fixed objects move
    // with the layout), and most of what a camera draws over the table.
    let links = model.arm.link_poses(joints);
    for (link, pose) in model.arm.links.iter().zip(&links) {
        let world = world_from_base() * pose;
        for part in &link.visuals {
            mesh.add_part_with(&world, part, sides);
        }
    }
    if joints.map(f64::to_bits) == model.home_joints().map(f64::to_bits) {
        mesh.background = mesh.triangles.len();
    }
    // Objects at the scene's triangle budget each (the arm is primitives).
    let objects = (model.fixed.iter().map(|f| (&f.name, &f.asset)))
        .chain(model.entities.iter().map(|e| (&e.name, &e.asset)));
    for (name, asset) in objects {
        if let Some(p) = poses.get(name) {
            let parts =
                super::simplify::within_budget(&asset.body().visuals, model.drawn_triangles);
            for part in parts.iter() {
                mesh.add_part_with(&p.isometry(), part, sides);
            }
        }
    }
    mesh.closed = true;
    mesh
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    pub(in crate::render) fn block_mesh(x: f64, y: f64, size: f64) -> Mesh {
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
            for sides in [CYLINDER_SIDES, cylinder_sides(256)] {
                let mut mesh = Mesh::default();
                mesh.add_part_with(&pose, &part, sides);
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
    }

    #[test]
    fn cylinders_have_as_many_sides_per_pixel_as_in_the_ravens_views() {
        assert_eq!(cylinder_sides(640), CYLINDER_SIDES);
        assert_eq!(cylinder_sides(1280), CYLINDER_SIDES);
        assert_eq!(cylinder_sides(480), 20);
        assert_eq!(cylinder_sides(256), 12);
        assert_eq!(cylinder_sides(64), 12);
        let mut mesh = Mesh::default();
        let part = Part {
            origin: Isometry3::identity(),
            shape: Shape::Cylinder {
                radius: 0.05,
                length: 0.1,
            },
            color: [0.5, 0.5, 0.5],
        };
        mesh.add_part_with(&Isometry3::identity(), &part, 12);
        assert_eq!(mesh.triangles.len(), 4 * 12);
    }
}
