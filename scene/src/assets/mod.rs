//! The URDF assets: what an asset is (links of primitive and mesh parts, joints),
//! where its files come from ([`source`]: a folder or the bytes a coordinator
//! sent, paths confined to the assets folder, `package://` URIs), how a URDF
//! is read ([`urdf`], urdf-rs) and its meshes ([`mesh`], OBJ with MTL, STL and
//! COLLADA through mesh-loader), and the primitive assets leap generates for
//! its own puzzles ([`generate`]).
//!
//! An object (a fixed object or an entity) is rigid: its links hang on fixed
//! joints and are merged into one body ([`Asset::body`]). Only the arm moves.

use std::sync::Arc;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use thiserror::Error;

pub mod generate;
pub mod library;
pub mod mesh;
pub mod source;
pub mod texture;
pub mod urdf;
pub mod xml_depth;

pub use generate::{CHESS_IMPASSABLE, chess_block, generate, write_all};
pub use mesh::{DEFAULT_MAX_TRIANGLES, MeshShape, Shell};
pub use source::{AssetSource, LoadOptions, Recorded, identity, read_assets, read_assets_in};
pub use urdf::{load, parse, parse_with};

/// A colour, linear RGB in 0..1.
pub type Rgb = [f64; 3];

/// A part's geometry: a URDF primitive or a triangle mesh.
#[derive(Clone, Debug, PartialEq)]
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
    /// Triangles from a mesh file, scaled to metres, in the part's frame.
    Mesh(Arc<MeshShape>),
}

impl Shape {
    /// The word a URDF uses for it.
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Box(_) => "box",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Sphere(_) => "sphere",
            Shape::Mesh(_) => "mesh",
        }
    }
}

/// A placed part of a link, with a colour for drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    /// Pose in the link frame.
    pub origin: Isometry3<f64>,
    /// The geometry.
    pub shape: Shape,
    /// The colour (visuals only; collisions are grey). A mesh's own per-face
    /// colours, where its file has materials and the URDF gives none, win.
    pub color: Rgb,
}

/// Mass and inertia as a URDF `<inertial>` gives them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Centre of mass and inertia frame in the link frame.
    pub origin: Isometry3<f64>,
    /// Kilograms.
    pub mass: f64,
    /// `ixx ixy ixz iyy iyz izz`, kg m^2, about `origin`.
    pub inertia: [f64; 6],
}

impl Inertial {
    /// Whether the URDF gives an inertia (ours write zeros: the simulator then
    /// derives it from the collision shapes).
    pub fn has_inertia(&self) -> bool {
        self.inertia[0] > 0.0 || self.inertia[3] > 0.0 || self.inertia[5] > 0.0
    }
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
    /// The URDF's inertia, where it gives one.
    pub inertial: Option<Inertial>,
}

/// A joint between two links.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Its name in the URDF.
    pub name: String,
    /// Index of the parent link.
    pub parent: usize,
    /// Index of the child link.
    pub child: usize,
    /// Child frame in the parent frame at zero angle.
    pub origin: Isometry3<f64>,
    /// Rotation axis (revolute joints) in the child frame; `None` for fixed joints.
    pub axis: Option<Vector3<f64>>,
}

/// A loaded asset: its links (the arm has one per joint plus tool frames) and
/// the rigid body of its root.
#[derive(Clone, Debug)]
pub struct Asset {
    /// Links in file order.
    pub links: Vec<Link>,
    /// Joints in file order.
    pub joints: Vec<Joint>,
    /// The root link with every link hanging from it on fixed joints merged in
    /// (parts moved into the root's frame, masses added): what an object is.
    pub rigid: Link,
    /// The first joint that is not fixed, if any (an object must have none).
    pub movable_joint: Option<String>,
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

    /// The rigid body an object is (its links on fixed joints, merged).
    pub fn body(&self) -> &Link {
        &self.rigid
    }

    /// Every visual drawn in `colour`: its meshes' own colours and
    /// textures give way.
    pub fn recolour(&mut self, colour: Rgb) {
        for link in self
            .links
            .iter_mut()
            .chain(std::iter::once(&mut self.rigid))
        {
            for part in &mut link.visuals {
                part.color = colour;
                if let Shape::Mesh(m) = &part.shape
                    && m.colors.is_some()
                {
                    part.shape = Shape::Mesh(Arc::new(m.uncoloured()));
                }
            }
        }
    }
}

/// Why an asset could not be loaded. Every message starts with the file (and,
/// where the fault is in a URDF element, its line).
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
    /// A number that cannot describe a body (negative, zero or not finite).
    #[error("{path}: link `{link}`: {message}")]
    Geometry {
        /// The file (with `:LINE` where known).
        path: String,
        /// The link.
        link: String,
        /// What is wrong.
        message: String,
    },
    /// A mesh a link names cannot be used.
    #[error("{path}: link `{link}`: mesh {file}: {message}")]
    Mesh {
        /// The URDF (with `:LINE` of the `<mesh>` element).
        path: String,
        /// The link.
        link: String,
        /// The mesh file as the URDF names it.
        file: String,
        /// What is wrong and what to do.
        message: String,
    },
}
