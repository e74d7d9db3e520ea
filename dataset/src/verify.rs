//! Checks a built dataset against its manifest: every file it lists exists, has
//! its size and its SHA-256, and every shard decodes as Parquet with the rows
//! the manifest counts. What `coordinator verify` runs, and what `submit`
//! checks before it calls a dataset complete. A listed path must name a file
//! of the folder itself: never outside it (`..`, absolute paths) and never
//! through a symbolic link. Given what the job file says each shard holds
//! ([`ShardContent`]), every shard's rows must be those demos too: a shard
//! another build wrote under the same name is caught even when the manifest
//! vouches for its bytes.

use std::path::{Component, Path};

use arrow_array::{Array, Int64Array, RecordBatch, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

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

/// What the job file says one shard holds: the demos of one job, in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShardContent {
    /// The shard, relative to the dataset folder.
    pub path: String,
    /// The scene seed of every demo in it.
    pub seed: i64,
    /// Its demos, in row order.
    pub demos: Vec<ExpectedDemo>,
}

/// One demo a shard must hold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExpectedDemo {
    /// Global episode index.
    pub episode_index: i64,
    /// Transition id (-1 in random-placement mode).
    pub transition: i64,
    /// The language goal recorded with it.
    pub goal: String,
}

/// Every problem of the files `manifest` lists in `dir`, in manifest order.
pub fn verify(dir: &Path, manifest: &Manifest, depth: Depth) -> Vec<Problem> {
    verify_with(dir, manifest, depth, None)
}

/// [`verify`], and with [`Depth::Checksums`] and `expected` (every shard the
/// job file makes), each shard's rows against the demos its job records, and
/// the manifest's shards against the job's.
pub fn verify_with(
    dir: &Path,
    manifest: &Manifest,
    depth: Depth,
    expected: Option<&[ShardContent]>,
) -> Vec<Problem> {
    let mut problems = Vec::new();
    let rows: std::collections::BTreeMap<&str, u64> = manifest
        .shards
        .iter()
        .map(|s| (s.path.as_str(), s.rows))
        .collect();
    let contents: std::collections::BTreeMap<&str, &ShardContent> = expected
        .unwrap_or_default()
        .iter()
        .map(|c| (c.path.as_str(), c))
        .collect();
    if let Some(expected) = expected {
        problems.extend(shard_lists(manifest, expected));
    }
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
        if let Some(&want) = rows.get(path)
            && let Err(what) = shard_rows(content, want, contents.get(path).copied())
        {
            problems.push(problem(what));
        }
    }
    problems
}

/// The manifest's shards against the job's: none missing, none extra.
fn shard_lists(manifest: &Manifest, expected: &[ShardContent]) -> Vec<Problem> {
    let listed: std::collections::BTreeSet<&str> =
        manifest.shards.iter().map(|s| s.path.as_str()).collect();
    let made: std::collections::BTreeSet<&str> = expected.iter().map(|c| c.path.as_str()).collect();
    let missing = made.difference(&listed).map(|path| Problem {
        path: path.to_string(),
        what: "the job file makes this shard but the manifest does not list it".into(),
    });
    let extra = listed.difference(&made).map(|path| Problem {
        path: path.to_string(),
        what: "listed by the manifest, but the dataset's job file makes no such shard".into(),
    });
    missing.chain(extra).collect()
}

/// A shard's row count against the manifest's, and its demos against the job's.
fn shard_rows(content: Vec<u8>, want: u64, job: Option<&ShardContent>) -> Result<(), String> {
    let builder = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::from(content))
        .map_err(|e| format!("not a readable Parquet file: {e}"))?;
    let got = builder.metadata().file_metadata().num_rows();
    if u64::try_from(got).ok() != Some(want) {
        return Err(format!("{got} rows, the manifest says {want}"));
    }
    let Some(job) = job else { return Ok(()) };
    if job.demos.len() as u64 != want {
        return Err(format!(
            "{want} demos, but its job records {} (the shard was written by another build)",
            job.demos.len()
        ));
    }
    let mask =
        crate::shard::only_columns(&builder, &["seed", "episode_index", "transition", "goal"]);
    let reader = builder
        .with_projection(mask)
        .build()
        .map_err(|e| format!("not a readable Parquet file: {e}"))?;
    let mut row = 0usize;
    for batch in reader {
        let batch = batch.map_err(|e| format!("cannot decode: {e}"))?;
        let seed = int_column(&batch, "seed")?;
        let episode = int_column(&batch, "episode_index")?;
        let transition = int_column(&batch, "transition")?;
        let goal = batch
            .column_by_name("goal")
            .and_then(|c| c.as_any().downcast_ref::<StringArray>())
            .ok_or("has no string column goal (not a leap shard)")?;
        for i in 0..batch.num_rows() {
            let demo = job
                .demos
                .get(row)
                .ok_or("holds more rows than its footer counts")?;
            let differs = if seed.value(i) != job.seed {
                Some(format!(
                    "seed {}, its job's seed is {}",
                    seed.value(i),
                    job.seed
                ))
            } else if episode.value(i) != demo.episode_index {
                Some(format!(
                    "episode {}, its job's is {}",
                    episode.value(i),
                    demo.episode_index
                ))
            } else if transition.value(i) != demo.transition {
                Some(format!(
                    "transition {}, its job's is {}",
                    transition.value(i),
                    demo.transition
                ))
            } else if goal.value(i) != demo.goal {
                Some(format!(
                    "goal {:?}, its job's is {:?}",
                    goal.value(i),
                    demo.goal
                ))
            } else {
                None
            };
            if let Some(what) = differs {
                return Err(format!(
                    "row {row} holds {what}: the shard does not match the dataset's job file (another build wrote it)"
                ));
            }
            row += 1;
        }
    }
    Ok(())
}

/// A non-null int64 column of a shard's batch.
fn int_column<'a>(batch: &'a RecordBatch, name: &str) -> Result<&'a Int64Array, String> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<Int64Array>())
        .filter(|c| c.null_count() == 0)
        .ok_or_else(|| format!("has no int64 column {name} (not a leap shard)"))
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
            record: None,
            counts: Counts::default(),
            demos_per_operation: Default::default(),
            shards: Vec::new(),
            videos: Vec::new(),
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
