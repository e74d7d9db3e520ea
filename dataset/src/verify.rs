//! Checks a built dataset against its manifest: every file it lists exists, has
//! its size and its SHA-256, and every shard decodes as Parquet with the rows
//! the manifest counts. What `coordinator verify` runs, and what `submit`
//! checks before it calls a dataset complete. A listed path must name a file
//! of the folder itself: never outside it (`..`, absolute paths) and never
//! through a symbolic link.

use std::path::{Component, Path};

use parquet::file::reader::{FileReader, SerializedFileReader};

use crate::manifest::Manifest;
use crate::shard::sha256_hex;

/// How thoroughly to look.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Depth {
    /// Existence and sizes only (what `inspect` can afford on every call).
    Sizes,
    /// Every byte: checksums, and every shard's Parquet footer and row count.
    Checksums,
}

/// One thing wrong with a dataset.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Problem {
    /// The file, relative to the dataset folder.
    pub path: String,
    /// What is wrong with it.
    pub what: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path, self.what)
    }
}

/// Every problem of the files `manifest` lists in `dir`, in manifest order.
pub fn verify(dir: &Path, manifest: &Manifest, depth: Depth) -> Vec<Problem> {
    let mut problems = Vec::new();
    let rows: std::collections::BTreeMap<&str, u64> = manifest
        .shards
        .iter()
        .map(|s| (s.path.as_str(), s.rows))
        .collect();
    for (path, sha256, bytes) in manifest.listed() {
        let problem = |what: String| Problem {
            path: path.to_string(),
            what,
        };
        if let Err(what) = inside(dir, path) {
            problems.push(problem(what));
            continue;
        }
        let full = dir.join(path);
        let meta = match std::fs::metadata(&full) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                problems.push(problem("missing".into()));
                continue;
            }
            Err(e) => {
                problems.push(problem(format!("cannot read: {e}")));
                continue;
            }
        };
        if let Some(expected) = bytes
            && meta.len() != expected
        {
            problems.push(problem(format!(
                "{} bytes, the manifest says {expected} (truncated or replaced)",
                meta.len()
            )));
            continue;
        }
        if depth == Depth::Sizes {
            continue;
        }
        let content = match std::fs::read(&full) {
            Ok(c) => c,
            Err(e) => {
                problems.push(problem(format!("cannot read: {e}")));
                continue;
            }
        };
        if sha256_hex(&content) != sha256 {
            problems.push(problem(
                "its SHA-256 differs from the manifest's (the file was changed or damaged)".into(),
            ));
            continue;
        }
        if let Some(&want) = rows.get(path) {
            match SerializedFileReader::new(bytes::Bytes::from(content)) {
                Ok(reader) => {
                    let got = reader.metadata().file_metadata().num_rows();
                    if u64::try_from(got).ok() != Some(want) {
                        problems.push(problem(format!("{got} rows, the manifest says {want}")));
                    }
                }
                Err(e) => problems.push(problem(format!("not a readable Parquet file: {e}"))),
            }
        }
    }
    problems
}

/// Whether `path` names a file of `dir` itself: relative, plain components
/// only, and no symbolic link on the way (a manifest could otherwise vouch
/// for another folder's shard, or for `/etc/hostname`).
fn inside(dir: &Path, path: &str) -> Result<(), String> {
    let relative = Path::new(path);
    let plain = !path.is_empty()
        && relative
            .components()
            .all(|c| matches!(c, Component::Normal(_)));
    if !plain {
        return Err(
            "names a file outside the dataset folder; a manifest lists paths inside it".into(),
        );
    }
    let mut at = dir.to_path_buf();
    for c in relative.components() {
        at.push(c);
        match std::fs::symlink_metadata(&at) {
            Ok(m) if m.file_type().is_symlink() => {
                return Err(format!(
                    "{} is a symbolic link; a dataset holds its own files (copy or hard-link them)",
                    at.strip_prefix(dir).unwrap_or(&at).display()
                ));
            }
            // Missing: said below, with the file's own name.
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::{Artifact, Counts};

    fn manifest(files: &[(&str, &[u8])]) -> Manifest {
        Manifest {
            manifest_version: 1,
            task: "t".into(),
            mode: "smsl".into(),
            job_file: "job.toml".into(),
            job_hash: String::new(),
            smsl: "smsl.json".into(),
            cameras: false,
            counts: Counts::default(),
            demos_per_operation: Default::default(),
            shards: Vec::new(),
            state_configs: Vec::new(),
            lerobot: Vec::new(),
            plan_files: files
                .iter()
                .map(|(path, bytes)| Artifact {
                    path: path.to_string(),
                    sha256: sha256_hex(bytes),
                })
                .collect(),
            failures: Vec::new(),
        }
    }

    /// A manifest vouching for files outside its folder, or reached through a
    /// link, is refused even when their bytes match (found by a tester:
    /// `../other/...` and `/etc/hostname` passed, and symlinked shards too).
    #[test]
    fn only_the_folders_own_files_pass() {
        let root = tempfile::tempdir().expect("temp dir");
        let (dir, other) = (root.path().join("ds"), root.path().join("other"));
        std::fs::create_dir_all(dir.join("meta")).expect("dir");
        std::fs::create_dir_all(&other).expect("dir");
        let bytes = b"a shard".as_slice();
        std::fs::write(dir.join("meta/own.json"), bytes).expect("write");
        std::fs::write(other.join("theirs.json"), bytes).expect("write");
        std::os::unix::fs::symlink(other.join("theirs.json"), dir.join("linked.json"))
            .expect("link");
        std::os::unix::fs::symlink(&other, dir.join("linked-dir")).expect("link");
        let absolute = other.join("theirs.json").display().to_string();
        let cases: [(&str, Option<&str>); 5] = [
            ("meta/own.json", None),
            ("../other/theirs.json", Some("outside the dataset folder")),
            (absolute.as_str(), Some("outside the dataset folder")),
            ("linked.json", Some("linked.json is a symbolic link")),
            (
                "linked-dir/theirs.json",
                Some("linked-dir is a symbolic link"),
            ),
        ];
        for (path, refused) in cases {
            let problems = verify(&dir, &manifest(&[(path, bytes)]), Depth::Checksums);
            match refused {
                None => assert!(problems.is_empty(), "{path}: {problems:?}"),
                Some(why) => {
                    assert_eq!(problems.len(), 1, "{path}: {problems:?}");
                    assert!(problems[0].what.contains(why), "{path}: {}", problems[0]);
                }
            }
        }
    }
}
