//! The last checkpoint of each running train job, kept in the dataset folder
//! (`.leap/checkpoints/<job>/`, never listed in the manifest) so that the job
//! resumes from it on whichever worker runs it next, not only on the machine
//! that wrote it.
//!
//! A checkpoint is replaced whole: the new files go to `<job>.new/` (in
//! [`CHECKPOINT_FILES`] order, `state.json` last), then the old folder is
//! removed and the new one renamed into place. A crash in between leaves
//! either the old folder or a `.new` one whose `state.json` says it is whole.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use leap_common::jobs::{CHECKPOINT_FILES, JobId, checkpoint_dir};
use leap_dataset::shard::sha256_hex;
use leap_protocol::messages::Asset;

/// Files of a stored checkpoint: (path in the dataset folder, SHA-256), in
/// [`CHECKPOINT_FILES`] order.
pub type Stored = Vec<(String, String)>;

/// Stores `files` (each named as one of [`CHECKPOINT_FILES`], all of them) as
/// `job`'s checkpoint in `dir`; what is stored, and the step its
/// `state.json` names.
pub fn store(dir: &Path, job: &JobId, files: &[Asset]) -> anyhow::Result<(Stored, u64)> {
    let step = check(files)?;
    let (now, new) = folders(dir, job);
    if new.exists() {
        std::fs::remove_dir_all(&new)
            .with_context(|| format!("cannot remove {}", new.display()))?;
    }
    std::fs::create_dir_all(&new).with_context(|| format!("cannot create {}", new.display()))?;
    for name in CHECKPOINT_FILES {
        let Some(file) = files.iter().find(|f| f.path == name) else {
            bail!("no {name}");
        };
        leap_dataset::atomic::write(&new.join(name), &file.bytes)
            .with_context(|| format!("cannot write {}", new.join(name).display()))?;
    }
    if now.exists() {
        std::fs::remove_dir_all(&now)
            .with_context(|| format!("cannot remove {}", now.display()))?;
    }
    std::fs::rename(&new, &now).with_context(|| format!("cannot rename {}", new.display()))?;
    Ok((listing(job, files), step))
}

/// `job`'s stored checkpoint in `dir`, if a whole one is there.
pub fn stored(dir: &Path, job: &JobId) -> Option<Stored> {
    let (now, new) = folders(dir, job);
    // A store that stopped after removing the old folder: the new one is whole
    // if its state.json (written last) is there.
    if !now.exists() && new.join(CHECKPOINT_FILES[2]).exists() {
        std::fs::rename(&new, &now).ok()?;
    }
    let files: Vec<Asset> = CHECKPOINT_FILES
        .iter()
        .map(|name| {
            std::fs::read(now.join(name)).ok().map(|bytes| Asset {
                path: name.to_string(),
                bytes,
            })
        })
        .collect::<Option<_>>()?;
    check(&files).ok()?;
    Some(listing(job, &files))
}

/// Removes `job`'s checkpoint (its model is committed: nothing resumes it).
pub fn remove(dir: &Path, job: &JobId) {
    let (now, new) = folders(dir, job);
    for folder in [now, new] {
        if folder.exists()
            && let Err(e) = std::fs::remove_dir_all(&folder)
        {
            tracing::warn!("cannot remove the checkpoint {}: {e}", folder.display());
        }
    }
}

/// The checkpoint's step if `files` are the trainer's, each once.
fn check(files: &[Asset]) -> anyhow::Result<u64> {
    let mut names: Vec<&str> = files.iter().map(|f| f.path.as_str()).collect();
    names.sort_unstable();
    let mut want = CHECKPOINT_FILES.to_vec();
    want.sort_unstable();
    if names != want {
        bail!("a checkpoint is {want:?}, not {names:?}");
    }
    let state = files
        .iter()
        .find(|f| f.path == CHECKPOINT_FILES[2])
        .map(|f| f.bytes.as_slice())
        .unwrap_or_default();
    let state: serde_json::Value =
        serde_json::from_slice(state).context("its state.json is not JSON")?;
    state["step"]
        .as_u64()
        .context("its state.json names no step")
}

fn listing(job: &JobId, files: &[Asset]) -> Stored {
    CHECKPOINT_FILES
        .iter()
        .filter_map(|name| files.iter().find(|f| f.path == *name))
        .map(|f| {
            (
                format!("{}/{}", checkpoint_dir(job), f.path),
                sha256_hex(&f.bytes),
            )
        })
        .collect()
}

fn folders(dir: &Path, job: &JobId) -> (PathBuf, PathBuf) {
    let now = dir.join(checkpoint_dir(job));
    let mut new = now.clone().into_os_string();
    new.push(".new");
    (now, new.into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(step: u64) -> Vec<Asset> {
        CHECKPOINT_FILES
            .iter()
            .map(|name| Asset {
                path: name.to_string(),
                bytes: if *name == "state.json" {
                    format!("{{\"step\": {step}}}").into_bytes()
                } else {
                    format!("{name} at {step}").into_bytes()
                },
            })
            .collect()
    }

    #[test]
    fn a_checkpoint_is_replaced_whole_and_read_back() {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = JobId("train-1".into());
        assert_eq!(stored(dir.path(), &job), None);
        let (first, step) = store(dir.path(), &job, &files(10)).expect("stored");
        assert_eq!(step, 10);
        assert_eq!(first[0].0, ".leap/checkpoints/train-1/config.json");
        assert_eq!(stored(dir.path(), &job), Some(first.clone()));
        let (second, step) = store(dir.path(), &job, &files(20)).expect("stored");
        assert_eq!(step, 20);
        assert_ne!(first, second);
        assert_eq!(stored(dir.path(), &job), Some(second.clone()));
        let state = std::fs::read(dir.path().join(&second[2].0)).expect("state");
        assert_eq!(sha256_hex(&state), second[2].1);
        remove(dir.path(), &job);
        assert_eq!(stored(dir.path(), &job), None);
    }

    #[test]
    fn a_store_stopped_between_its_folders_keeps_the_whole_one() {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = JobId("train-1".into());
        let (listing, _) = store(dir.path(), &job, &files(10)).expect("stored");
        let (now, new) = folders(dir.path(), &job);
        // Stopped after the old folder went, before the rename.
        std::fs::rename(&now, &new).expect("as a stopped store leaves it");
        assert_eq!(stored(dir.path(), &job), Some(listing));
        // Stopped while the new one was written: the old one stands.
        std::fs::create_dir_all(&new).expect("partial");
        std::fs::write(new.join("config.json"), b"half").expect("partial");
        assert!(stored(dir.path(), &job).is_some());
    }

    #[test]
    fn only_the_trainers_files_are_a_checkpoint() {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = JobId("train-1".into());
        let mut extra = files(1);
        extra.push(Asset {
            path: "../../escape".into(),
            bytes: vec![],
        });
        assert!(store(dir.path(), &job, &extra).is_err());
        let mut missing = files(1);
        missing.pop();
        assert!(store(dir.path(), &job, &missing).is_err());
        let mut no_step = files(1);
        no_step[2].bytes = b"{}".to_vec();
        let err = store(dir.path(), &job, &no_step).unwrap_err();
        assert!(err.to_string().contains("no step"), "{err}");
        assert!(!dir.path().join(".leap").exists(), "nothing written");
    }
}
