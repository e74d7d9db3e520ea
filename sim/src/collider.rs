//! Rapier colliders of an object's collision parts.
//!
//! Primitives become rapier's cuboids, cylinders and balls. A mesh part of a
//! moving entity becomes its convex hull where the mesh is convex (its volume
//! within 1% of its hull's), its own hulls where it is a set of closed convex
//! surfaces (a VHACD file, used as given), else a convex decomposition
//! (parry's VHACD); a fixed object's mesh is the triangle mesh itself. Every
//! convex piece is capped in vertices. The job file may choose per asset
//! (`collision = { shape = ..., resolution, concavity, max_hulls,
//! max_hull_vertices }`).
//!
//! A decomposition takes seconds, so it is computed once per mesh and set of
//! parameters and kept on disk, named by a hash of both ([`cache_dir`]); the
//! hulls are stored as the exact f32 points and faces VHACD returned, and the
//! collider is always built from those, so a cached decomposition gives the
//! same bytes as a fresh one and the cache is never part of a dataset. A
//! cached file is used only when it is sound (see `read_cached`): a damaged
//! or planted one is computed again. Shapes
//! are also kept in memory per process, since a world is rebuilt per demo.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use leap_common::job_file::{ColliderKind, CollisionSpec};
use leap_scene::assets::{Asset, MeshShape, Shape};
use leap_scene::surface;
use rapier3d::math::Vector;
use rapier3d::parry::transformation::vhacd::{VHACD, VHACDParameters};
use rapier3d::prelude::{MassProperties, SharedShape};
use sha2::{Digest, Sha256};

use crate::world::{scaled, to_rapier};

/// Whether an object moves (an entity) or stands (a fixed object).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Picked, placed, pushed: needs convex pieces.
    Dynamic,
    /// Never moves: may be a triangle mesh.
    Fixed,
}

/// VHACD settings where the job file gives none.
pub const DEFAULT_RESOLUTION: u32 = 64;
/// VHACD's concavity default (a fraction of the mesh's size).
pub const DEFAULT_CONCAVITY: f64 = 0.01;
/// The most convex pieces by default, of a decomposition or of a given set of
/// hulls: each piece is a contact to compute on every step (the YCB scissors'
/// 14 given hulls cost River 1.69x, merged to 4 pieces 1.17x), and Ravens'
/// rings keep their hole at 4.
pub const DEFAULT_MAX_HULLS: u32 = 4;

/// A convex hull's most vertices by default: a 5,000-face ball as 64 of its
/// vertices keeps 91% of its volume (every vertex on its surface) and
/// collides several times faster (docs/BENCHMARKS.md, "High-poly convex
/// entities").
pub const DEFAULT_MAX_HULL_VERTICES: u32 = 64;

/// A piece's most vertices by default, of a decomposition or of a given set
/// of hulls: pieces are a part of the body each, and a compound of many
/// 64-vertex pieces cost a scanned object's demos a third more time in
/// contacts (docs/BENCHMARKS.md, "Users' own objects").
pub const DEFAULT_MAX_PIECE_VERTICES: u32 = 32;

/// A mesh is convex when its volume is within this fraction of its hull's.
const CONVEX_WITHIN: f64 = 0.01;

/// An object's colliders in its body frame: convex pieces, one compound
/// collider of them all, and triangle meshes, each its own collider (rapier
/// nests no composite shape in a compound).
#[derive(Clone, Default)]
pub struct Colliders {
    /// Primitives, hulls and decomposition pieces, at their poses.
    pub convex: Vec<(rapier3d::math::Pose, SharedShape)>,
    /// Triangle meshes, at their poses.
    pub meshes: Vec<(rapier3d::math::Pose, SharedShape)>,
}

/// The colliders of `asset`'s collision parts, in physics units of `scale`
/// per metre (see [`crate::world::MESH_SCALE`]).
pub fn colliders(asset: &Asset, role: Role, spec: &CollisionSpec, scale: f32) -> Colliders {
    let mut out = Colliders::default();
    for (pose, kind) in parts(asset, role, spec, scale) {
        match kind {
            PartKind::Convex(shape) => out.convex.push((pose, shape)),
            PartKind::Pieces(pieces) => {
                out.convex.extend(pieces.iter().map(|s| (pose, s.clone())));
            }
            PartKind::Mesh(shape) => out.meshes.push((pose, shape)),
        }
    }
    out
}

/// The density (per cubic physics unit) that gives a moving object its
/// mass over its collision volume; 0 where the URDF gives an inertia (the
/// body then takes mass and inertia as written).
pub fn entity_density(asset: &Asset, spec: &CollisionSpec, scale: f32) -> f32 {
    if asset.body().inertial.is_some() {
        return 0.0;
    }
    // Over the volume of the very colliders the body gets: their hulls are
    // worked out once, at the scene's scale, not again at 1.
    let volume = volume(asset, Role::Dynamic, spec, scale);
    let unit = f64::from(scale).powi(3);
    (asset.body().mass.max(0.01) / volume.max(1e-9 * unit)) as f32
}

/// A moving object's compound collider and its mass properties at its
/// density ([`entity_density`]), built once per process and asset: what
/// `ColliderBuilder::compound(pieces).density(density)` builds for every world.
pub fn entity_compound(
    asset: &Asset,
    spec: &CollisionSpec,
    scale: f32,
) -> (SharedShape, MassProperties) {
    static MEMO: OnceLock<Mutex<BTreeMap<String, (SharedShape, MassProperties)>>> = OnceLock::new();
    let mut key = format!(
        "{spec:?} {} {} {:?}",
        scale.to_bits(),
        asset.body().mass.to_bits(),
        asset.body().inertial
    );
    for p in &asset.body().collisions {
        let shape = match &p.shape {
            Shape::Mesh(m) => m.digest.clone(),
            s => format!("{s:?}"),
        };
        key.push_str(&format!(" {:?} {shape}", p.origin));
    }
    let memo = MEMO.get_or_init(|| Mutex::new(BTreeMap::new()));
    if let Some(found) = memo.lock().ok().and_then(|m| m.get(&key).cloned()) {
        return found;
    }
    let shape = SharedShape::compound(colliders(asset, Role::Dynamic, spec, scale).convex);
    let density = entity_density(asset, spec, scale);
    // As rapier does for a density: none where it is 0 (a URDF inertia
    // then gives the body its mass).
    let mass = if density != 0.0 {
        shape.mass_properties(density)
    } else {
        MassProperties::default()
    };
    if let Ok(mut m) = memo.lock() {
        m.insert(key, (shape.clone(), mass));
    }
    (shape, mass)
}

/// What one collision part became.
#[derive(Clone)]
enum PartKind {
    Convex(SharedShape),
    Pieces(Arc<Vec<SharedShape>>),
    Mesh(SharedShape),
}

fn parts(
    asset: &Asset,
    role: Role,
    spec: &CollisionSpec,
    scale: f32,
) -> Vec<(rapier3d::math::Pose, PartKind)> {
    asset
        .body()
        .collisions
        .iter()
        .filter_map(|p| match &p.shape {
            Shape::Mesh(m) => Some((
                scaled(to_rapier(&p.origin), scale),
                mesh_shape(m, role, spec, scale),
            )),
            _ => surface::primitive_shape(p, scale)
                .map(|(at, shape)| (scaled(to_rapier(&at), scale), PartKind::Convex(shape))),
        })
        .collect()
}

/// The volume the simulator gives mass to, in cubic physics units of `scale`
/// per metre: primitives exactly (as leap always did), meshes as the volume
/// of their collider.
pub fn volume(asset: &Asset, role: Role, spec: &CollisionSpec, scale: f32) -> f64 {
    let shapes = parts(asset, role, spec, scale);
    let unit = f64::from(scale).powi(3);
    asset
        .body()
        .collisions
        .iter()
        .zip(&shapes)
        .map(|(p, (_, kind))| match (&p.shape, kind) {
            (Shape::Box(s), _) => s[0] * s[1] * s[2] * unit,
            (Shape::Cylinder { radius, length }, _) => {
                std::f64::consts::PI * radius * radius * length * unit
            }
            (Shape::Sphere(r), _) => 4.0 / 3.0 * std::f64::consts::PI * r * r * r * unit,
            (Shape::Mesh(_), PartKind::Convex(s) | PartKind::Mesh(s)) => {
                f64::from(s.mass_properties(1.0).mass())
            }
            (Shape::Mesh(_), PartKind::Pieces(pieces)) => pieces
                .iter()
                .map(|s| f64::from(s.mass_properties(1.0).mass()))
                .sum(),
        })
        .sum()
}

/// What a mesh collides as, after `auto` is decided.
fn kind(mesh: &MeshShape, role: Role, spec: &CollisionSpec) -> ColliderKind {
    match (spec.shape, role) {
        (ColliderKind::Auto, Role::Fixed) => ColliderKind::Trimesh,
        (ColliderKind::Auto, Role::Dynamic) => {
            if is_convex(mesh) {
                ColliderKind::Hull
            } else if is_hull_set(mesh) {
                ColliderKind::Hulls
            } else {
                ColliderKind::Decomposition
            }
        }
        (ColliderKind::Trimesh, Role::Dynamic) => ColliderKind::Decomposition,
        (k, _) => k,
    }
}

fn points(mesh: &MeshShape, scale: f32) -> Vec<Vector> {
    mesh.vertices.iter().map(|v| to_vector(*v, scale)).collect()
}

/// Closed, with a volume within 1% of its convex hull's.
fn is_convex(mesh: &MeshShape) -> bool {
    mesh.closed && convex_surface(&mesh.hull_vertices(), mesh.volume())
}

/// Whether a closed surface of `volume` is within 1% of its hull's.
fn convex_surface(vertices: &[[f64; 3]], volume: f64) -> bool {
    let points: Vec<Vector> = vertices.iter().map(|v| to_vector(*v, 1.0)).collect();
    let Some(hull) = SharedShape::convex_hull(&points) else {
        return false;
    };
    let hull_volume = f64::from(hull.mass_properties(1.0).mass());
    hull_volume > 0.0 && volume >= (1.0 - CONVEX_WITHIN) * hull_volume
}

/// Several surfaces, each closed and convex: a set of hulls someone computed
/// (a VHACD file), to be used as given rather than decomposed again.
fn is_hull_set(mesh: &MeshShape) -> bool {
    let shells = mesh.shells();
    shells.len() > 1
        && shells
            .iter()
            .all(|s| s.closed && convex_surface(&s.vertices, s.volume()))
}

/// Each connected surface's hull, at most `pieces` of them (merged where
/// there are more, [`merged`]), each capped in vertices; pieces that have no
/// hull (flat, a line) are left out.
fn given_hulls(mesh: &MeshShape, pieces: usize, most: usize, scale: f32) -> Vec<SharedShape> {
    let shells: Vec<Vec<Vector>> = mesh
        .shells()
        .iter()
        .map(|s| s.vertices.iter().map(|v| to_vector(*v, scale)).collect())
        .collect();
    merged(shells, pieces)
        .iter()
        .filter_map(|points| capped_hull(points, most))
        .collect()
}

/// Point sets merged until at most `most` are left: each time the pair whose
/// joint hull adds the least volume to theirs (neighbours before pieces far
/// apart), the lower index keeping the merged set. Deterministic: ties go to
/// the first pair in index order.
pub fn merged(mut sets: Vec<Vec<Vector>>, most: usize) -> Vec<Vec<Vector>> {
    let volume = |points: &[Vector]| {
        SharedShape::convex_hull(points).map_or(0.0, |h| f64::from(h.mass_properties(1.0).mass()))
    };
    let mut volumes: Vec<f64> = sets.iter().map(|s| volume(s)).collect();
    let joint = |a: &[Vector], b: &[Vector]| {
        let both: Vec<Vector> = a.iter().chain(b).copied().collect();
        volume(&both)
    };
    // The cost of merging i and j, i < j, kept up to date as pieces merge.
    let mut cost: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    if sets.len() > most.max(1) {
        for i in 0..sets.len() {
            for j in i + 1..sets.len() {
                cost.insert((i, j), joint(&sets[i], &sets[j]) - volumes[i] - volumes[j]);
            }
        }
    }
    let mut alive: Vec<bool> = vec![true; sets.len()];
    while alive.iter().filter(|a| **a).count() > most.max(1) {
        // The first of the cheapest, in index order (`min_by` keeps the first).
        let (&(i, j), _) = cost
            .iter()
            .min_by(|a, b| a.1.partial_cmp(b.1).unwrap_or(std::cmp::Ordering::Equal))
            .expect("two pieces are left");
        let taken = std::mem::take(&mut sets[j]);
        sets[i].extend(taken);
        alive[j] = false;
        volumes[i] = volume(&sets[i]);
        cost.retain(|&(a, b), _| a != j && b != j && a != i && b != i);
        for k in (0..sets.len()).filter(|&k| alive[k] && k != i) {
            let key = (i.min(k), i.max(k));
            cost.insert(key, joint(&sets[i], &sets[k]) - volumes[i] - volumes[k]);
        }
    }
    sets.into_iter()
        .zip(alive)
        .filter_map(|(s, a)| a.then_some(s))
        .collect()
}

fn to_vector(v: [f64; 3], scale: f32) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32) * scale
}

fn params(spec: &CollisionSpec) -> VHACDParameters {
    VHACDParameters {
        resolution: spec.resolution.unwrap_or(DEFAULT_RESOLUTION),
        concavity: spec.concavity.unwrap_or(DEFAULT_CONCAVITY) as f32,
        max_convex_hulls: spec.max_hulls.unwrap_or(DEFAULT_MAX_HULLS),
        ..VHACDParameters::default()
    }
}

/// The collider of a mesh part, from the process's memory when it was built before.
fn mesh_shape(mesh: &MeshShape, role: Role, spec: &CollisionSpec, scale: f32) -> PartKind {
    static MEMO: OnceLock<Mutex<BTreeMap<String, PartKind>>> = OnceLock::new();
    // Looked up before `auto` is decided: deciding takes the mesh's hull.
    let memo_key = format!("{}/{role:?}/{spec:?}@{}", mesh.digest, scale.to_bits());
    let memo = MEMO.get_or_init(|| Mutex::new(BTreeMap::new()));
    if let Some(shape) = memo.lock().ok().and_then(|m| m.get(&memo_key).cloned()) {
        return shape;
    }
    let kind = kind(mesh, role, spec);
    let p = params(spec);
    let key = decomposition_key(mesh, &p);
    let most = spec.max_hull_vertices.unwrap_or(DEFAULT_MAX_HULL_VERTICES) as usize;
    let most_a_piece = spec.max_hull_vertices.unwrap_or(DEFAULT_MAX_PIECE_VERTICES) as usize;
    let pieces = || {
        PartKind::Pieces(Arc::new(decomposed(
            &decomposition(mesh, &p, &key),
            most_a_piece,
            scale,
        )))
    };
    let shape = match kind {
        ColliderKind::Hull | ColliderKind::Auto => {
            // The hull of the hull's vertices is the mesh's hull.
            let hull: Vec<Vector> = mesh
                .hull_vertices()
                .iter()
                .map(|v| to_vector(*v, scale))
                .collect();
            capped_hull(&hull, most).map_or_else(pieces, PartKind::Convex)
        }
        ColliderKind::Hulls => {
            match given_hulls(mesh, p.max_convex_hulls as usize, most_a_piece, scale) {
                hulls if hulls.is_empty() => pieces(),
                hulls => PartKind::Pieces(Arc::new(hulls)),
            }
        }
        ColliderKind::Trimesh => SharedShape::trimesh(points(mesh, scale), mesh.triangles.clone())
            .map_or_else(|_| pieces(), PartKind::Mesh),
        ColliderKind::Decomposition => pieces(),
    };
    if let Ok(mut m) = memo.lock() {
        m.insert(memo_key, shape.clone());
    }
    shape
}

/// The convex hull of `points` with at most `most` vertices: where the full
/// hull has more, the hull of `most` of its vertices picked farthest first
/// (each the farthest from those picked before, starting from the farthest
/// from their centre), which keeps the extremes of the shape. Deterministic:
/// ties go to the lower index.
pub fn capped_hull(points: &[Vector], most: usize) -> Option<SharedShape> {
    let hull = SharedShape::convex_hull(points)?;
    let vertices = hull.as_convex_polyhedron()?.points();
    if vertices.len() <= most {
        return Some(hull);
    }
    let centre = vertices.iter().fold(Vector::ZERO, |a, v| a + *v) / vertices.len() as f32;
    let farthest = |d: &[f32]| {
        d.iter()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |best, (i, &x)| {
                if x > best.1 { (i, x) } else { best }
            })
            .0
    };
    let mut nearest: Vec<f32> = vertices.iter().map(|v| (*v - centre).length()).collect();
    let mut picked = Vec::with_capacity(most);
    while picked.len() < most {
        let i = farthest(&nearest);
        picked.push(vertices[i]);
        for (d, v) in nearest.iter_mut().zip(vertices) {
            *d = d.min((*v - vertices[i]).length());
        }
    }
    SharedShape::convex_hull(&picked)
}

/// Convex pieces: points and faces of each hull, as VHACD gave them.
pub type Hulls = Vec<(Vec<[f32; 3]>, Vec<[u32; 3]>)>;

/// Convex meshes, built the same way from fresh or cached hulls; a piece of
/// more than `most` vertices becomes its capped hull ([`capped_hull`]).
fn decomposed(hulls: &Hulls, most: usize, scale: f32) -> Vec<SharedShape> {
    let pieces: Vec<SharedShape> = hulls
        .iter()
        .filter_map(|(points, faces)| {
            let points: Vec<Vector> = points
                .iter()
                .map(|p| Vector::new(p[0], p[1], p[2]) * scale)
                .collect();
            if points.len() > most {
                capped_hull(&points, most)
            } else {
                SharedShape::convex_mesh(points, faces)
            }
        })
        .collect();
    if pieces.is_empty() {
        // Nothing usable came back: a ball where the mesh is keeps the body simulable.
        return vec![SharedShape::ball(0.001)];
    }
    pieces
}

/// The name of a mesh's decomposition with parameters `p`.
fn decomposition_key(mesh: &MeshShape, p: &VHACDParameters) -> String {
    let mut h = Sha256::new();
    h.update(b"leap-vhacd-v1\n");
    h.update(mesh.digest.as_bytes());
    h.update(format!(
        "\n{} {} {}\n",
        p.resolution,
        p.concavity.to_bits(),
        p.max_convex_hulls
    ));
    leap_common::identity::hex(&h.finalize())
}

/// Where decompositions are kept ([`crate::disk_cache::folder`]).
pub fn cache_dir() -> Option<PathBuf> {
    crate::disk_cache::folder("decompositions")
}

/// The decomposition of `mesh`: read from the cache, else computed and stored.
pub fn decomposition(mesh: &MeshShape, p: &VHACDParameters, key: &str) -> Arc<Hulls> {
    decomposition_in(cache_dir().as_deref(), mesh, p, key)
}

fn decomposition_in(
    dir: Option<&Path>,
    mesh: &MeshShape,
    p: &VHACDParameters,
    key: &str,
) -> Arc<Hulls> {
    let file = dir.map(|d| d.join(format!("{key}.json")));
    if let Some(hulls) = file.as_ref().and_then(|f| read_cached(f, key, mesh)) {
        return Arc::new(hulls);
    }
    let points = points(mesh, 1.0);
    // Exact hulls (of the mesh's own points) need the voxel-to-triangle map.
    let decomposition = VHACD::decompose(p, &points, &mesh.triangles, true);
    let hulls: Hulls = decomposition
        .compute_exact_convex_hulls(&points, &mesh.triangles)
        .into_iter()
        .map(|(points, faces)| (points.iter().map(|v| [v.x, v.y, v.z]).collect(), faces))
        .collect();
    if let Some(file) = &file {
        // A cache that cannot be written costs time, never a result.
        let _ = write_cached(file, key, &hulls);
    }
    Arc::new(hulls)
}

/// The most bytes a cached decomposition is read to: far above what the
/// largest mesh a job may load decomposes into.
const MAX_CACHED_BYTES: u64 = 256 << 20;

/// The file: its key, the SHA-256 of the rest, then the hulls as JSON (f32
/// round-trips exactly). Trusted only where the cache folder is writable by
/// its owner alone, the hash matches, faces are in range and every hull point
/// lies on the mesh's surface (VHACD's exact hulls are made of the mesh's
/// points and of points where its cuts cross the mesh's triangles): anything
/// else is computed again, so a damaged or planted file (hulls scaled, moved)
/// can cost time but never change a collider.
fn read_cached(file: &Path, key: &str, mesh: &MeshShape) -> Option<Hulls> {
    let json = crate::disk_cache::read(file, key, MAX_CACHED_BYTES)?;
    let hulls: Hulls = serde_json::from_str(&json).ok()?;
    let own = points(mesh, 1.0);
    let surface = SharedShape::trimesh(own.clone(), mesh.triangles.clone()).ok()?;
    // Far below any change that moves a collider, far above f32 rounding.
    let (lo, hi) = own
        .iter()
        .fold((own[0], own[0]), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let tolerance = 1e-5 * (hi - lo).length() + 1e-7;
    let sound = hulls.iter().all(|(points, faces)| {
        faces.iter().flatten().all(|&i| (i as usize) < points.len())
            && points.iter().all(|p| {
                let p = Vector::new(p[0], p[1], p[2]);
                surface.0.distance_to_local_point(p, false) <= tolerance
            })
    });
    sound.then_some(hulls)
}

fn write_cached(file: &Path, key: &str, hulls: &Hulls) -> std::io::Result<()> {
    crate::disk_cache::write(file, key, &serde_json::to_string(hulls)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed L-shaped prism: concave, so VHACD cuts it.
    fn l_prism() -> MeshShape {
        let outline = [
            [0.0, 0.0],
            [0.04, 0.0],
            [0.04, 0.02],
            [0.02, 0.02],
            [0.02, 0.04],
            [0.0, 0.04],
        ];
        let mut vertices: Vec<[f64; 3]> = outline.iter().map(|p| [p[0], p[1], 0.0]).collect();
        vertices.extend(outline.iter().map(|p| [p[0], p[1], 0.02]));
        let n = outline.len() as u32;
        // The L as two quads (a fan would cross the notch), bottom down, top up.
        let caps = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]];
        let mut triangles = Vec::new();
        for [a, b, c] in caps {
            triangles.push([a, c, b]);
            triangles.push([a + n, b + n, c + n]);
        }
        for i in 0..n {
            let j = (i + 1) % n;
            triangles.push([i, j, j + n]);
            triangles.push([i, j + n, i + n]);
        }
        MeshShape {
            file: "l.obj".into(),
            vertices,
            triangles,
            colors: None,
            closed: true,
            digest: "l-prism".into(),
            uvs: None,
        }
    }

    fn cache(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("leap-collider-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir.join("decompositions")
    }

    #[test]
    fn a_cached_decomposition_is_used_only_when_it_is_sound() {
        let (mesh, p) = (
            l_prism(),
            VHACDParameters {
                resolution: 16,
                ..Default::default()
            },
        );
        let key = decomposition_key(&mesh, &p);
        let dir = cache("sound");
        let fresh = decomposition_in(Some(&dir), &mesh, &p, &key);
        let file = dir.join(format!("{key}.json"));
        assert_eq!(
            read_cached(&file, &key, &mesh).as_ref(),
            Some(&*fresh),
            "kept"
        );
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&dir).expect("made").permissions().mode();
        assert_eq!(mode & 0o077, 0, "the owner's alone: {mode:o}");

        // A planted hull point that is not the mesh's, with its hash made right.
        let mut planted = (*fresh).clone();
        planted[0].0[0] = [1.0, 1.0, 1.0];
        write_cached(&file, &key, &planted).expect("written");
        assert_eq!(
            read_cached(&file, &key, &mesh),
            None,
            "not the mesh's points"
        );
        let mut out_of_range = (*fresh).clone();
        out_of_range[0].1[0] = [0, 1, 9999];
        write_cached(&file, &key, &out_of_range).expect("written");
        assert_eq!(
            read_cached(&file, &key, &mesh),
            None,
            "a face past the points"
        );
        // A damaged byte fails the hash.
        write_cached(&file, &key, &fresh).expect("written");
        let mut text = std::fs::read_to_string(&file).expect("read");
        let at = text.rfind(']').expect("json") - 1;
        text.replace_range(at..at + 1, "7");
        std::fs::write(&file, text).expect("damaged");
        assert_eq!(read_cached(&file, &key, &mesh), None, "hash mismatch");

        // Rebuilt from scratch after the damage: the same hulls as the first time.
        assert_eq!(*decomposition_in(Some(&dir), &mesh, &p, &key), *fresh);
        // A folder others may write to is not trusted, even with a sound file.
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).expect("chmod");
        assert_eq!(
            read_cached(&file, &key, &mesh),
            None,
            "world-writable folder"
        );
        std::fs::remove_dir_all(dir.parent().expect("scratch")).expect("clean up");
    }

    /// A UV sphere of `rings` x `segments` vertices (about 2 x rings x
    /// segments faces), radius 0.03.
    fn sphere_points(rings: usize, segments: usize) -> Vec<Vector> {
        let mut points = vec![Vector::new(0.0, 0.0, 0.03), Vector::new(0.0, 0.0, -0.03)];
        for r in 1..rings {
            let theta = std::f32::consts::PI * r as f32 / rings as f32;
            for k in 0..segments {
                let phi = std::f32::consts::TAU * k as f32 / segments as f32;
                points.push(
                    Vector::new(
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    ) * 0.03,
                );
            }
        }
        points
    }

    /// A 5,000-face ball keeps 64 of its vertices, all on its surface, and
    /// 91% of its volume; a hull under the cap is the full hull.
    #[test]
    fn a_high_poly_hull_is_capped_in_vertices() {
        let points = sphere_points(50, 50);
        let full = SharedShape::convex_hull(&points).expect("a hull");
        let full_volume = full.mass_properties(1.0).mass();
        let capped = capped_hull(&points, DEFAULT_MAX_HULL_VERTICES as usize).expect("a hull");
        let kept = capped.as_convex_polyhedron().expect("convex").points();
        assert_eq!(kept.len(), DEFAULT_MAX_HULL_VERTICES as usize);
        assert!(kept.iter().all(|v| (v.length() - 0.03).abs() < 1e-6));
        let ratio = capped.mass_properties(1.0).mass() / full_volume;
        assert!((0.90..=1.0).contains(&ratio), "volume ratio {ratio}");
        // Deterministic, and the full hull below the cap.
        let again = capped_hull(&points, DEFAULT_MAX_HULL_VERTICES as usize).expect("a hull");
        assert_eq!(again.as_convex_polyhedron().expect("convex").points(), kept);
        let small = sphere_points(4, 6);
        let under = capped_hull(&small, 64).expect("a hull");
        assert_eq!(
            under.as_convex_polyhedron().expect("convex").points().len(),
            full_vertices(&small)
        );
    }

    fn full_vertices(points: &[Vector]) -> usize {
        SharedShape::convex_hull(points)
            .expect("a hull")
            .as_convex_polyhedron()
            .expect("convex")
            .points()
            .len()
    }

    /// Two boxes as a VHACD file holds them: closed, convex, not touching.
    fn two_boxes() -> MeshShape {
        let cube = |dx: f64| {
            let v: Vec<[f64; 3]> = (0..8)
                .map(|k| {
                    let b = |bit: u32| f64::from((k >> bit) & 1) * 0.02;
                    [b(0) + dx, b(1), b(2)]
                })
                .collect();
            v
        };
        // Faces of the unit cube, outward (corners numbered x + 2y + 4z).
        let faces = [
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        let mut vertices = cube(0.0);
        vertices.extend(cube(0.05));
        let mut triangles: Vec<[u32; 3]> = faces.to_vec();
        triangles.extend(faces.iter().map(|f| f.map(|i| i + 8)));
        MeshShape {
            file: "hulls.obj".into(),
            vertices,
            triangles,
            colors: None,
            closed: true,
            digest: "two-boxes".into(),
            uvs: None,
        }
    }

    #[test]
    fn a_set_of_hulls_is_used_as_given() {
        let mesh = two_boxes();
        assert!(
            (mesh.volume() - 2.0 * 0.02f64.powi(3)).abs() < 1e-12,
            "outward"
        );
        let spec = CollisionSpec::default();
        assert_eq!(kind(&mesh, Role::Dynamic, &spec), ColliderKind::Hulls);
        let PartKind::Pieces(pieces) = mesh_shape(&mesh, Role::Dynamic, &spec, 1.0) else {
            panic!("pieces");
        };
        assert_eq!(pieces.len(), 2, "one piece per hull, none cut");
        for (piece, dx) in pieces.iter().zip([0.0, 0.05]) {
            let volume = piece.mass_properties(1.0).mass();
            assert!((volume - 0.02f32.powi(3)).abs() < 1e-9, "{volume}");
            let aabb = piece.compute_local_aabb();
            assert!((aabb.mins.x - dx).abs() < 1e-6, "{aabb:?}");
        }
        // One box alone is convex: a hull, as before.
        let one = MeshShape {
            vertices: mesh.vertices[..8].to_vec(),
            triangles: mesh.triangles[..12].to_vec(),
            digest: "one-box".into(),
            ..mesh.clone()
        };
        assert_eq!(kind(&one, Role::Dynamic, &spec), ColliderKind::Hull);
        // The L is one concave surface: decomposed.
        assert_eq!(
            kind(&l_prism(), Role::Dynamic, &spec),
            ColliderKind::Decomposition
        );
    }

    #[test]
    fn decomposition_pieces_are_capped_in_vertices() {
        let ball: Vec<[f32; 3]> = sphere_points(30, 30)
            .iter()
            .map(|v| [v.x, v.y, v.z])
            .collect();
        let small: Vec<[f32; 3]> = sphere_points(3, 4)
            .iter()
            .map(|v| [v.x, v.y, v.z])
            .collect();
        let small_hull =
            SharedShape::convex_hull(&small.iter().map(|p| Vector::from(*p)).collect::<Vec<_>>())
                .expect("a hull");
        let small_faces = small_hull
            .as_convex_polyhedron()
            .expect("convex")
            .to_trimesh()
            .1;
        let hulls: Hulls = vec![(ball, Vec::new()), (small.clone(), small_faces)];
        let pieces = decomposed(&hulls, 24, 1.0);
        let counts: Vec<usize> = pieces
            .iter()
            .map(|p| p.as_convex_polyhedron().expect("convex").points().len())
            .collect();
        assert_eq!(
            counts,
            vec![24, small.len()],
            "the big piece capped, the small as given"
        );
    }

    #[test]
    fn a_set_of_hulls_over_the_cap_merges_neighbours_first() {
        let cube = |x: f32| -> Vec<Vector> {
            (0..8)
                .map(|k| {
                    let b = |bit: u32| ((k >> bit) & 1) as f32;
                    Vector::new(x + b(0), b(1), b(2))
                })
                .collect()
        };
        // Two pairs of cubes, each pair 5 cm apart, the pairs 2 m apart.
        let sets = vec![cube(0.0), cube(3.0), cube(1.05), cube(4.05)];
        let two = merged(sets.clone(), 2);
        assert_eq!(two.len(), 2);
        let xs = |s: &[Vector]| {
            let lo = s.iter().map(|v| v.x).fold(f32::INFINITY, f32::min);
            let hi = s.iter().map(|v| v.x).fold(f32::NEG_INFINITY, f32::max);
            (lo, hi)
        };
        assert_eq!(xs(&two[0]), (0.0, 2.05), "the near pair merged");
        assert_eq!(xs(&two[1]), (3.0, 5.05));
        assert_eq!(merged(sets.clone(), 8), sets, "under the cap: as given");
        assert_eq!(merged(sets.clone(), 2), two, "the same again");
    }
}
