//! What a build's output depends on, as hashes: the job file's model (not its
//! text, so comments and layout do not count), minus the settings that only
//! guard resources, plus the bytes of every asset the scene names. Job ids and
//! the dataset folder's claim are derived from these, so an edited URDF can
//! never be mixed into a dataset built from the old one.

use std::collections::BTreeMap;
use std::path::PathBuf;

use sha2::{Digest, Sha256};

use crate::job_file::{ARM_ASSET, JobError, JobFile};

/// The identity of a job file's output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    /// Everything that determines the dataset: names the build and its folder.
    pub build: String,
    /// The job file's model alone (what `build` hashes besides the assets).
    pub model: String,
    /// What determines a job's output besides the job's own fields (seed,
    /// transitions, shard): the basis of every job id. It leaves out the seed
    /// range and the shard size, which each job's fields carry, and the
    /// operations' goal templates, which a demo job's id hashes only for the
    /// transitions it records (`leap_common::jobs::Job::new`'s `content`); it
    /// adds [`OUTPUT_VERSION`], so a simulator that writes other bytes never
    /// reuses an older version's shards.
    pub jobs: String,
    /// Asset files (relative to the assets folder) -> SHA-256 of their bytes.
    pub assets: BTreeMap<String, String>,
}

/// Keys that guard resources or tell where files are; they never change an output byte.
const NOT_OUTPUT: [&[&str]; 8] = [
    &["schedule"],
    // What a whole puzzle must reach: evaluation reads it, no demo does.
    &["goal"],
    // Training reads the dataset; it never changes it.
    &["train"],
    &["plan", "max_candidates"],
    &["plan", "max_states"],
    &["plan", "max_transitions"],
    &["dataset", "max_failed_fraction"],
    &["scene", "assets"],
];

/// The version of what jobs write (simulator, renderer, shard format): part of
/// every job id. Bump it with any change that alters an output byte, so that
/// incremental builds do not reuse shards the new code would write differently.
pub const OUTPUT_VERSION: &str = concat!("leap-output-2/", env!("CARGO_PKG_VERSION"));

/// Keys a job's own fields already carry.
const PER_JOB: [&[&str]; 3] = [
    &["dataset", "demos_per_transition"],
    &["dataset", "transitions_per_shard"],
    &["dataset", "seed"],
];

impl Identity {
    /// Hashes the model and the given asset bytes (every file loading the
    /// scene reads: URDFs, their meshes and materials, as `leap_scene`'s
    /// `read_assets` gathers them), so what is hashed is what is sent to workers.
    pub fn of_assets(
        job: &JobFile,
        assets: &BTreeMap<String, Vec<u8>>,
    ) -> Result<Identity, JobError> {
        let mut model = serde_json::to_value(&job.spec)
            .map_err(|e| job.error_at(0, format!("cannot serialise the job: {e}")))?;
        for key in NOT_OUTPUT {
            remove(&mut model, key);
        }
        let assets: BTreeMap<String, String> = assets
            .iter()
            .map(|(k, v)| (k.clone(), hex(&Sha256::digest(v))))
            .collect();
        let mut listing = String::new();
        for (path, sha) in &assets {
            listing.push_str(&format!("{path} {sha}\n"));
        }
        let build = digest(&["leap-build-v1", &model.to_string(), &listing]);
        let model_only = digest(&["leap-model-v1", &model.to_string()]);
        for key in PER_JOB {
            remove(&mut model, key);
        }
        // Goals reach a shard only through the transitions it records, which
        // the demo job's id hashes itself; the description reaches none.
        if let Some(ops) = model.get_mut("operations").and_then(|o| o.as_array_mut()) {
            for op in ops {
                if let Some(op) = op.as_object_mut() {
                    op.remove("goal");
                }
            }
        }
        remove(&mut model, &["task", "description"]);
        let jobs = digest(&["leap-jobs-v2", OUTPUT_VERSION, &model.to_string(), &listing]);
        Ok(Identity {
            build,
            model: model_only,
            jobs,
            assets,
        })
    }
}

/// The URDFs a job's scene names: fixed objects, entities and the arm (the
/// files they name in turn are found by loading them).
pub fn asset_files(job: &JobFile) -> Vec<(String, PathBuf)> {
    let Some(scene) = &job.spec.scene else {
        return Vec::new();
    };
    let base = job
        .path
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .join(&scene.assets);
    // Library objects are made from the job file, which the identity holds.
    let mut names: Vec<String> = scene.fixed.iter().map(|f| f.asset.clone()).collect();
    names.extend(scene.entities.values().map(|e| e.asset.clone()));
    names.retain(|n| !n.is_empty());
    names.push(ARM_ASSET.to_string());
    names.sort();
    names.dedup();
    names
        .into_iter()
        .map(|n| {
            let path = base.join(&n);
            (n, path)
        })
        .collect()
}

/// The job-file key that names asset `name`, for messages.
pub fn asset_key(job: &JobFile, name: &str) -> String {
    let Some(scene) = &job.spec.scene else {
        return "scene".into();
    };
    if let Some(i) = scene.fixed.iter().position(|f| f.asset == name) {
        return format!("scene.fixed.{i}.asset");
    }
    if let Some((e, _)) = scene.entities.iter().find(|(_, a)| a.asset == name) {
        return format!("scene.entities.{e}.asset");
    }
    "scene.assets".into()
}

fn remove(value: &mut serde_json::Value, key: &[&str]) {
    let Some((last, parents)) = key.split_last() else {
        return;
    };
    let mut at = value;
    for p in parents {
        match at.get_mut(*p) {
            Some(v) => at = v,
            None => return,
        }
    }
    if let Some(map) = at.as_object_mut() {
        map.remove(*last);
    }
}

fn digest(parts: &[&str]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update(p.as_bytes());
        h.update(b"\n");
    }
    hex(&h.finalize())
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn river(overrides: &[&str], text: Option<&str>) -> Identity {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let text = text.map_or_else(
            || std::fs::read_to_string(&path).expect("river"),
            str::to_string,
        );
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        let job = JobFile::parse(&path, &text, &overrides).expect("parses");
        // River's URDFs are primitives: they are all its assets.
        let assets = asset_files(&job)
            .into_iter()
            .map(|(name, path)| (name, std::fs::read(path).expect("asset")))
            .collect();
        Identity::of_assets(&job, &assets).expect("identity")
    }

    /// The first `goal = "..."` line of a job file, and a reworded one.
    fn first_goal_retold(text: &str) -> (String, String) {
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with("goal"))
            .expect("a goal template");
        (line.to_string(), line.replacen('"', "\"please, ", 1))
    }

    #[test]
    fn comments_and_guards_do_not_count_but_outputs_do() {
        let base = river(&[], None);
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let text = std::fs::read_to_string(path).expect("river");
        let commented = format!("# a comment\n{}", text.replace("\n[", "\n\n# more\n["));
        assert_eq!(river(&[], Some(&commented)), base);
        assert_eq!(river(&["plan.max_candidates=1000"], None), base);
        let seeds = river(&["dataset.demos_per_transition=3"], None);
        assert_ne!(seeds.build, base.build);
        assert_eq!(seeds.jobs, base.jobs, "job ids carry their own seed");
        let cameras = river(&["dataset.cameras=true"], None);
        assert_ne!(cameras.jobs, base.jobs);
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        let text = std::fs::read_to_string(path).expect("river");
        let (goal, retold) = first_goal_retold(&text);
        let regoaled = river(&[], Some(&text.replacen(&goal, &retold, 1)));
        assert_ne!(regoaled.build, base.build, "the dataset changes");
        assert_eq!(regoaled.jobs, base.jobs, "demo ids hash their own goals");
        assert!(base.assets.contains_key(ARM_ASSET));
        assert!(base.assets.keys().any(|a| a.starts_with("river/")));
    }
}
