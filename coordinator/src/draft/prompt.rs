//! What the model is told: the job file's schema and reference, example job
//! files, the assets it may name (with their sizes), and, after each draft,
//! what the checks found.

use std::path::{Path, PathBuf};

use leap_scene::assets::{AssetSource, LoadOptions, Shape};
use nalgebra::Point3;

/// The reference a drafting model reads: the same page users read.
const REFERENCE: &str = include_str!("../../../docs/job-format.md");

/// The examples shown when `--examples` names none.
const DEFAULT_EXAMPLES: [(&str, &str); 2] = [
    ("jobs/hanoi.toml", include_str!("../../../jobs/hanoi.toml")),
    ("jobs/river.toml", include_str!("../../../jobs/river.toml")),
];

/// An asset a job may name.
#[derive(Clone, Debug, PartialEq)]
pub struct AssetEntry {
    /// Its path inside the assets folder, as `asset = "..."` names it.
    pub name: String,
    /// What it is made of: `box`, `cylinder`, `sphere`, `mesh` (several: joined by `+`).
    pub shapes: String,
    /// Its collision geometry's extent along x, y and z, metres (in its own frame).
    pub extent_m: [f64; 3],
}

/// The URDF files in `dir` (the arm left out: every scene has it), loaded as the
/// simulator loads them; one that does not load is left out with a note.
pub fn catalogue(dir: &Path) -> anyhow::Result<Vec<AssetEntry>> {
    let mut names = Vec::new();
    walk(dir, dir, &mut names)
        .map_err(|e| anyhow::anyhow!("cannot list the assets in {}: {e}", dir.display()))?;
    names.sort();
    let source = AssetSource::Dir(dir.to_path_buf());
    let mut entries = Vec::new();
    for name in names {
        if name == leap_common::job_file::ARM_ASSET {
            continue;
        }
        match source.load(&name, &LoadOptions::default()) {
            Ok(asset) => {
                let parts = &asset.body().collisions;
                let mut shapes: Vec<&str> = parts.iter().map(|p| p.shape.kind()).collect();
                shapes.dedup();
                entries.push(AssetEntry {
                    name,
                    shapes: shapes.join("+"),
                    extent_m: extent(parts),
                });
            }
            Err(e) => leap_common::note!("draft: leaving out the asset {name}: {e}"),
        }
    }
    Ok(entries)
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            walk(root, &path, out)?;
        } else if path.extension().is_some_and(|e| e == "urdf")
            && let Ok(rel) = path.strip_prefix(root)
        {
            out.push(rel.to_string_lossy().into_owned());
        }
    }
    Ok(())
}

/// The axis-aligned extent of placed parts.
fn extent(parts: &[leap_scene::assets::Part]) -> [f64; 3] {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for part in parts {
        let corners = |h: [f64; 3]| -> Vec<[f64; 3]> {
            (0..8)
                .map(|i| {
                    let s = |bit: i32| if i & bit == 0 { -1.0 } else { 1.0 };
                    [s(1) * h[0], s(2) * h[1], s(4) * h[2]]
                })
                .collect()
        };
        let points = match &part.shape {
            Shape::Box(size) => corners([size[0] / 2.0, size[1] / 2.0, size[2] / 2.0]),
            Shape::Cylinder { radius, length } => corners([*radius, *radius, length / 2.0]),
            Shape::Sphere(r) => corners([*r; 3]),
            Shape::Mesh(mesh) => mesh.vertices.clone(),
        };
        for p in points {
            let q = part.origin * Point3::new(p[0], p[1], p[2]);
            for k in 0..3 {
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
    }
    std::array::from_fn(|k| if hi[k] >= lo[k] { hi[k] - lo[k] } else { 0.0 })
}

/// `path` written relative to `base` (both made absolute), as a job file's
/// `scene.assets` is read: against the job file's folder.
pub fn relative(path: &Path, base: &Path) -> PathBuf {
    let absolute = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    let (path, base) = (absolute(path), absolute(base));
    let common = path
        .components()
        .zip(base.components())
        .take_while(|(a, b)| a == b)
        .count();
    let mut rel = PathBuf::new();
    for _ in base.components().skip(common) {
        rel.push("..");
    }
    for c in path.components().skip(common) {
        rel.push(c);
    }
    if rel.as_os_str().is_empty() {
        rel.push(".");
    }
    rel
}

/// The first message: the task, the rules, and what there is to build with.
pub fn system(
    schema: &str,
    examples: &[(String, String)],
    assets: &[AssetEntry],
    assets_setting: &str,
) -> String {
    let mut s = String::new();
    s.push_str(
        "You write job files for leap, which turns a long-horizon tabletop manipulation task \
         into a serialized state machine (SMSL: every state by Cartesian product of entities \
         over positions, filtered by state constraints; operations as templates; transitions \
         filtered by transition constraints) and records demonstrations of every transition \
         with a simulated UR5 arm and a suction gripper.\n\n\
         Answer with exactly one complete job file in TOML inside one ```toml fenced block, \
         and nothing else. After each draft you will be told what leap's checks found: \
         (1) the loader (syntax, keys, names, expressions), (2) the planner (states, \
         operations, transitions, reachability, a goal), (3) the scripted expert in the \
         simulator on a sample of transitions. Fix what they report and answer with the \
         whole corrected file.\n\n",
    );
    s.push_str(&format!(
        "In [scene], set assets = \"{assets_setting}\" and name only these assets (path \
         inside that folder, what their collision geometry is made of, and its extent \
         x * y * z in metres); the arm (ur5) is in every scene and is not named:\n"
    ));
    for a in assets {
        s.push_str(&format!(
            "- {} ({}, {:.3} x {:.3} x {:.3} m)\n",
            a.name, a.shapes, a.extent_m[0], a.extent_m[1], a.extent_m[2]
        ));
    }
    s.push_str("\n# The job file reference (docs/job-format.md)\n\n");
    s.push_str(REFERENCE);
    s.push_str(
        "\n\n# The job file's JSON Schema (what the loader accepts, structurally)\n\n```json\n",
    );
    s.push_str(schema.trim_end());
    s.push_str("\n```\n");
    for (name, text) in examples {
        s.push_str(&format!(
            "\n# Example: {name}\n\n```toml\n{}\n```\n",
            text.trim_end()
        ));
    }
    s
}

/// The examples: the files named, else the shipped ones.
pub fn examples(files: &[PathBuf]) -> anyhow::Result<Vec<(String, String)>> {
    if files.is_empty() {
        return Ok(DEFAULT_EXAMPLES
            .iter()
            .map(|(n, t)| (n.to_string(), t.to_string()))
            .collect());
    }
    files
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(f)
                .map_err(|e| anyhow::anyhow!("--examples {}: cannot read it: {e}", f.display()))?;
            Ok((f.display().to_string(), text))
        })
        .collect()
}

/// The first request of the user.
pub fn task(description: &str) -> String {
    format!("Write the job file for this task:\n\n{description}")
}

/// The job file in an answer: the first ```toml block (or an unlabelled one),
/// else the whole answer when it reads as TOML with a `[task]` table.
pub fn job_in(answer: &str) -> Option<String> {
    let mut rest = answer;
    while let Some(start) = rest.find("```") {
        let after = &rest[start + 3..];
        let (label, body) = after.split_once('\n')?;
        let label = label.trim();
        let Some(end) = body.find("```") else {
            // An unclosed block: the answer was cut off; take what there is.
            return (label.is_empty() || label == "toml").then(|| body.to_string());
        };
        if label.is_empty() || label == "toml" {
            return Some(body[..end].to_string());
        }
        rest = &body[end + 3..];
    }
    let trimmed = answer.trim();
    (trimmed.contains("[task]") && toml::from_str::<toml::Table>(trimmed).is_ok())
        .then(|| format!("{trimmed}\n"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_job_is_the_toml_block_of_an_answer() {
        let answer = "Here it is:\n```json\n{}\n```\n```toml\n[task]\nname = \"x\"\n```\nDone.";
        assert_eq!(job_in(answer).as_deref(), Some("[task]\nname = \"x\"\n"));
        assert_eq!(
            job_in("```\n[task]\n```").as_deref(),
            Some("[task]\n"),
            "an unlabelled block"
        );
        assert_eq!(
            job_in("[task]\nname = \"x\"\n").as_deref(),
            Some("[task]\nname = \"x\"\n"),
            "bare TOML"
        );
    }

    #[test]
    fn prose_holds_no_job() {
        assert_eq!(job_in("I would model the rings as entities."), None);
        assert_eq!(job_in("```python\nprint(1)\n```"), None);
    }

    #[test]
    fn a_cut_off_block_is_taken_as_far_as_it_goes() {
        assert_eq!(
            job_in("```toml\n[task]\nname = \"x").as_deref(),
            Some("[task]\nname = \"x")
        );
    }

    #[test]
    fn relative_paths_climb_out_of_the_base() {
        assert_eq!(
            relative(Path::new("/a/b/assets"), Path::new("/a/b/jobs")),
            PathBuf::from("../assets")
        );
        assert_eq!(
            relative(Path::new("/a/b"), Path::new("/a/b")),
            PathBuf::from(".")
        );
    }

    #[test]
    fn the_shipped_assets_are_listed_with_their_sizes() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets");
        let assets = catalogue(&dir).expect("catalogue");
        let ring = assets
            .iter()
            .find(|a| a.name == "hanoi/ring_gray.urdf")
            .expect("the gray ring");
        assert!(
            ring.extent_m.iter().all(|e| *e > 0.001 && *e < 0.2),
            "{ring:?}"
        );
        assert!(
            assets.iter().all(|a| !a.name.starts_with("ur5/")),
            "the arm is in every scene"
        );
        assert!(
            assets.iter().any(|a| a.shapes.contains("mesh")),
            "Ravens' meshes"
        );
    }
}
