//! Meshes drawn at a triangle budget: an object whose meshes have more
//! triangles than `[scene] drawn_triangles` is drawn with simplified copies
//! (meshoptimizer's quadric simplifier, the faces' colours carried as vertex
//! attributes so colour borders stay where they are), made once per mesh and
//! budget. Collision, grasp points and the scene check read the mesh as loaded.
//!
//! The simplifier is single-threaded and deterministic, so a simplified mesh is
//! the same on every worker and the shards stay byte-identical.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

use leap_scene::assets::{MeshShape, Part, Shape};

/// How much a colour difference weighs against a position error (both
/// relative: colours in 0..1, positions over the mesh's extent).
const COLOUR_WEIGHT: f32 = 0.5;

/// The parts of one body with its meshes simplified so that together they
/// have at most `budget` triangles (each mesh its share, by its triangles);
/// the parts themselves where they are within it.
pub fn within_budget(parts: &[Part], budget: usize) -> std::borrow::Cow<'_, [Part]> {
    let total: usize = parts.iter().map(mesh_triangles).sum();
    if total <= budget {
        return std::borrow::Cow::Borrowed(parts);
    }
    let drawn = parts
        .iter()
        .map(|part| match &part.shape {
            Shape::Mesh(m) => {
                let share = (budget * m.triangles.len() / total).max(1);
                Part {
                    shape: Shape::Mesh(simplified(m, share)),
                    ..part.clone()
                }
            }
            _ => part.clone(),
        })
        .collect();
    std::borrow::Cow::Owned(drawn)
}

fn mesh_triangles(part: &Part) -> usize {
    match &part.shape {
        Shape::Mesh(m) => m.triangles.len(),
        _ => 0,
    }
}

/// Simplified copies by mesh digest, budget, and whether the faces keep
/// their colours (a recoloured asset's copy has none).
type Simplified = BTreeMap<(String, usize, bool), Arc<MeshShape>>;

/// `mesh` with at most `most` triangles (or as few as its topology allows),
/// from the process's memory when it was simplified before.
pub fn simplified(mesh: &Arc<MeshShape>, most: usize) -> Arc<MeshShape> {
    if mesh.triangles.len() <= most {
        return mesh.clone();
    }
    static MEMO: OnceLock<Mutex<Simplified>> = OnceLock::new();
    let key = (mesh.digest.clone(), most, mesh.colors.is_some());
    let memo = MEMO.get_or_init(|| Mutex::new(BTreeMap::new()));
    if let Some(found) = memo.lock().ok().and_then(|m| m.get(&key).cloned()) {
        return found;
    }
    let out = Arc::new(simplify(mesh, most));
    if let Ok(mut m) = memo.lock() {
        m.insert(key, out.clone());
    }
    out
}

fn simplify(mesh: &MeshShape, most: usize) -> MeshShape {
    simplify_in(crate::disk_cache::folder("drawn").as_deref(), mesh, most)
}

/// [`simplify`], its cache in `dir` (`None`: none).
fn simplify_in(dir: Option<&std::path::Path>, mesh: &MeshShape, most: usize) -> MeshShape {
    // Welded by position: an STL repeats every corner per face, and an
    // unwelded mesh has no edge to collapse.
    let (welded, positions) = mesh.welded();
    let mut indices = Vec::with_capacity(mesh.triangles.len() * 3);
    let mut kept = Vec::with_capacity(mesh.triangles.len());
    for (k, t) in mesh.triangles.iter().enumerate() {
        let w = t.map(|i| welded[i as usize]);
        if w[0] != w[1] && w[1] != w[2] && w[0] != w[2] {
            indices.extend(w);
            kept.push(k);
        }
    }
    let points: Vec<[f32; 3]> = positions.iter().map(|p| p.map(|c| c as f32)).collect();
    // A vertex's colour: the mean of its faces'.
    let colours: Option<Vec<[f32; 3]>> = mesh.colors.as_ref().map(|c| {
        let mut sum = vec![[0.0f64; 4]; points.len()];
        for (t, &k) in indices.chunks(3).zip(&kept) {
            for &i in t {
                let s = &mut sum[i as usize];
                for j in 0..3 {
                    s[j] += c[k][j];
                }
                s[3] += 1.0;
            }
        }
        sum.iter()
            .map(|s| [0, 1, 2].map(|j| (s[j] / s[3].max(1.0)) as f32))
            .collect()
    });
    let target = most * 3;
    // Worked out once per mesh and budget, then read from the cache by every
    // later process: meshoptimizer is a fifth of a worker's start on scans.
    let key = drawn_key(mesh, most);
    let file = dir.map(|d| d.join(format!("{key}.json")));
    let cached = file
        .as_ref()
        .and_then(|f| crate::disk_cache::read(f, &key, MAX_CACHED_BYTES))
        .and_then(|json| serde_json::from_str::<Vec<u32>>(&json).ok())
        // Triangles of the mesh's own corners, or worked out again.
        .filter(|r| r.len() % 3 == 0 && r.iter().all(|&i| (i as usize) < points.len()));
    let result = cached.unwrap_or_else(|| {
        let result = simplified_indices(&indices, &points, colours.as_deref(), target);
        if let (Some(file), Ok(json)) = (&file, serde_json::to_string(&result)) {
            // A cache that cannot be written costs time, never a result.
            let _ = crate::disk_cache::write(file, &key, &json);
        }
        result
    });
    let triangles: Vec<[u32; 3]> = result.chunks(3).map(|t| [t[0], t[1], t[2]]).collect();
    let colors = colours.map(|c| {
        triangles
            .iter()
            .map(|t| {
                [0, 1, 2].map(|j| f64::from(t.iter().map(|&i| c[i as usize][j]).sum::<f32>() / 3.0))
            })
            .collect()
    });
    MeshShape {
        file: mesh.file.clone(),
        vertices: positions,
        triangles,
        colors,
        closed: mesh.closed,
        digest: format!("{}-drawn-{most}", mesh.digest),
        uvs: None,
    }
}

/// The most bytes a cached simplified mesh is read to.
const MAX_CACHED_BYTES: u64 = 64 << 20;

/// The name of `mesh`'s simplification to `most` triangles.
fn drawn_key(mesh: &MeshShape, most: usize) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(b"leap-drawn-v1\n");
    h.update(mesh.digest.as_bytes());
    h.update(format!(
        "\n{most} {} {}\n",
        mesh.colors.is_some(),
        COLOUR_WEIGHT.to_bits()
    ));
    leap_common::identity::hex(&h.finalize())
}

/// meshoptimizer's simplification of welded `indices` to at most `target`
/// indices, colours kept as attributes where the mesh has them.
fn simplified_indices(
    indices: &[u32],
    points: &[[f32; 3]],
    colours: Option<&[[f32; 3]]>,
    target: usize,
) -> Vec<u32> {
    // Any error up to the mesh's whole extent: the budget is what counts,
    // and the simplifier keeps the shape as well as that many triangles can.
    let error = 1.0;
    let mut result = match colours {
        Some(c) => {
            let flat: Vec<f32> = c.iter().flatten().copied().collect();
            meshopt::simplify_with_attributes_and_locks_decoder(
                indices,
                points,
                &flat,
                &[COLOUR_WEIGHT; 3],
                std::mem::size_of::<[f32; 3]>(),
                &vec![false; points.len()],
                target,
                error,
                meshopt::SimplifyOptions::None,
                None,
            )
        }
        None => meshopt::simplify_decoder(
            indices,
            points,
            target,
            error,
            meshopt::SimplifyOptions::None,
            None,
        ),
    };
    // Topology (many small pieces, open borders) can stop it short: then the
    // sloppy simplifier, which merges vertices on a grid, reaches the budget.
    if result.len() > target {
        result = meshopt::simplify_sloppy_decoder(indices, points, target, error, None);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_simplification_is_read_back_from_the_cache_unless_it_is_unsound() {
        let dir = std::env::temp_dir().join(format!("leap-drawn-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mesh = ball(0.02, 30, 60);
        let fresh = simplify_in(Some(&dir), &mesh, 200);
        assert!(fresh.triangles.len() <= 200 && fresh.triangles.len() > 100);
        let file = dir.join(format!("{}.json", drawn_key(&mesh, 200)));
        assert!(file.exists(), "stored");
        assert_eq!(
            simplify_in(Some(&dir), &mesh, 200),
            fresh,
            "read back the same"
        );
        // What is read is used: an entry of one triangle gives one.
        let key = drawn_key(&mesh, 200);
        crate::disk_cache::write(&file, &key, "[0,1,2]").expect("written");
        assert_eq!(
            simplify_in(Some(&dir), &mesh, 200).triangles,
            vec![[0, 1, 2]]
        );
        // A corner the mesh does not have, or a damaged file: worked out again.
        crate::disk_cache::write(&file, &key, "[0,1,99999]").expect("written");
        assert_eq!(simplify_in(Some(&dir), &mesh, 200), fresh);
        std::fs::write(&file, "damaged").expect("written");
        assert_eq!(simplify_in(Some(&dir), &mesh, 200), fresh);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A closed UV sphere of radius `r` with `rings` x `segments` quads, the
    /// top half red and the bottom blue.
    fn ball(r: f64, rings: u32, segments: u32) -> MeshShape {
        let mut vertices = vec![[0.0, 0.0, r], [0.0, 0.0, -r]];
        for i in 1..rings {
            let th = std::f64::consts::PI * f64::from(i) / f64::from(rings);
            for j in 0..segments {
                let ph = std::f64::consts::TAU * f64::from(j) / f64::from(segments);
                vertices.push([
                    r * th.sin() * ph.cos(),
                    r * th.sin() * ph.sin(),
                    r * th.cos(),
                ]);
            }
        }
        let at = |i: u32, j: u32| 2 + (i - 1) * segments + j % segments;
        let mut triangles = Vec::new();
        for j in 0..segments {
            triangles.push([0, at(1, j), at(1, j + 1)]);
            triangles.push([1, at(rings - 1, j + 1), at(rings - 1, j)]);
            for i in 1..rings - 1 {
                triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        let colors = triangles
            .iter()
            .map(|t| {
                let z: f64 = t.iter().map(|&i| vertices[i as usize][2]).sum();
                if z > 0.0 {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.0, 0.0, 1.0]
                }
            })
            .collect();
        MeshShape {
            file: "ball.obj".into(),
            vertices,
            triangles,
            colors: Some(colors),
            closed: true,
            digest: format!("ball-{rings}-{segments}"),
            uvs: None,
        }
    }

    #[test]
    fn a_high_poly_mesh_is_drawn_within_its_budget_and_keeps_its_shape_and_colours() {
        let full = Arc::new(ball(0.03, 60, 60));
        assert!(full.triangles.len() > 7_000);
        let drawn = simplified(&full, 500);
        assert!(drawn.triangles.len() <= 500, "{}", drawn.triangles.len());
        assert!(
            drawn.triangles.len() >= 400,
            "close to the budget: {}",
            drawn.triangles.len()
        );
        // Its vertices are the ball's, on its surface; its volume near the ball's.
        for t in &drawn.triangles {
            for &i in t {
                let v = drawn.vertices[i as usize];
                let r = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                assert!((r - 0.03).abs() < 1e-9);
            }
        }
        let ratio = drawn.volume() / full.volume();
        assert!((0.95..=1.0).contains(&ratio), "volume ratio {ratio}");
        // Red above, blue below, as the faces were.
        let colors = drawn.colors.as_ref().expect("colours kept");
        for (t, c) in drawn.triangles.iter().zip(colors) {
            let z: f64 = t
                .iter()
                .map(|&i| drawn.vertices[i as usize][2])
                .sum::<f64>()
                / 3.0;
            if z > 0.005 {
                assert!(c[0] > 0.9 && c[2] < 0.1, "{c:?} at {z}");
            } else if z < -0.005 {
                assert!(c[2] > 0.9 && c[0] < 0.1, "{c:?} at {z}");
            }
        }
        // The same copy again, and the mesh itself within the budget.
        assert!(Arc::ptr_eq(&drawn, &simplified(&full, 500)));
        assert!(Arc::ptr_eq(&full, &simplified(&full, 10_000)));
    }

    #[test]
    fn an_objects_budget_is_shared_by_its_meshes() {
        let part = |m: MeshShape| Part {
            origin: nalgebra::Isometry3::identity(),
            shape: Shape::Mesh(Arc::new(m)),
            color: [0.5; 3],
        };
        let (big, small) = (ball(0.03, 60, 60), ball(0.01, 20, 20));
        let (nb, ns) = (big.triangles.len(), small.triangles.len());
        let parts = vec![part(big), part(small)];
        let drawn = within_budget(&parts, 1_000);
        let counts: Vec<usize> = drawn.iter().map(mesh_triangles).collect();
        assert!(counts.iter().sum::<usize>() <= 1_000, "{counts:?}");
        assert!(
            counts[0] > counts[1],
            "shared by size: {counts:?} of {nb} and {ns}"
        );
        assert!(matches!(
            within_budget(&parts, nb + ns),
            std::borrow::Cow::Borrowed(_)
        ));
    }
}
