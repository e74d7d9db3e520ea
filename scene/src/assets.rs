//! The URDF assets: generated here (`worker assets --out assets/` writes them, a
//! test keeps the committed copies in sync) and loaded with urdf-rs.
//!
//! Every object's frame sits at the centre of its bottom face, so stacking is a
//! sum of heights. Shapes are URDF primitives (box, cylinder, sphere); a ring is a
//! circle of box segments, which gives it a real hole that slides over a rod.

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::kinematics::{self, SUCTION_LENGTH_M};

/// A colour, linear RGB in 0..1.
pub type Rgb = [f64; 3];

/// A URDF geometry primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Full edge lengths, metres.
    Box([f64; 3]),
    /// Along the local z axis.
    Cylinder {
        /// Radius, metres.
        radius: f64,
        /// Length along z, metres.
        length: f64,
    },
    /// A ball.
    Sphere(f64),
}

/// A placed primitive of a link, with a colour for drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    /// Pose in the link frame.
    pub origin: Isometry3<f64>,
    /// The geometry.
    pub shape: Shape,
    /// The colour (visuals only; collisions are grey).
    pub color: Rgb,
}

/// One link of an asset.
#[derive(Clone, Debug, Default)]
pub struct Link {
    /// Link name.
    pub name: String,
    /// What is drawn.
    pub visuals: Vec<Part>,
    /// What collides.
    pub collisions: Vec<Part>,
    /// Mass in kilograms (0 for fixed objects).
    pub mass: f64,
}

/// A joint between two links.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Child frame in the parent frame at zero angle.
    pub origin: Isometry3<f64>,
    /// Rotation axis (revolute joints) in the child frame; `None` for fixed joints.
    pub axis: Option<Vector3<f64>>,
}

/// A loaded asset: its links (objects have one; the arm one per joint plus tool frames).
#[derive(Clone, Debug)]
pub struct Asset {
    /// Links in file order.
    pub links: Vec<Link>,
    /// Joints in file order.
    pub joints: Vec<Joint>,
}

impl Asset {
    /// Pose of every link (relative to the first) for revolute angles `q`, taken in
    /// the order the revolute joints appear.
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        let mut k = 0;
        for j in &self.joints {
            let turn = match j.axis {
                Some(axis) => {
                    let angle = q.get(k).copied().unwrap_or(0.0);
                    k += 1;
                    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
                }
                None => UnitQuaternion::identity(),
            };
            poses[j.child] = poses[j.parent] * j.origin * turn;
        }
        poses
    }

    /// The first link (the only one, for objects).
    pub fn body(&self) -> &Link {
        &self.links[0]
    }

    /// Top of the collision geometry above the frame (objects stand on z = 0).
    pub fn height(&self) -> f64 {
        self.body()
            .collisions
            .iter()
            .map(|p| p.origin.translation.z + half_height(&p.shape))
            .fold(0.0, f64::max)
    }

    /// The point a suction cup should touch: the top centre of the highest collision
    /// part, nearest the frame's axis (on a ring, a point of its rim).
    pub fn grasp_point(&self) -> Vector3<f64> {
        let mut best: Option<(f64, f64, Vector3<f64>)> = None;
        for p in &self.body().collisions {
            let top = p.origin.translation.z + half_height(&p.shape);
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
}

/// Half the vertical extent of an upright part (object parts are turned about z only).
fn half_height(shape: &Shape) -> f64 {
    match shape {
        Shape::Box(s) => s[2] / 2.0,
        Shape::Cylinder { length, .. } => length / 2.0,
        Shape::Sphere(r) => *r,
    }
}

/// Why an asset could not be loaded.
#[derive(Debug, Error)]
pub enum AssetError {
    /// The file is missing or unreadable.
    #[error("{path}: cannot read the asset: {reason}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        reason: std::io::Error,
    },
    /// urdf-rs rejected it.
    #[error("{path}: not a valid URDF: {reason}")]
    Urdf {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// A geometry we do not draw or simulate.
    #[error("{path}: link `{link}` uses a mesh; leap assets use box, cylinder and sphere only")]
    Mesh {
        /// The file.
        path: String,
        /// The link.
        link: String,
    },
    /// A number that cannot describe a body (negative, zero or not finite).
    #[error("{path}: link `{link}`: {message}")]
    Geometry {
        /// The file.
        path: String,
        /// The link.
        link: String,
        /// What is wrong.
        message: String,
    },
}

/// Where a scene's URDF files come from.
#[derive(Clone, Debug)]
pub enum AssetSource {
    /// A folder on disk: the job file's `scene.assets`, relative to the job file.
    Dir(std::path::PathBuf),
    /// Files by their name inside the assets folder, e.g. as a coordinator sent them.
    Memory(BTreeMap<String, Vec<u8>>),
}

impl AssetSource {
    /// The assets folder a job file names.
    pub fn of_job(job: &leap_common::job::JobFile) -> AssetSource {
        let base = job.path.parent().unwrap_or(Path::new("."));
        let folder = job
            .spec
            .scene
            .as_ref()
            .map_or("../assets", |s| s.assets.as_str());
        AssetSource::Dir(base.join(folder))
    }

    /// Loads asset `name` (a path inside the assets folder).
    pub fn load(&self, name: &str) -> Result<Asset, AssetError> {
        match self {
            AssetSource::Dir(dir) => load(&dir.join(name)),
            AssetSource::Memory(files) => {
                let bytes = files.get(name).ok_or_else(|| AssetError::Io {
                    path: name.to_string(),
                    reason: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "not among the assets the coordinator sent",
                    ),
                })?;
                let text = std::str::from_utf8(bytes).map_err(|e| AssetError::Urdf {
                    path: name.to_string(),
                    reason: format!("not UTF-8 text: {e}"),
                })?;
                parse(text, name)
            }
        }
    }
}

/// Reads a URDF file with urdf-rs.
pub fn load(path: &Path) -> Result<Asset, AssetError> {
    let text = std::fs::read_to_string(path).map_err(|reason| AssetError::Io {
        path: path.display().to_string(),
        reason,
    })?;
    parse(&text, &path.display().to_string())
}

/// Parses URDF text; `name` labels errors.
pub fn parse(text: &str, name: &str) -> Result<Asset, AssetError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| AssetError::Urdf {
        path: name.to_string(),
        reason: e.to_string(),
    })?;
    let materials: BTreeMap<String, Rgb> = robot
        .materials
        .iter()
        .filter_map(|m| {
            m.color
                .as_ref()
                .map(|c| (m.name.clone(), [c.rgba[0], c.rgba[1], c.rgba[2]]))
        })
        .collect();
    if robot.links.is_empty() {
        return Err(AssetError::Urdf {
            path: name.to_string(),
            reason: "it declares no <link>; an object needs one link with its collision shapes"
                .into(),
        });
    }
    let mut links = Vec::new();
    for link in &robot.links {
        let bad = |message: String| AssetError::Geometry {
            path: name.to_string(),
            link: link.name.clone(),
            message,
        };
        let mass = link.inertial.mass.value;
        if !(mass.is_finite() && mass >= 0.0) {
            return Err(bad(format!("mass is {mass}; give kilograms, 0 or more")));
        }
        let mut out = Link {
            name: link.name.clone(),
            mass,
            ..Link::default()
        };
        for v in &link.visual {
            let color = v
                .material
                .as_ref()
                .and_then(|m| {
                    m.color
                        .as_ref()
                        .map(|c| [c.rgba[0], c.rgba[1], c.rgba[2]])
                        .or_else(|| materials.get(&m.name).copied())
                })
                .unwrap_or([0.6, 0.6, 0.6]);
            out.visuals.push(Part {
                origin: pose(&v.origin).map_err(bad)?,
                shape: shape(&v.geometry, name, &link.name)?,
                color,
            });
        }
        for c in &link.collision {
            out.collisions.push(Part {
                origin: pose(&c.origin).map_err(bad)?,
                shape: shape(&c.geometry, name, &link.name)?,
                color: [0.5, 0.5, 0.5],
            });
        }
        links.push(out);
    }
    let index = |name: &str| robot.links.iter().position(|l| l.name == name);
    let mut joints = Vec::new();
    for j in &robot.joints {
        let (Some(parent), Some(child)) = (index(&j.parent.link), index(&j.child.link)) else {
            return Err(AssetError::Urdf {
                path: name.to_string(),
                reason: format!("joint `{}` names a missing link", j.name),
            });
        };
        let axis = match j.joint_type {
            urdf_rs::JointType::Fixed => None,
            _ => Some(Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2])),
        };
        joints.push(Joint {
            parent,
            child,
            origin: pose(&j.origin).map_err(|message| AssetError::Urdf {
                path: name.to_string(),
                reason: format!("joint `{}`: {message}", j.name),
            })?,
            axis,
        });
    }
    Ok(Asset { links, joints })
}

fn pose(p: &urdf_rs::Pose) -> Result<Isometry3<f64>, String> {
    if !p.xyz.iter().chain(p.rpy.iter()).all(|v| v.is_finite()) {
        return Err(format!(
            "origin xyz {:?} rpy {:?} is not finite",
            *p.xyz, *p.rpy
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
        UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]),
    ))
}

/// Largest dimension a part may have, metres: everything stands on a 1 m table.
const MAX_PART_M: f64 = 2.0;

fn shape(g: &urdf_rs::Geometry, path: &str, link: &str) -> Result<Shape, AssetError> {
    let (shape, dims): (Shape, Vec<f64>) = match g {
        urdf_rs::Geometry::Box { size } => (Shape::Box([size[0], size[1], size[2]]), size.to_vec()),
        urdf_rs::Geometry::Cylinder { radius, length } => (
            Shape::Cylinder {
                radius: *radius,
                length: *length,
            },
            vec![*radius, *length],
        ),
        urdf_rs::Geometry::Sphere { radius } => (Shape::Sphere(*radius), vec![*radius]),
        _ => {
            return Err(AssetError::Mesh {
                path: path.to_string(),
                link: link.to_string(),
            });
        }
    };
    if dims
        .iter()
        .all(|d| d.is_finite() && *d > 0.0 && *d <= MAX_PART_M)
    {
        Ok(shape)
    } else {
        Err(AssetError::Geometry {
            path: path.to_string(),
            link: link.to_string(),
            message: format!(
                "a {} of size {dims:?}: every size must be above 0 and at most {MAX_PART_M} m",
                match shape {
                    Shape::Box(_) => "box",
                    Shape::Cylinder { .. } => "cylinder",
                    Shape::Sphere(_) => "sphere",
                }
            ),
        })
    }
}

// ---------------------------------------------------------------------------
// Generation

/// A link being written: parts as (xyz, rpy, shape, colour name).
struct LinkText {
    name: String,
    mass: f64,
    parts: Vec<([f64; 3], [f64; 3], Shape, &'static str)>,
    collision: Collision,
}

/// What a generated link collides with.
enum Collision {
    /// Nothing (arm links: drawn, not simulated).
    None,
    /// Its visual parts.
    Visuals,
    /// Other parts (xyz, rpy, shape), e.g. a star drawn with arms that stacks like a disc.
    Parts(Vec<([f64; 3], [f64; 3], Shape)>),
}

const COLORS: &[(&str, Rgb)] = &[
    ("blue", [0.078, 0.396, 0.773]),
    ("red", [0.855, 0.173, 0.173]),
    ("brown", [0.545, 0.353, 0.188]),
    ("gray", [0.62, 0.62, 0.62]),
    ("yellow", [0.953, 0.804, 0.094]),
    ("green", [0.204, 0.627, 0.263]),
    ("orange", [0.957, 0.541, 0.2]),
    ("white", [0.96, 0.96, 0.94]),
    ("charcoal", [0.25, 0.25, 0.27]),
    ("lime", [0.6, 0.85, 0.2]),
    ("black", [0.08, 0.08, 0.08]),
    ("beige", [0.86, 0.8, 0.66]),
    ("steel", [0.55, 0.6, 0.66]),
    ("dark", [0.2, 0.22, 0.25]),
    ("purple", [0.5, 0.3, 0.7]),
    ("cream", [0.93, 0.9, 0.82]),
];

fn geometry_xml(shape: &Shape) -> String {
    match shape {
        Shape::Box(s) => format!("<box size=\"{} {} {}\"/>", s[0], s[1], s[2]),
        Shape::Cylinder { radius, length } => {
            format!("<cylinder radius=\"{radius}\" length=\"{length}\"/>")
        }
        Shape::Sphere(r) => format!("<sphere radius=\"{r}\"/>"),
    }
}

fn link_xml(l: &LinkText) -> String {
    let mut s = format!("  <link name=\"{}\">\n", l.name);
    let _ = writeln!(
        s,
        "    <inertial><mass value=\"{}\"/><inertia ixx=\"0\" ixy=\"0\" ixz=\"0\" iyy=\"0\" iyz=\"0\" izz=\"0\"/></inertial>",
        l.mass
    );
    let origin = |xyz: &[f64; 3], rpy: &[f64; 3]| {
        format!(
            "<origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>",
            xyz[0], xyz[1], xyz[2], rpy[0], rpy[1], rpy[2]
        )
    };
    for (xyz, rpy, shape, color) in &l.parts {
        let _ = writeln!(
            s,
            "    <visual>{}<geometry>{}</geometry><material name=\"{color}\"/></visual>",
            origin(xyz, rpy),
            geometry_xml(shape)
        );
    }
    let collisions: Vec<([f64; 3], [f64; 3], Shape)> = match &l.collision {
        Collision::None => Vec::new(),
        Collision::Visuals => l.parts.iter().map(|(x, r, g, _)| (*x, *r, *g)).collect(),
        Collision::Parts(parts) => parts.clone(),
    };
    for (xyz, rpy, shape) in &collisions {
        let _ = writeln!(
            s,
            "    <collision>{}<geometry>{}</geometry></collision>",
            origin(xyz, rpy),
            geometry_xml(shape)
        );
    }
    s.push_str("  </link>\n");
    s
}

fn robot_xml(name: &str, links: &[LinkText], joints: &str) -> String {
    let mut s = format!(
        "<?xml version=\"1.0\"?>\n<!-- Generated by leap-sim (assets.rs); regenerate with: worker assets, out assets. -->\n<robot name=\"{name}\">\n"
    );
    let used: Vec<&str> = links
        .iter()
        .flat_map(|l| l.parts.iter().map(|p| p.3))
        .collect();
    for (color, rgb) in COLORS {
        if used.contains(color) {
            let _ = writeln!(
                s,
                "  <material name=\"{color}\"><color rgba=\"{} {} {} 1\"/></material>",
                rgb[0], rgb[1], rgb[2]
            );
        }
    }
    for l in links {
        s.push_str(&link_xml(l));
    }
    s.push_str(joints);
    s.push_str("</robot>\n");
    s
}

fn object(name: &str, mass: f64, parts: Vec<([f64; 3], [f64; 3], Shape, &'static str)>) -> String {
    robot_xml(
        name,
        &[LinkText {
            name: "base".into(),
            mass,
            parts,
            collision: Collision::Visuals,
        }],
        "",
    )
}

fn ring(outer: f64, color: &'static str) -> String {
    const INNER: f64 = 0.015;
    const THICK: f64 = 0.01;
    const SEGMENTS: usize = 16;
    let radial = outer - INNER;
    let tangential = 2.0 * outer * (PI / SEGMENTS as f64).tan();
    let mid = (outer + INNER) / 2.0;
    let parts = (0..SEGMENTS)
        .map(|k| {
            let a = 2.0 * PI * k as f64 / SEGMENTS as f64;
            (
                [mid * a.cos(), mid * a.sin(), THICK / 2.0],
                [0.0, 0.0, a],
                Shape::Box([radial, tangential, THICK]),
                color,
            )
        })
        .collect();
    object(&format!("ring_{color}"), 0.1, parts)
}

fn stand(color: &'static str) -> String {
    object(
        &format!("stand_{color}"),
        0.0,
        vec![
            (
                [0.0, 0.0, 0.005],
                [0.0; 3],
                Shape::Box([0.1, 0.1, 0.01]),
                color,
            ),
            (
                [0.0, 0.0, 0.045],
                [0.0; 3],
                Shape::Cylinder {
                    radius: 0.006,
                    length: 0.07,
                },
                color,
            ),
        ],
    )
}

fn token(name: &str, color: &'static str) -> String {
    object(
        name,
        0.05,
        vec![(
            [0.0, 0.0, 0.01],
            [0.0; 3],
            Shape::Cylinder {
                radius: 0.018,
                length: 0.02,
            },
            color,
        )],
    )
}

fn land(name: &str, color: &'static str) -> String {
    object(
        name,
        0.0,
        vec![(
            [0.0, 0.0, 0.005],
            [0.0; 3],
            Shape::Box([0.15, 0.15, 0.01]),
            color,
        )],
    )
}

fn boat() -> String {
    object(
        "boat",
        0.0,
        vec![
            (
                [0.0, 0.0, 0.005],
                [0.0; 3],
                Shape::Box([0.12, 0.07, 0.01]),
                "brown",
            ),
            (
                [0.0, 0.04, 0.0125],
                [0.0; 3],
                Shape::Box([0.12, 0.01, 0.025]),
                "beige",
            ),
            (
                [0.0, -0.04, 0.0125],
                [0.0; 3],
                Shape::Box([0.12, 0.01, 0.025]),
                "beige",
            ),
        ],
    )
}

/// Block centres of the 3x3 board in its frame: row 0 at the far side (+x), column 0 on the left (+y).
pub fn chess_block(row: usize, col: usize) -> [f64; 2] {
    [0.06 * (1.0 - row as f64), 0.06 * (1.0 - col as f64)]
}

/// Impassable blocks (row-major indices), drawn as tall black blocks.
pub const CHESS_IMPASSABLE: [usize; 3] = [0, 2, 7];

fn board() -> String {
    let mut parts = vec![(
        [0.0, 0.0, 0.005],
        [0.0; 3],
        Shape::Box([0.19, 0.19, 0.01]),
        "cream",
    )];
    for i in 0..9 {
        let [x, y] = chess_block(i / 3, i % 3);
        if CHESS_IMPASSABLE.contains(&i) {
            parts.push((
                [x, y, 0.03],
                [0.0; 3],
                Shape::Box([0.055, 0.055, 0.04]),
                "black",
            ));
        } else {
            let color = if (i / 3 + i % 3) % 2 == 0 {
                "steel"
            } else {
                "white"
            };
            parts.push((
                [x, y, 0.015],
                [0.0; 3],
                Shape::Box([0.055, 0.055, 0.01]),
                color,
            ));
        }
    }
    object("board", 0.0, parts)
}

fn star() -> String {
    // Visual: a yellow hub with five arms; collision: the same footprint as the circle.
    let mut parts = vec![(
        [0.0, 0.0, 0.0075],
        [0.0; 3],
        Shape::Cylinder {
            radius: 0.009,
            length: 0.015,
        },
        "yellow",
    )];
    for k in 0..5 {
        let a = 2.0 * PI * k as f64 / 5.0;
        parts.push((
            [0.01 * a.cos(), 0.01 * a.sin(), 0.0075],
            [0.0, 0.0, a],
            Shape::Box([0.018, 0.008, 0.015]),
            "yellow",
        ));
    }
    // Collides as one cylinder, so the star stacks like the circle.
    robot_xml(
        "star",
        &[LinkText {
            name: "base".into(),
            mass: 0.05,
            parts,
            collision: Collision::Parts(vec![(
                [0.0, 0.0, 0.0075],
                [0.0; 3],
                Shape::Cylinder {
                    radius: 0.018,
                    length: 0.015,
                },
            )]),
        }],
        "",
    )
}

fn circle() -> String {
    object(
        "circle",
        0.05,
        vec![(
            [0.0, 0.0, 0.0075],
            [0.0; 3],
            Shape::Cylinder {
                radius: 0.018,
                length: 0.015,
            },
            "purple",
        )],
    )
}

/// A cylinder from `a` to `b` in a link frame, as (xyz, rpy).
fn segment(a: Vector3<f64>, b: Vector3<f64>) -> ([f64; 3], [f64; 3], f64) {
    let v = b - a;
    let len = v.norm();
    let rot = UnitQuaternion::rotation_between(&Vector3::z(), &v)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
    let (r, p, y) = rot.euler_angles();
    let mid = (a + b) / 2.0;
    ([mid.x, mid.y, mid.z], [r, p, y], len)
}

/// The UR5 with its suction gripper: links `link0` (base) to `link6`, then `tool0`
/// and `suction`. Joint origins are the DH parameters, so URDF and
/// [`kinematics::forward`] agree (tested).
fn ur5() -> String {
    let mut links = vec![LinkText {
        name: "link0".into(),
        mass: 4.0,
        parts: vec![(
            [0.0, 0.0, 0.04],
            [0.0; 3],
            Shape::Cylinder {
                radius: 0.075,
                length: 0.08,
            },
            "dark",
        )],
        collision: Collision::None,
    }];
    let mut joints = String::new();
    for i in 0..6 {
        // Link i+1's frame is DH frame i+1; the next joint sits at dh_fixed(i+1) from it.
        let next = kinematics::dh_fixed(i);
        let mut parts = vec![(
            [0.0, 0.0, 0.0],
            [0.0; 3],
            Shape::Cylinder {
                radius: 0.055,
                length: 0.11,
            },
            if i % 2 == 0 { "steel" } else { "dark" },
        )];
        let end = next.translation.vector;
        if end.norm() > 1e-6 {
            let (xyz, rpy, len) = segment(Vector3::zeros(), end);
            parts.push((
                xyz,
                rpy,
                Shape::Cylinder {
                    radius: 0.045,
                    length: len,
                },
                "steel",
            ));
        }
        links.push(LinkText {
            name: format!("link{}", i + 1),
            mass: 2.0,
            parts,
            collision: Collision::None,
        });
        let origin = if i == 0 {
            Isometry3::identity()
        } else {
            kinematics::dh_fixed(i - 1)
        };
        let (r, p, y) = origin.rotation.euler_angles();
        let t = origin.translation.vector;
        let _ = writeln!(
            joints,
            "  <joint name=\"joint{}\" type=\"revolute\"><parent link=\"link{i}\"/><child link=\"link{}\"/><origin xyz=\"{} {} {}\" rpy=\"{r} {p} {y}\"/><axis xyz=\"0 0 1\"/><limit lower=\"-6.283\" upper=\"6.283\" effort=\"150\" velocity=\"3.15\"/></joint>",
            i + 1,
            i + 1,
            t.x,
            t.y,
            t.z
        );
    }
    let flange = kinematics::dh_fixed(5);
    links.push(LinkText {
        name: "tool0".into(),
        mass: 0.1,
        parts: vec![(
            [0.0, 0.0, SUCTION_LENGTH_M / 2.0],
            [0.0; 3],
            Shape::Cylinder {
                radius: 0.012,
                length: SUCTION_LENGTH_M,
            },
            "gray",
        )],
        collision: Collision::None,
    });
    links.push(LinkText {
        name: "suction".into(),
        mass: 0.01,
        parts: vec![(
            [0.0, 0.0, -0.002],
            [0.0; 3],
            Shape::Cylinder {
                radius: 0.004,
                length: 0.004,
            },
            "black",
        )],
        collision: Collision::Visuals,
    });
    let _ = writeln!(
        joints,
        "  <joint name=\"flange\" type=\"fixed\"><parent link=\"link6\"/><child link=\"tool0\"/><origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/></joint>",
        flange.translation.x, flange.translation.y, flange.translation.z
    );
    let _ = writeln!(
        joints,
        "  <joint name=\"suction_tip\" type=\"fixed\"><parent link=\"tool0\"/><child link=\"suction\"/><origin xyz=\"0 0 {SUCTION_LENGTH_M}\" rpy=\"0 0 0\"/></joint>"
    );
    robot_xml("ur5_suction", &links, &joints)
}

/// Every generated asset: (path inside `assets/`, URDF text).
pub fn generate() -> Vec<(String, String)> {
    vec![
        ("ur5/ur5_suction.urdf".into(), ur5()),
        ("hanoi/stand_blue.urdf".into(), stand("blue")),
        ("hanoi/stand_red.urdf".into(), stand("red")),
        ("hanoi/stand_brown.urdf".into(), stand("brown")),
        ("hanoi/ring_gray.urdf".into(), ring(0.030, "gray")),
        ("hanoi/ring_yellow.urdf".into(), ring(0.035, "yellow")),
        ("hanoi/ring_green.urdf".into(), ring(0.040, "green")),
        ("river/red_land.urdf".into(), land("red_land", "red")),
        ("river/green_land.urdf".into(), land("green_land", "green")),
        ("river/boat.urdf".into(), boat()),
        ("river/human.urdf".into(), token("human", "orange")),
        ("river/sheep.urdf".into(), token("sheep", "white")),
        ("river/wolf.urdf".into(), token("wolf", "charcoal")),
        ("river/grass.urdf".into(), token("grass", "lime")),
        ("chess/board.urdf".into(), board()),
        ("chess/star.urdf".into(), star()),
        ("chess/circle.urdf".into(), circle()),
    ]
}

/// Writes every generated asset under `dir`.
pub fn write_all(dir: &Path) -> std::io::Result<usize> {
    let assets = generate();
    for (path, text) in &assets {
        let file = dir.join(path);
        let named =
            |e: std::io::Error| std::io::Error::new(e.kind(), format!("{}: {e}", file.display()));
        if let Some(parent) = file.parent() {
            std::fs::create_dir_all(parent).map_err(named)?;
        }
        std::fs::write(&file, text).map_err(named)?;
    }
    Ok(assets.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_assets() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets")
    }

    #[test]
    fn committed_assets_match_the_generator() {
        for (path, text) in generate() {
            let committed =
                std::fs::read_to_string(repo_assets().join(&path)).unwrap_or_else(|_| {
                    panic!("assets/{path} is missing: run `worker assets --out assets`")
                });
            assert_eq!(
                committed, text,
                "assets/{path} is stale: run `worker assets --out assets`"
            );
        }
    }

    #[test]
    fn every_asset_parses_with_urdf_rs() {
        for (path, text) in generate() {
            let asset = parse(&text, &path).expect("parses");
            assert!(!asset.links.is_empty(), "{path}");
        }
    }

    #[test]
    fn rings_have_holes_and_stack_by_thickness() {
        let ring = parse(&ring(0.030, "gray"), "ring").expect("parses");
        assert!((ring.height() - 0.01).abs() < 1e-12);
        let inner = ring
            .body()
            .collisions
            .iter()
            .map(|p| p.origin.translation.vector.xy().norm() - 0.0075)
            .fold(f64::INFINITY, f64::min);
        assert!(
            inner > 0.006 + 0.005,
            "the hole clears a rod of radius 6 mm"
        );
        let g = ring.grasp_point();
        assert!(
            g.xy().norm() > 0.015 && (g.z - 0.01).abs() < 1e-12,
            "grasp on the rim: {g}"
        );
    }

    /// The URDF chain (joint origins, z axes) reproduces the DH forward kinematics.
    #[test]
    fn ur5_urdf_matches_dh() {
        let arm = parse(&ur5(), "ur5").expect("parses");
        let q = [0.3, -1.1, 1.4, -0.9, -1.57, 0.7];
        let poses = arm.link_poses(&q);
        let tool0 = arm
            .links
            .iter()
            .position(|l| l.name == "tool0")
            .expect("tool0");
        let pose = poses[tool0];
        let dh = kinematics::forward(&q);
        assert!((pose.translation.vector - dh.translation.vector).norm() < 1e-9);
        assert!(pose.rotation.angle_to(&dh.rotation) < 1e-9);
    }
}
