//! Reading a URDF (urdf-rs) into an [`Asset`]: primitives and meshes, several
//! `<visual>` and `<collision>` elements per link, `<material>` colours (named
//! at the robot or inline), `<inertial>` mass and inertia, and links on fixed
//! joints merged into one rigid body.
//!
//! roxmltree reads the same text first, for what urdf-rs does not keep: the
//! line of every element, so that an error names where in the URDF it is. Like
//! pybullet, a number list written with commas (`rgba="0.6, 0.4, 0.3 1"`, as
//! Ravens' stand has) is read as if spaces separated it.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::mesh::{self, MeshShape};
use super::source::{AssetSource, Files, LoadOptions, MAX_TEXT_BYTES, resolve};
use super::{Asset, AssetError, Inertial, Joint, Link, Part, Rgb, Shape};

/// Largest dimension a primitive may have, metres: everything stands on a 1 m table.
const MAX_PART_M: f64 = 2.0;

/// The colour of a visual that names none.
const DEFAULT_COLOR: Rgb = [0.6, 0.6, 0.6];

/// Reads a URDF file from disk, its meshes beside it.
pub fn load(path: &Path) -> Result<Asset, AssetError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    load_asset(
        &AssetSource::Dir(dir.to_path_buf()),
        &name,
        &LoadOptions::default(),
    )
    .map_err(|e| relabel(e, &name, &path.display().to_string()))
}

/// Loads asset `name` (inside the assets folder `files` reads) with its meshes.
pub fn load_asset(
    files: &dyn Files,
    name: &str,
    options: &LoadOptions,
) -> Result<Asset, AssetError> {
    let name = resolve("", name, &options.packages).map_err(|reason| AssetError::Io {
        path: name.to_string(),
        reason: std::io::Error::new(std::io::ErrorKind::InvalidInput, reason),
    })?;
    let bytes = files
        .read(&name, MAX_TEXT_BYTES)
        .map_err(|reason| AssetError::Io {
            path: name.clone(),
            reason,
        })?;
    let text = String::from_utf8(bytes).map_err(|e| AssetError::Urdf {
        path: name.clone(),
        reason: format!("not UTF-8 text: {e}"),
    })?;
    parse_with(&text, &name, files, options)
}

/// Parses URDF text that uses primitives only; `name` labels errors.
pub fn parse(text: &str, name: &str) -> Result<Asset, AssetError> {
    parse_with(
        text,
        name,
        &AssetSource::Memory(BTreeMap::new()),
        &LoadOptions::default(),
    )
}

/// Parses URDF text named `name` (inside the assets folder), reading its
/// meshes through `files`.
pub fn parse_with(
    text: &str,
    name: &str,
    files: &dyn Files,
    options: &LoadOptions,
) -> Result<Asset, AssetError> {
    super::xml_depth::check(text).map_err(|(line, reason)| AssetError::Urdf {
        path: format!("{name}:{line}"),
        reason,
    })?;
    let lines = Lines::of(text, name)?;
    let text = lines.commas_as_spaces(text);
    let robot = urdf_rs::read_from_string(&text).map_err(|e| AssetError::Urdf {
        path: name.to_string(),
        reason: e.to_string(),
    })?;
    let materials: BTreeMap<String, Rgb> = robot
        .materials
        .iter()
        .filter_map(|m| m.color.as_ref().map(|c| (m.name.clone(), rgb(c))))
        .collect();
    let textures: BTreeMap<String, String> = robot
        .materials
        .iter()
        .filter_map(|m| {
            m.texture
                .as_ref()
                .map(|t| (m.name.clone(), t.filename.clone()))
        })
        .collect();
    if robot.links.is_empty() {
        return Err(AssetError::Urdf {
            path: name.to_string(),
            reason: "it declares no <link>; an object needs one link with its collision shapes"
                .into(),
        });
    }
    // One parse per mesh file and scale, shared by the visual and the collision.
    let mut meshes: BTreeMap<(String, [u64; 3]), Arc<MeshShape>> = BTreeMap::new();
    let mut links = Vec::new();
    for link in &robot.links {
        let at = |kind: Element, k: usize| lines.of_element(&link.name, kind, k);
        let bad = |line: Option<usize>, message: String| AssetError::Geometry {
            path: with_line(name, line),
            link: link.name.clone(),
            message,
        };
        let mass = link.inertial.mass.value;
        if !(mass.is_finite() && mass >= 0.0) {
            return Err(bad(
                at(Element::Inertial, 0),
                format!("mass is {mass}; give kilograms, 0 or more"),
            ));
        }
        let i = &link.inertial.inertia;
        let inertia = [i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
        if !inertia.iter().all(|v| v.is_finite())
            || [inertia[0], inertia[3], inertia[5]]
                .iter()
                .any(|v| *v < 0.0)
        {
            return Err(bad(
                at(Element::Inertial, 0),
                format!("inertia {inertia:?} must be finite, its diagonal 0 or more"),
            ));
        }
        let inertial = Inertial {
            origin: pose(&link.inertial.origin).map_err(|m| bad(at(Element::Inertial, 0), m))?,
            mass,
            inertia,
        };
        let mut out = Link {
            name: link.name.clone(),
            mass,
            inertial: inertial.has_inertia().then_some(inertial),
            ..Link::default()
        };
        let mut geometry = |g: &urdf_rs::Geometry, line: Option<usize>| {
            shape(g, name, &link.name, line, files, options, &mut meshes)
        };
        for (k, v) in link.visual.iter().enumerate() {
            let line = at(Element::Visual, k);
            let color = v.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(rgb)
                    .or_else(|| materials.get(&m.name).copied())
            });
            let mut shape = geometry(&v.geometry, line)?;
            // The URDF's colour, where it gives one, paints the whole mesh.
            if let (Some(_), Shape::Mesh(m)) = (color, &shape)
                && m.colors.is_some()
            {
                shape = Shape::Mesh(Arc::new(m.uncoloured()));
            }
            // Its texture, where it gives one, colours a mesh face by face
            // (a primitive, or a mesh without texture coordinates, keeps the colour).
            let texture = v.material.as_ref().and_then(|m| {
                m.texture
                    .as_ref()
                    .map(|t| t.filename.clone())
                    .or_else(|| textures.get(&m.name).cloned())
            });
            if let (Some(file), Shape::Mesh(m)) = (&texture, &shape) {
                let fail = |message: String| AssetError::Mesh {
                    path: with_line(name, line),
                    link: link.name.clone(),
                    file: m.file.clone(),
                    message,
                };
                let resolved = resolve(name, file, &options.packages).map_err(fail)?;
                let image = super::texture::load(files, &resolved).map_err(fail)?;
                if let Some(textured) = m.textured(&image) {
                    shape = Shape::Mesh(Arc::new(textured));
                }
            }
            out.visuals.push(Part {
                origin: pose(&v.origin).map_err(|m| bad(line, m))?,
                shape,
                color: color.unwrap_or(DEFAULT_COLOR),
            });
        }
        for (k, c) in link.collision.iter().enumerate() {
            let line = at(Element::Collision, k);
            let shape = match geometry(&c.geometry, line)? {
                // Collisions are never drawn: their colours are not kept.
                Shape::Mesh(m) if m.colors.is_some() => Shape::Mesh(Arc::new(m.uncoloured())),
                s => s,
            };
            out.collisions.push(Part {
                origin: pose(&c.origin).map_err(|m| bad(line, m))?,
                shape,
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
            name: j.name.clone(),
            parent,
            child,
            origin: pose(&j.origin).map_err(|message| AssetError::Urdf {
                path: name.to_string(),
                reason: format!("joint `{}`: {message}", j.name),
            })?,
            axis,
        });
    }
    let rigid = merge_fixed(&links, &joints);
    let movable_joint = joints
        .iter()
        .find(|j| j.axis.is_some())
        .map(|j| j.name.clone());
    Ok(Asset {
        links,
        joints,
        rigid,
        movable_joint,
    })
}

/// The root link (no joint's child) with every link reachable from it over
/// fixed joints moved into its frame. Several links with inertias do not add
/// up to one here: the merged body then takes its inertia from its shapes.
fn merge_fixed(links: &[Link], joints: &[Joint]) -> Link {
    let root = (0..links.len())
        .find(|&i| !joints.iter().any(|j| j.child == i))
        .unwrap_or(0);
    let mut body = links[root].clone();
    let mut frontier = vec![(root, Isometry3::identity())];
    let mut seen = vec![false; links.len()];
    seen[root] = true;
    let mut with_inertia = usize::from(body.inertial.is_some());
    while let Some((at, pose)) = frontier.pop() {
        for j in joints.iter().filter(|j| j.parent == at && j.axis.is_none()) {
            if seen[j.child] {
                continue;
            }
            seen[j.child] = true;
            let child_pose: Isometry3<f64> = pose * j.origin;
            let child = &links[j.child];
            let moved = |p: &Part| Part {
                origin: child_pose * p.origin,
                ..p.clone()
            };
            body.visuals.extend(child.visuals.iter().map(moved));
            body.collisions.extend(child.collisions.iter().map(moved));
            body.mass += child.mass;
            with_inertia += usize::from(child.inertial.is_some());
            frontier.push((j.child, child_pose));
        }
    }
    if with_inertia > 1 || (with_inertia == 1 && body.inertial.is_none()) {
        body.inertial = None;
    }
    body
}

fn rgb(c: &urdf_rs::Color) -> Rgb {
    [c.rgba[0], c.rgba[1], c.rgba[2]]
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

fn with_line(path: &str, line: Option<usize>) -> String {
    match line {
        Some(l) => format!("{path}:{l}"),
        None => path.to_string(),
    }
}

fn shape(
    g: &urdf_rs::Geometry,
    path: &str,
    link: &str,
    line: Option<usize>,
    files: &dyn Files,
    options: &LoadOptions,
    meshes: &mut BTreeMap<(String, [u64; 3]), Arc<MeshShape>>,
) -> Result<Shape, AssetError> {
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
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let scale = scale.as_ref().map_or([1.0; 3], |s| [s[0], s[1], s[2]]);
            let fail = |message: String| AssetError::Mesh {
                path: with_line(path, line),
                link: link.to_string(),
                file: filename.clone(),
                message,
            };
            let file = resolve(path, filename, &options.packages).map_err(fail)?;
            let key = (file.clone(), scale.map(f64::to_bits));
            let mesh = match meshes.get(&key) {
                Some(m) => m.clone(),
                None => {
                    let m = Arc::new(mesh::load(files, &file, scale, options).map_err(fail)?);
                    meshes.insert(key, m.clone());
                    m
                }
            };
            return Ok(Shape::Mesh(mesh));
        }
        urdf_rs::Geometry::Capsule { .. } => {
            return Err(AssetError::Geometry {
                path: with_line(path, line),
                link: link.to_string(),
                message: "a capsule: leap reads box, cylinder, sphere and mesh geometry; write it as a cylinder and two spheres".into(),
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
            path: with_line(path, line),
            link: link.to_string(),
            message: format!(
                "a {} of size {dims:?}: every size must be above 0 and at most {MAX_PART_M} m",
                shape.kind()
            ),
        })
    }
}

/// Asset errors named after `from` (a bare name) relabelled with `to` (a path).
fn relabel(e: AssetError, from: &str, to: &str) -> AssetError {
    let fix = |p: String| p.replacen(from, to, 1);
    match e {
        AssetError::Io { path, reason } => AssetError::Io {
            path: fix(path),
            reason,
        },
        AssetError::Urdf { path, reason } => AssetError::Urdf {
            path: fix(path),
            reason,
        },
        AssetError::Geometry {
            path,
            link,
            message,
        } => AssetError::Geometry {
            path: fix(path),
            link,
            message,
        },
        AssetError::Mesh {
            path,
            link,
            file,
            message,
        } => AssetError::Mesh {
            path: fix(path),
            link,
            file,
            message,
        },
    }
}

/// The kinds of link children whose lines are kept.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Element {
    Inertial,
    Visual,
    Collision,
}

/// Where the elements of a URDF are: per link, the line of its k-th visual,
/// collision and inertial; and the number lists written with commas.
struct Lines {
    of: BTreeMap<(String, Element), Vec<usize>>,
    commas: Vec<std::ops::Range<usize>>,
}

impl Lines {
    fn of(text: &str, name: &str) -> Result<Lines, AssetError> {
        let doc = roxmltree::Document::parse(text).map_err(|e| AssetError::Urdf {
            path: format!("{name}:{}", e.pos().row),
            reason: format!("not well-formed XML: {e}"),
        })?;
        let mut of: BTreeMap<(String, Element), Vec<usize>> = BTreeMap::new();
        let mut commas = Vec::new();
        for node in doc.descendants().filter(|n| n.is_element()) {
            for a in node.attributes() {
                if matches!(a.name(), "rgba" | "xyz" | "rpy" | "size" | "scale")
                    && a.value().contains(',')
                {
                    commas.push(a.range_value());
                }
            }
            if node.tag_name().name() != "link" {
                continue;
            }
            let link = node.attribute("name").unwrap_or_default().to_string();
            for child in node.children().filter(|n| n.is_element()) {
                let kind = match child.tag_name().name() {
                    "visual" => Element::Visual,
                    "collision" => Element::Collision,
                    "inertial" => Element::Inertial,
                    _ => continue,
                };
                // The line of the geometry itself where there is one.
                let at = child
                    .descendants()
                    .find(|n| n.tag_name().name() == "mesh")
                    .unwrap_or(child);
                let line = doc.text_pos_at(at.range().start).row as usize;
                of.entry((link.clone(), kind)).or_default().push(line);
            }
        }
        Ok(Lines { of, commas })
    }

    fn of_element(&self, link: &str, kind: Element, k: usize) -> Option<usize> {
        self.of
            .get(&(link.to_string(), kind))
            .and_then(|l| l.get(k))
            .copied()
    }

    /// The text with the commas of number lists read as spaces.
    fn commas_as_spaces(&self, text: &str) -> String {
        if self.commas.is_empty() {
            return text.to_string();
        }
        let mut bytes = text.as_bytes().to_vec();
        for r in &self.commas {
            for b in &mut bytes[r.clone()] {
                if *b == b',' {
                    *b = b' ';
                }
            }
        }
        String::from_utf8(bytes).unwrap_or_else(|_| text.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn source(list: &[(&str, &str)]) -> AssetSource {
        AssetSource::Memory(
            list.iter()
                .map(|(n, b)| (n.to_string(), b.as_bytes().to_vec()))
                .collect(),
        )
    }

    const TETRA_OBJ: &str =
        "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

    /// Ravens' stand: one base with rods on fixed joints, colours written with
    /// commas, merged into one rigid body in the root's frame.
    #[test]
    fn links_on_fixed_joints_merge_into_one_body() {
        let urdf = r#"<robot name="stand">
  <link name="base"><inertial><mass value="0.1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><geometry><box size=".12 .12 .01"/></geometry><material name="brown"><color rgba="0.6, 0.45, 0.37 1"/></material></visual>
    <collision><geometry><box size=".12 .12 .01"/></geometry></collision></link>
  <link name="side"><inertial><mass value="0.2"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 -0.12 0"/><geometry><cylinder radius="0.005" length="0.05"/></geometry></visual>
    <collision><origin xyz="0 -0.12 0"/><geometry><cylinder radius="0.005" length="0.05"/></geometry></collision></link>
  <joint name="base-side" type="fixed"><origin xyz="0 0 0.03" rpy="0 0 0"/><parent link="base"/><child link="side"/></joint>
</robot>"#;
        let a = parse(urdf, "stand.urdf").expect("parses");
        assert_eq!(a.links.len(), 2);
        let body = a.body();
        assert_eq!(body.collisions.len(), 2);
        assert!((body.mass - 0.3).abs() < 1e-12);
        let rod = &body.collisions[1];
        assert!((rod.origin.translation.vector - Vector3::new(0.0, -0.12, 0.03)).norm() < 1e-12);
        assert_eq!(body.visuals[0].color, [0.6, 0.45, 0.37]);
        assert!(a.movable_joint.is_none());
        assert!(
            body.inertial.is_some(),
            "only the root has an inertia: kept"
        );
    }

    #[test]
    fn a_mesh_resolves_beside_its_urdf_and_takes_the_urdfs_colour() {
        let urdf = r#"<robot name="t"><link name="base">
  <inertial><mass value="0.1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  <visual><geometry><mesh filename="t.obj" scale="0.001 0.001 0.001"/></geometry><material name="red"><color rgba="1 0 0 1"/></material></visual>
  <visual><origin xyz="0 0 0.02"/><geometry><mesh filename="package://shapes/t.obj" scale="0.001 0.001 0.001"/></geometry></visual>
  <collision><geometry><mesh filename="t.obj" scale="0.001 0.001 0.001"/></geometry></collision>
</link></robot>"#;
        let src = source(&[("objs/t.urdf", urdf), ("objs/t.obj", TETRA_OBJ)]);
        let options = LoadOptions {
            packages: BTreeMap::from([("shapes".to_string(), "objs".to_string())]),
            ..LoadOptions::default()
        };
        let a = load_asset(&src, "objs/t.urdf", &options).expect("loads");
        let body = a.body();
        assert_eq!(body.visuals.len(), 2);
        assert_eq!(body.visuals[0].color, [1.0, 0.0, 0.0]);
        let Shape::Mesh(m) = &body.collisions[0].shape else {
            panic!("a mesh collision");
        };
        assert_eq!(m.file, "objs/t.obj");
        assert!(m.closed);
        let far = m.vertices.iter().map(|v| v[0]).fold(0.0, f64::max);
        assert!((far - 0.01).abs() < 1e-12, "millimetres scaled: {far}");
    }

    /// A URDF `<texture>` colours a mesh face by face: the texel under each
    /// triangle's centroid; an MTL's `map_Kd` does the same without the URDF.
    #[test]
    fn textures_become_per_triangle_colours() {
        // Two triangles, one in the texture's top-left quarter (red), one in
        // its bottom-right (white).
        let obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0.1 0.9\nvt 0.3 0.9\nvt 0.1 0.6\nvt 0.9 0.1\nusemtl skin\nf 1/1 2/2 3/3\nf 2/4 4/4 3/4\n";
        let png = super::super::texture::tests::quad_png();
        let urdf = r#"<robot name="t"><link name="base">
  <inertial><mass value="0.1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  <visual><geometry><mesh filename="t.obj"/></geometry><material name="skin"><texture filename="skin.png"/></material></visual>
</link></robot>"#;
        let mut files: BTreeMap<String, Vec<u8>> = [("a/t.urdf", urdf), ("a/t.obj", obj)]
            .iter()
            .map(|(n, b)| (n.to_string(), b.as_bytes().to_vec()))
            .collect();
        files.insert("a/skin.png".into(), png.clone());
        let colours = |files: &BTreeMap<String, Vec<u8>>| {
            let a = load_asset(
                &AssetSource::Memory(files.clone()),
                "a/t.urdf",
                &LoadOptions::default(),
            )
            .expect("loads");
            match &a.body().visuals[0].shape {
                Shape::Mesh(m) => m.colors.clone(),
                _ => None,
            }
        };
        assert_eq!(
            colours(&files),
            Some(vec![[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
        );
        // The MTL's map_Kd, no URDF material.
        let bare = urdf.replace(
            r#"<material name="skin"><texture filename="skin.png"/></material>"#,
            "",
        );
        files.insert("a/t.urdf".into(), bare.into_bytes());
        files.insert(
            "a/m.mtl".into(),
            b"newmtl skin\nKd 1 1 1\nmap_Kd skin.png\n".to_vec(),
        );
        assert_eq!(
            colours(&files),
            Some(vec![[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
        );
        // A URDF texture that is not there is refused at its line.
        files.insert(
            "a/t.urdf".into(),
            urdf.replace("skin.png", "gone.png").into_bytes(),
        );
        let e = load_asset(
            &AssetSource::Memory(files),
            "a/t.urdf",
            &LoadOptions::default(),
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(
            e.starts_with("a/t.urdf:3:") && e.contains("texture a/gone.png not found"),
            "{e}"
        );
    }

    #[test]
    fn mesh_errors_name_the_urdf_line_and_the_file() {
        let urdf = "<robot name=\"t\">\n<link name=\"base\">\n<collision>\n<geometry>\n<mesh filename=\"gone.obj\"/>\n</geometry>\n</collision>\n</link>\n</robot>";
        let src = source(&[("a/t.urdf", urdf)]);
        let msg = load_asset(&src, "a/t.urdf", &LoadOptions::default())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            msg.starts_with("a/t.urdf:5: link `base`: mesh gone.obj: not found"),
            "{msg}"
        );
        let escaping = urdf.replace("gone.obj", "../../etc/passwd.stl");
        let src = source(&[("a/t.urdf", &escaping)]);
        let msg = load_asset(&src, "a/t.urdf", &LoadOptions::default())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            msg.contains("a/t.urdf:5") && msg.contains("outside the assets folder"),
            "{msg}"
        );
        let broken = "<robot name=\"t\">\n<link name=\"base\">\n</robot>";
        let msg = parse(broken, "b.urdf")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            msg.starts_with("b.urdf:3: not a valid URDF: not well-formed XML"),
            "{msg}"
        );
    }
}
