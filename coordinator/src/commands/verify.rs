//! `coordinator verify`: every file the manifest lists, byte for byte.

use anyhow::bail;
use leap_dataset::manifest::Manifest;
use leap_dataset::verify::{Depth, verify};
use serde_json::json;

use crate::cli::VerifyArgs;

/// Prints what is wrong (or that nothing is) and fails if anything is.
pub fn run(args: &VerifyArgs) -> anyhow::Result<()> {
    let Some(m) = Manifest::read(&args.dir)? else {
        bail!(
            "{} has no manifest.json: it is not a finished leap dataset (run coordinator submit)",
            args.dir.display()
        );
    };
    let problems = verify(&args.dir, &m, Depth::Checksums);
    let files = m.listed().len();
    if args.json {
        leap_common::say!(
            "{}",
            json!({
                "ok": problems.is_empty(),
                "files": files,
                "problems": problems
                    .iter()
                    .map(|p| json!({"path": p.path, "what": p.what}))
                    .collect::<Vec<_>>(),
            })
        )?;
    } else if problems.is_empty() {
        leap_common::say!(
            "{}: all {files} files match the manifest ({} shards, {} demos)",
            args.dir.display(),
            m.counts.shards,
            m.counts.demos
        )?;
    } else {
        for p in &problems {
            leap_common::say!("{p}")?;
        }
    }
    if !problems.is_empty() {
        bail!(
            "{}: {} of {files} files do not match the manifest; `coordinator submit` with the dataset's job file and --out {} re-runs what they came from",
            args.dir.display(),
            problems.len(),
            args.dir.display()
        );
    }
    Ok(())
}
