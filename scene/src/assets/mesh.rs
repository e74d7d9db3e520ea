//! Mesh files a URDF's `<mesh>` names: Wavefront OBJ (with its MTL diffuse
//! colours, per face), STL (binary and ASCII) and COLLADA `.dae` (its
//! triangles, with the document's unit and node transforms), all read by
//! mesh-loader and turned into one triangle list in metres.
//!
//! Everything that can make a mesh unusable is refused here, at load, with
//! the file and what to do: a missing file, an unknown format, no triangles,
//! coordinates that are not finite or larger than a table, more triangles than
//! the job allows. A closed mesh is wound outwards (flipped if its volume comes
//! out negative), so the renderer may skip its back faces.

use std::collections::BTreeMap;
use std::path::Path;

use sha2::{Digest, Sha256};

use super::Rgb;
use super::source::{Files, LoadOptions, MAX_TEXT_BYTES, resolve};
use super::texture::{self, Texture};

/// Where triangle `t` is in texture coordinates.
fn centroid(uvs: &[[f32; 2]], t: &[u32; 3]) -> [f32; 2] {
    let [a, b, c] = t.map(|i| uvs[i as usize]);
    [(a[0] + b[0] + c[0]) / 3.0, (a[1] + b[1] + c[1]) / 3.0]
}

/// Triangles a mesh file may have unless the job file says otherwise
/// (`[scene] max_mesh_triangles`).
pub const DEFAULT_MAX_TRIANGLES: u64 = 200_000;

/// Bytes a mesh file may have per triangle allowed: an ASCII STL takes about
/// 250 a triangle, the most verbose of the three formats.
const BYTES_PER_TRIANGLE: u64 = 400;

/// Largest coordinate a mesh may have after scaling, metres: everything stands on a 1 m table.
pub const MAX_COORDINATE_M: f64 = 2.0;

/// A triangle mesh as a part's geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshShape {
    /// The file, as a name inside the assets folder.
    pub file: String,
    /// Vertices in metres (the URDF's scale applied), in the part's frame.
    pub vertices: Vec<[f64; 3]>,
    /// Vertex indices, counter-clockwise seen from outside where `closed`.
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle, the diffuse colour of its material in the file (`None`:
    /// the file has no colours, or the URDF gives the part one).
    pub colors: Option<Vec<Rgb>>,
    /// Every edge is shared by exactly two triangles of opposite direction and
    /// the volume is positive: a closed surface wound outwards.
    pub closed: bool,
    /// SHA-256 over the vertices and triangles: names the mesh's cached
    /// collision shapes, whatever file or format it came from.
    pub digest: String,
    /// Texture coordinates per vertex, where the file gives them all.
    pub uvs: Option<Vec<[f32; 2]>>,
}

impl MeshShape {
    /// The enclosed volume (cubic metres; meaningful where `closed`).
    pub fn volume(&self) -> f64 {
        signed_volume(&self.vertices, &self.triangles)
    }

    /// The vertices of its convex hull (metres, in the part's frame, each as
    /// the f32 the simulator holds it), worked out once per process and mesh:
    /// the hull of these is the mesh's hull, from a few hundred points
    /// instead of every vertex of a scan. Empty where there is no hull (flat,
    /// a line).
    pub fn hull_vertices(&self) -> std::sync::Arc<Vec<[f64; 3]>> {
        type Memo =
            std::sync::Mutex<std::collections::HashMap<String, std::sync::Arc<Vec<[f64; 3]>>>>;
        static MEMO: std::sync::OnceLock<Memo> = std::sync::OnceLock::new();
        let memo = MEMO.get_or_init(Default::default);
        if let Some(found) = memo.lock().ok().and_then(|m| m.get(&self.digest).cloned()) {
            return found;
        }
        let points: Vec<parry3d::math::Vector> = self
            .vertices
            .iter()
            .map(|v| parry3d::math::Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
            .collect();
        let hull = std::sync::Arc::new(
            parry3d::transformation::try_convex_hull(&points)
                .map(|(vertices, _)| {
                    vertices
                        .iter()
                        .map(|p| [f64::from(p.x), f64::from(p.y), f64::from(p.z)])
                        .collect::<Vec<_>>()
                })
                .unwrap_or_default(),
        );
        if let Ok(mut m) = memo.lock() {
            m.insert(self.digest.clone(), hull.clone());
        }
        hull
    }

    /// Its vertices welded by position: per vertex an id, and the distinct
    /// positions in id order (first come, first numbered).
    pub fn welded(&self) -> (Vec<u32>, Vec<[f64; 3]>) {
        weld(&self.vertices)
    }

    /// The mesh's shells, its connected surfaces (triangles joined through a shared
    /// corner, vertices welded by position), in the order their first
    /// triangle comes: a convex decomposition's file (VHACD writes one
    /// closed hull after another) has one per hull.
    pub fn shells(&self) -> Vec<Shell> {
        let (welded, positions) = self.welded();
        // Union-find over welded vertices, each triangle joining its corners.
        let mut parent: Vec<u32> = (0..positions.len() as u32).collect();
        fn root(parent: &mut [u32], mut i: u32) -> u32 {
            while parent[i as usize] != i {
                parent[i as usize] = parent[parent[i as usize] as usize];
                i = parent[i as usize];
            }
            i
        }
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| root(&mut parent, welded[i as usize]));
            parent[b as usize] = a;
            let c = root(&mut parent, c);
            parent[c as usize] = root(&mut parent, a);
        }
        // Hash maps: the output's order is the triangles', whatever the maps'.
        let mut order: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
        let mut out: Vec<Shell> = Vec::new();
        let mut index: Vec<std::collections::HashMap<u32, u32>> = Vec::new();
        for t in &self.triangles {
            let r = root(&mut parent, welded[t[0] as usize]);
            let k = *order.entry(r).or_insert_with(|| {
                out.push(Shell::default());
                index.push(std::collections::HashMap::new());
                out.len() - 1
            });
            let (surface, ids) = (&mut out[k], &mut index[k]);
            let tri = t.map(|i| {
                *ids.entry(welded[i as usize]).or_insert_with(|| {
                    surface.vertices.push(self.vertices[i as usize]);
                    surface.vertices.len() as u32 - 1
                })
            });
            surface.triangles.push(tri);
        }
        for s in &mut out {
            s.closed = is_closed(&s.vertices, &s.triangles) && s.volume() > 0.0;
        }
        out
    }

    /// The same mesh without its own colours (the URDF's colour then applies).
    pub fn uncoloured(&self) -> MeshShape {
        MeshShape {
            colors: None,
            ..self.clone()
        }
    }

    /// The same mesh coloured by `texture`, one texel per triangle (under its
    /// centroid in texture coordinates); `None` without texture coordinates.
    pub fn textured(&self, texture: &Texture) -> Option<MeshShape> {
        let uvs = self.uvs.as_ref()?;
        let colors = self
            .triangles
            .iter()
            .map(|t| texture.sample(centroid(uvs, t)))
            .collect();
        Some(MeshShape {
            colors: Some(colors),
            ..self.clone()
        })
    }
}

/// Loads mesh `name` (a name inside the assets folder) scaled by `scale`.
/// Errors are messages about the file; the caller adds the URDF and its line.
pub fn load(
    files: &dyn Files,
    name: &str,
    scale: [f64; 3],
    options: &LoadOptions,
) -> Result<MeshShape, String> {
    if !scale.iter().all(|s| s.is_finite() && *s != 0.0) {
        return Err(format!(
            "scale {scale:?} must be three finite numbers, none 0"
        ));
    }
    let extension = Path::new(name)
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(extension.as_str(), "obj" | "stl" | "dae") {
        return Err(format!(
            "unknown mesh format `{}`: leap reads .obj (with .mtl), .stl and .dae; convert it to one of them",
            if extension.is_empty() {
                "(no extension)".to_string()
            } else {
                format!(".{extension}")
            }
        ));
    }
    let max_bytes = options.max_triangles.saturating_mul(BYTES_PER_TRIANGLE);
    let bytes = files.read(name, max_bytes).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => format!(
            "not found ({e}); put it at {name} inside the assets folder or fix the filename"
        ),
        std::io::ErrorKind::FileTooLarge => format!(
            "{e}: more than a mesh of at most {} triangles takes; simplify it or raise [scene] max_mesh_triangles",
            options.max_triangles
        ),
        _ => format!("cannot read it: {e}"),
    })?;
    if extension == "stl" {
        binary_stl_length(&bytes)?;
    }
    // Counted before parsing: the parser holds every face of a file in
    // memory (a 7-million-face OBJ took 1.2 GB before it was refused).
    let faces = face_count(&extension, &bytes);
    if faces > options.max_triangles {
        return Err(format!(
            "it has {faces} faces, more than {} triangles; simplify it (e.g. a quadric decimation) or raise [scene] max_mesh_triangles",
            options.max_triangles
        ));
    }
    let (scene, mtls) = parse(files, name, &extension, &bytes)?;
    let maps = diffuse_maps(&mtls);
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut colors = Vec::new();
    let mut any_color = false;
    let mut uvs: Option<Vec<[f32; 2]>> = Some(Vec::new());
    for (k, m) in scene.meshes.iter().enumerate() {
        let material = scene.materials.get(k);
        // Within 0..1, as the renderer reads colours: an MTL may say `Kd nan` or `Kd 9`.
        let diffuse = material.and_then(|mat| mat.color.diffuse).map(|c| {
            [0, 1, 2].map(|k| {
                let v = f64::from(c[k]);
                if v.is_finite() {
                    v.clamp(0.0, 1.0)
                } else {
                    0.6
                }
            })
        });
        // An MTL's map_Kd, where it and the coordinates are there (an MTL is
        // optional: so are its textures).
        let coords = (m.texcoords[0].len() == m.vertices.len()).then_some(&m.texcoords[0]);
        let map = material
            .and_then(|mat| maps.get(&mat.name))
            .and_then(|p| texture::load(files, p).ok())
            .filter(|_| coords.is_some());
        any_color |= diffuse.is_some() || map.is_some();
        match (&mut uvs, coords) {
            (Some(all), Some(c)) => all.extend(c.iter().copied()),
            (all, _) => *all = None,
        }
        let base = vertices.len();
        for v in &m.vertices {
            let p = [
                f64::from(v[0]) * scale[0],
                f64::from(v[1]) * scale[1],
                f64::from(v[2]) * scale[2],
            ];
            if !p
                .iter()
                .all(|c| c.is_finite() && c.abs() <= MAX_COORDINATE_M)
            {
                return Err(format!(
                    "a vertex at {:?} (file units) is {p:?} m after scale: coordinates must be finite and within {MAX_COORDINATE_M} m; check the scale (a millimetre mesh needs scale=\"0.001 0.001 0.001\")",
                    *v
                ));
            }
            vertices.push(p);
        }
        for f in &m.faces {
            if f.iter().any(|&i| i as usize >= m.vertices.len()) {
                return Err(format!(
                    "a face names vertex {f:?} of {} vertices; the file is damaged",
                    m.vertices.len()
                ));
            }
            triangles.push(f.map(|i| i + base as u32));
            colors.push(match (&map, coords) {
                (Some(t), Some(c)) => t.sample(centroid(c, f)),
                _ => diffuse.unwrap_or([0.6, 0.6, 0.6]),
            });
        }
        if triangles.len() as u64 > options.max_triangles {
            break;
        }
    }
    if triangles.is_empty() {
        return Err(
            "it has no triangles (leap reads triangle and polygon faces, not points or lines)"
                .into(),
        );
    }
    if triangles.len() as u64 > options.max_triangles {
        return Err(format!(
            "it has more than {} triangles; simplify it (e.g. a quadric decimation) or raise [scene] max_mesh_triangles",
            options.max_triangles
        ));
    }
    if area(&vertices, &triangles) == 0.0 {
        return Err(format!(
            "its {} triangles all have zero area (their corners coincide or lie on a line): nothing to draw or collide with; the file is damaged or the scale too small",
            triangles.len()
        ));
    }
    let closed = is_closed(&vertices, &triangles);
    if closed && signed_volume(&vertices, &triangles) < 0.0 {
        for t in &mut triangles {
            t.swap(1, 2);
        }
    }
    let closed = closed && signed_volume(&vertices, &triangles) > 0.0;
    let digest = digest(&vertices, &triangles);
    Ok(MeshShape {
        file: name.to_string(),
        vertices,
        triangles,
        colors: any_color.then_some(colors),
        closed,
        digest,
        uvs,
    })
}

/// One connected surface of a mesh ([`MeshShape::shells`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Shell {
    /// Its vertices, each position once.
    pub vertices: Vec<[f64; 3]>,
    /// Its triangles, indexing `vertices`.
    pub triangles: Vec<[u32; 3]>,
    /// Closed and wound outwards, as [`MeshShape::closed`].
    pub closed: bool,
}

impl Shell {
    /// The enclosed volume (meaningful where `closed`).
    pub fn volume(&self) -> f64 {
        signed_volume(&self.vertices, &self.triangles)
    }
}

/// An MTL read: its name inside the assets folder and its text.
type Mtl = (String, Vec<u8>);

/// Material name -> its `map_Kd` texture (a name inside the assets folder,
/// resolved against its MTL's folder). mesh-loader keeps a texture only where
/// it exists on disk beside the working directory, so the MTLs are read here.
fn diffuse_maps(mtls: &[Mtl]) -> BTreeMap<String, String> {
    let mut maps = BTreeMap::new();
    for (mtl, bytes) in mtls {
        let text = String::from_utf8_lossy(bytes);
        let mut current = None;
        for line in text.lines() {
            let mut words = line.split_whitespace();
            match words.next() {
                Some("newmtl") => current = words.next().map(str::to_string),
                Some("map_Kd") => {
                    // Options (`-s 1 1 1`, ...) come first; the file is last.
                    if let (Some(material), Some(file)) = (&current, line.split_whitespace().last())
                        && let Ok(file) = resolve(mtl, file, &BTreeMap::new())
                    {
                        maps.insert(material.clone(), file);
                    }
                }
                _ => {}
            }
        }
    }
    maps
}

/// mesh-loader's parse of one file; an OBJ's `mtllib` is read through `files`
/// (resolved like every other name, so it is hashed and shipped too) and
/// returned beside the scene.
fn parse(
    files: &dyn Files,
    name: &str,
    extension: &str,
    bytes: &[u8],
) -> Result<(mesh_loader::Scene, Vec<Mtl>), String> {
    if extension == "dae" {
        // The nesting is checked on the text mesh-loader would parse: UTF-8
        // only (it would also decode UTF-16, unchecked).
        let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
        let text = std::str::from_utf8(text).map_err(|e| {
            format!("not UTF-8 text ({e}): leap reads COLLADA files saved as UTF-8")
        })?;
        if let Err((line, reason)) = super::xml_depth::check(text) {
            return Err(format!("line {line}: {reason}"));
        }
    }
    let loader = mesh_loader::Loader::default();
    let path = Path::new(name);
    let mtls = std::cell::RefCell::new(Vec::new());
    // A parser is no place for a panic to end a worker: a malformed file is an error.
    let parsed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match extension {
        // mesh-loader joins `mtllib` to the OBJ's folder itself.
        "obj" => loader.load_obj_from_slice_with_reader(bytes, path, |mtl: &Path| {
            let mtl = resolve("", &mtl.to_string_lossy(), &BTreeMap::new())
                .map_err(std::io::Error::other)?;
            let bytes = files.read(&mtl, MAX_TEXT_BYTES)?;
            mtls.borrow_mut().push((mtl, bytes.clone()));
            Ok(bytes)
        }),
        "stl" => loader.load_stl_from_slice(bytes, path),
        _ => loader.load_collada_from_slice(bytes, path),
    }));
    match parsed {
        Ok(Ok(scene)) => Ok((scene, mtls.into_inner())),
        Ok(Err(e)) => Err(format!("not a readable .{extension} file: {e}")),
        Err(_) => Err(format!(
            "not a readable .{extension} file (its parser gave up on it)"
        )),
    }
}

/// A binary STL's header counts its 50-byte triangle records: a count the
/// file's length disagrees with is refused (a header claiming four billion
/// over one record was read as one all-zero triangle). ASCII STL starts with
/// `solid` and is not of that length.
fn binary_stl_length(bytes: &[u8]) -> Result<(), String> {
    let Some(count) = stl_header_count(bytes) else {
        return if bytes.starts_with(b"solid") {
            Ok(())
        } else {
            Err(format!(
                "{} bytes: too short for a binary STL's 84-byte header and not ASCII STL (`solid ...`); the file is damaged",
                bytes.len()
            ))
        };
    };
    let expected = 84 + 50 * count;
    let len = bytes.len() as u64;
    if len == expected || bytes.starts_with(b"solid") {
        return Ok(());
    }
    Err(format!(
        "its binary STL header claims {count} triangles ({expected} bytes), but the file has {len} bytes ({} records); the file is damaged or cut short: export it again",
        len.saturating_sub(84) / 50
    ))
}

/// The triangle count a binary STL's header claims, where the file has a header.
fn stl_header_count(bytes: &[u8]) -> Option<u64> {
    bytes
        .get(80..84)
        .map(|c| u64::from(u32::from_le_bytes(c.try_into().expect("four bytes"))))
}

/// The faces a file declares, at least one triangle each, counted without
/// parsing: OBJ `f` lines, ASCII STL `facet`s, a binary STL's header; 0 where
/// they cannot be counted so (COLLADA: its file size is capped instead).
fn face_count(extension: &str, bytes: &[u8]) -> u64 {
    let lines_starting = |word: &[u8]| {
        bytes
            .split(|&b| b == b'\n')
            .filter(|line| {
                let line = line.trim_ascii_start();
                line.starts_with(word) && line.get(word.len()).is_none_or(u8::is_ascii_whitespace)
            })
            .count() as u64
    };
    // Binary where the header's count fits the length (binary_stl_length
    // refused one that claims otherwise), else ASCII.
    let binary = stl_header_count(bytes).filter(|&n| bytes.len() as u64 == 84 + 50 * n);
    match extension {
        "obj" => lines_starting(b"f"),
        "stl" => binary.unwrap_or_else(|| lines_starting(b"facet")),
        _ => 0,
    }
}

/// The surface area, square metres.
fn area(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let (u, v) = (
                [0, 1, 2].map(|k| b[k] - a[k]),
                [0, 1, 2].map(|k| c[k] - a[k]),
            );
            let n = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
        })
        .sum()
}

/// Six times the signed volume enclosed, over 6 (divergence theorem).
fn signed_volume(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0])
        })
        .sum::<f64>()
        / 6.0
}

/// Per vertex, one id per position (an STL repeats each vertex per face, an
/// OBJ per material), and the positions in id order.
fn weld(vertices: &[[f64; 3]]) -> (Vec<u32>, Vec<[f64; 3]>) {
    // Ids in vertex order, whatever the map's: a hash map is as deterministic here.
    let mut ids: std::collections::HashMap<[u64; 3], u32> =
        std::collections::HashMap::with_capacity(vertices.len());
    let mut positions = Vec::new();
    let welded = vertices
        .iter()
        .map(|v| {
            *ids.entry(v.map(|c| (c + 0.0).to_bits()))
                .or_insert_with(|| {
                    positions.push(*v);
                    positions.len() as u32 - 1
                })
        })
        .collect();
    (welded, positions)
}

/// Whether every directed edge meets its reverse exactly once, vertices welded
/// by position.
fn is_closed(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> bool {
    let (welded, _) = weld(vertices);
    // Directed edges as (from << 32 | to), sorted: each once, and the sorted
    // reverses the same list (every edge met by its reverse, exactly once).
    let key = |a: u32, b: u32| (u64::from(a) << 32) | u64::from(b);
    let mut edges: Vec<u64> = Vec::with_capacity(triangles.len() * 3);
    let mut reverses: Vec<u64> = Vec::with_capacity(triangles.len() * 3);
    for t in triangles {
        let w = t.map(|i| welded[i as usize]);
        if w[0] == w[1] || w[1] == w[2] || w[0] == w[2] {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (w[k], w[(k + 1) % 3]);
            edges.push(key(a, b));
            reverses.push(key(b, a));
        }
    }
    edges.sort_unstable();
    if edges.windows(2).any(|p| p[0] == p[1]) {
        return false;
    }
    reverses.sort_unstable();
    edges == reverses
}

fn digest(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> String {
    let mut h = Sha256::new();
    h.update(b"leap-mesh-v1");
    for v in vertices {
        for c in v {
            h.update(c.to_le_bytes());
        }
    }
    for t in triangles {
        for i in t {
            h.update(i.to_le_bytes());
        }
    }
    leap_common::identity::hex(&h.finalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::AssetSource;

    fn files(list: &[(&str, &[u8])]) -> AssetSource {
        AssetSource::Memory(
            list.iter()
                .map(|(n, b)| (n.to_string(), b.to_vec()))
                .collect(),
        )
    }

    const CUBE_OBJ: &str = "mtllib cube.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nusemtl red\nf 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nusemtl blue\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";
    const CUBE_MTL: &str = "newmtl red\nKd 1 0 0\nnewmtl blue\nKd 0 0 1\n";

    #[test]
    fn an_obj_with_its_mtl_has_per_face_colours_and_is_closed() {
        let src = files(&[
            ("m/cube.obj", CUBE_OBJ.as_bytes()),
            ("m/cube.mtl", CUBE_MTL.as_bytes()),
        ]);
        let m = load(&src, "m/cube.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        assert_eq!(m.triangles.len(), 12);
        let colors = m.colors.as_ref().expect("colours from the MTL");
        assert_eq!(colors.iter().filter(|c| **c == [1.0, 0.0, 0.0]).count(), 4);
        assert_eq!(colors.iter().filter(|c| **c == [0.0, 0.0, 1.0]).count(), 8);
        assert!(m.closed);
        assert!((m.volume() - 1e-6).abs() < 1e-12, "{}", m.volume());
        // Without its MTL the faces are uncoloured, the geometry the same.
        let bare = files(&[("m/cube.obj", CUBE_OBJ.as_bytes())]);
        let b = load(&bare, "m/cube.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        assert_eq!(b.digest, m.digest);
    }

    /// Two cubes as a VHACD file writes them: `o` per hull, vertices numbered on.
    fn two_hulls_obj() -> String {
        let mut obj = String::new();
        for (k, dx) in [(0, 0.0), (1, 2.0)] {
            obj.push_str(&format!("o convex_{k}\n"));
            for line in CUBE_OBJ.lines().filter(|l| l.starts_with("v ")) {
                let c: Vec<f64> = line[2..].split(' ').map(|x| x.parse().unwrap()).collect();
                obj.push_str(&format!("v {} {} {}\n", c[0] + dx, c[1], c[2]));
            }
            for line in CUBE_OBJ.lines().filter(|l| l.starts_with("f ")) {
                let f: Vec<u32> = line[2..].split(' ').map(|x| x.parse().unwrap()).collect();
                let f = f
                    .iter()
                    .map(|i| (i + 8 * k).to_string())
                    .collect::<Vec<_>>();
                obj.push_str(&format!("f {}\n", f.join(" ")));
            }
        }
        obj
    }

    #[test]
    fn the_hull_vertices_are_the_corners_of_the_whole() {
        // Two cubes in a row: their hull is one box, its 8 outer corners;
        // the 8 corners where the cubes face each other are inside it.
        let obj = two_hulls_obj();
        let src = files(&[("h.obj", obj.as_bytes())]);
        let m = load(&src, "h.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        let hull = m.hull_vertices();
        assert_eq!(hull.len(), 8, "{hull:?}");
        let xs = m.vertices.iter().map(|v| v[0]);
        let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
        assert!(
            hull.iter()
                .all(|v| (v[0] - lo).abs() < 1e-6 || (v[0] - hi).abs() < 1e-6),
            "{hull:?}"
        );
        // Worked out once: the same list again.
        assert!(std::sync::Arc::ptr_eq(&hull, &m.hull_vertices()));
    }

    #[test]
    fn shells_are_what_shares_a_corner_whatever_the_materials() {
        // One cube whose faces lie in two materials (two meshes to mesh-loader).
        let src = files(&[
            ("m/cube.obj", CUBE_OBJ.as_bytes()),
            ("m/cube.mtl", CUBE_MTL.as_bytes()),
        ]);
        let m = load(&src, "m/cube.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        let one = m.shells();
        assert_eq!(one.len(), 1);
        assert_eq!((one[0].vertices.len(), one[0].triangles.len()), (8, 12));
        assert!(one[0].closed);
        // Two hulls: two closed surfaces, in the file's order.
        let obj = two_hulls_obj();
        let src = files(&[("h.obj", obj.as_bytes())]);
        let m = load(&src, "h.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        let two = m.shells();
        assert_eq!(two.len(), 2);
        assert!(
            two.iter()
                .all(|s| s.closed && (s.volume() - 1e-6).abs() < 1e-12)
        );
        assert!(two[0].vertices.iter().all(|v| v[0] <= 0.01));
        assert!(two[1].vertices.iter().all(|v| v[0] >= 0.02));
        // An open surface stays one, not closed.
        let open = CUBE_OBJ.replace("f 1 3 2\nf 1 4 3\n", "");
        let src = files(&[("o.obj", open.as_bytes())]);
        let m = load(&src, "o.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        let s = m.shells();
        assert_eq!(s.len(), 1);
        assert!(!s[0].closed);
    }

    #[test]
    fn an_inward_wound_closed_mesh_is_turned_outwards() {
        let inward = CUBE_OBJ.replace("f 1 3 2", "f 1 2 3");
        // One face flipped is no longer consistently wound: open, not closed.
        let src = files(&[("c.obj", inward.as_bytes())]);
        let m = load(&src, "c.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        assert!(!m.closed);
        // Every face flipped: closed, wound outwards after the load.
        let mut all = String::new();
        for line in CUBE_OBJ.lines() {
            if let Some(f) = line.strip_prefix("f ") {
                let v: Vec<&str> = f.split(' ').collect();
                all.push_str(&format!("f {} {} {}\n", v[0], v[2], v[1]));
            } else {
                all.push_str(line);
                all.push('\n');
            }
        }
        let src = files(&[("c.obj", all.as_bytes())]);
        let m = load(&src, "c.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        assert!(m.closed && m.volume() > 0.0);
    }

    #[test]
    fn the_limits_are_refused_with_what_to_do() {
        let padded = format!("{CUBE_OBJ}{}", "# padding\n".repeat(100));
        let src = files(&[
            ("cube.obj", CUBE_OBJ.as_bytes()),
            ("padded.obj", padded.as_bytes()),
            ("empty.obj", b"v 0 0 0\nv 1 0 0\n"),
            ("nan.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
            ("m.ply", b"ply"),
        ]);
        let opts = LoadOptions::default();
        let err = |name: &str, scale: [f64; 3], opts: &LoadOptions| {
            load(&src, name, scale, opts).err().unwrap_or_default()
        };
        assert!(err("missing.obj", [1.0; 3], &opts).contains("not found"));
        assert!(err("m.ply", [1.0; 3], &opts).contains("unknown mesh format `.ply`"));
        assert!(err("empty.obj", [1.0; 3], &opts).contains("no triangles"));
        assert!(err("nan.obj", [1.0; 3], &opts).contains("must be finite"));
        assert!(err("cube.obj", [10.0; 3], &opts).contains("check the scale"));
        assert!(err("cube.obj", [0.0; 3], &opts).contains("none 0"));
        let small = LoadOptions {
            max_triangles: 10,
            ..LoadOptions::default()
        };
        assert!(err("cube.obj", [0.01; 3], &small).contains("more than 10 triangles"));
        let eleven = LoadOptions {
            max_triangles: 11,
            ..LoadOptions::default()
        };
        // Twelve faces: refused by their count before the parser runs.
        assert!(
            err("cube.obj", [0.01; 3], &eleven).contains("it has 12 faces, more than 11 triangles")
        );
        let tiny = LoadOptions {
            max_triangles: 1,
            ..LoadOptions::default()
        };
        assert!(err("padded.obj", [0.01; 3], &tiny).contains("MB, more than"));
    }

    #[test]
    fn an_mtl_outside_the_assets_folder_is_not_read() {
        let obj = CUBE_OBJ.replace("mtllib cube.mtl", "mtllib ../../secret.mtl");
        let src = files(&[("a/cube.obj", obj.as_bytes())]);
        let m = load(&src, "a/cube.obj", [0.01; 3], &LoadOptions::default()).expect("loads");
        assert!(m.colors.is_none());
    }

    /// A binary STL and the same faces as ASCII give the same mesh.
    #[test]
    fn stl_reads_in_both_encodings() {
        let tris: [[[f32; 3]; 3]; 4] = [
            [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        ];
        let mut binary = vec![0u8; 80];
        binary.extend_from_slice(&(tris.len() as u32).to_le_bytes());
        let mut ascii = String::from("solid t\n");
        for t in &tris {
            binary.extend_from_slice(&[0u8; 12]);
            ascii.push_str(" facet normal 0 0 0\n  outer loop\n");
            for v in t {
                for c in v {
                    binary.extend_from_slice(&c.to_le_bytes());
                }
                ascii.push_str(&format!("   vertex {} {} {}\n", v[0], v[1], v[2]));
            }
            binary.extend_from_slice(&[0u8; 2]);
            ascii.push_str("  endloop\n endfacet\n");
        }
        ascii.push_str("endsolid t\n");
        // A header claiming four billion triangles over one all-zero record.
        let mut claims = vec![0u8; 80];
        claims.extend_from_slice(&u32::MAX.to_le_bytes());
        claims.extend_from_slice(&[0u8; 50]);
        let mut flat = vec![0u8; 80];
        flat.extend_from_slice(&1u32.to_le_bytes());
        flat.extend_from_slice(&[0u8; 50]);
        let src = files(&[
            ("b.stl", &binary),
            ("a.stl", ascii.as_bytes()),
            ("claims.stl", &claims),
            ("flat.stl", &flat),
            ("short.stl", &[1, 2, 3]),
        ]);
        let err = |name| load(&src, name, [1.0; 3], &LoadOptions::default()).unwrap_err();
        assert!(
            err("claims.stl").contains("claims 4294967295 triangles"),
            "{}",
            err("claims.stl")
        );
        assert!(err("flat.stl").contains("zero area"), "{}", err("flat.stl"));
        assert!(
            err("short.stl").contains("too short"),
            "{}",
            err("short.stl")
        );
        let b = load(&src, "b.stl", [0.02; 3], &LoadOptions::default()).expect("binary");
        let a = load(&src, "a.stl", [0.02; 3], &LoadOptions::default()).expect("ascii");
        assert_eq!(a.triangles.len(), 4);
        assert_eq!(a.digest, b.digest);
        assert!(a.closed, "a tetrahedron, welded by position, is closed");
        assert!((a.volume() - 0.02f64.powi(3) / 6.0).abs() < 1e-12);
    }

    #[test]
    fn collada_triangles_read_with_the_documents_unit() {
        let dae = r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="centimeter" meter="0.01"/><up_axis>Z_UP</up_axis></asset>
  <library_geometries>
    <geometry id="tri-mesh" name="tri">
      <mesh>
        <source id="tri-pos">
          <float_array id="tri-pos-array" count="12">0 0 0 1 0 0 0 1 0 0 0 1</float_array>
          <technique_common><accessor source="#tri-pos-array" count="4" stride="3">
            <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
          </accessor></technique_common>
        </source>
        <vertices id="tri-vtx"><input semantic="POSITION" source="#tri-pos"/></vertices>
        <triangles count="4">
          <input semantic="VERTEX" source="#tri-vtx" offset="0"/>
          <p>0 2 1 0 1 3 0 3 2 1 2 3</p>
        </triangles>
      </mesh>
    </geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="Scene"><node id="n"><instance_geometry url="#tri-mesh"/></node></visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#Scene"/></scene>
</COLLADA>"##;
        let src = files(&[("t.dae", dae.as_bytes())]);
        let m = load(&src, "t.dae", [1.0; 3], &LoadOptions::default()).expect("loads");
        assert_eq!(m.triangles.len(), 4);
        let max = m
            .vertices
            .iter()
            .flat_map(|v| v.iter().copied())
            .fold(0.0, f64::max);
        assert!(
            (max - 0.01).abs() < 1e-7,
            "centimetres become metres: {max}"
        );
        assert!(m.closed);
    }
}
