//! Checks a built dataset against its manifest: every file it lists exists, has
//! its size and its SHA-256, and every shard decodes as Parquet with the rows
//! the manifest counts. What `coordinator verify` runs, and what `submit`
//! checks before it calls a dataset complete.

use std::path::Path;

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
