//! The dataset folder: claimed by one build at a time and by one job file only.
//!
//! Order matters. The lock (`.leap/lock`, released with the process, even on
//! SIGKILL) is taken before anything is read or written, so two builds racing
//! for one new folder cannot both claim it. Under the lock, `.leap/identity.json`
//! says whose folder it is; it is written before `job.toml`, so a folder with a
//! job file always has an owner. Clean-up of a killed build's temporaries
//! happens under the lock too, never follows a link, and removes only files
//! named as ours (`leap_dataset::atomic::is_temporary`).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use leap_common::identity::Identity;
use leap_common::job_file::JobFile;
use serde::{Deserialize, Serialize};

/// Who owns a dataset folder (`.leap/identity.json`).
#[derive(Debug, Serialize, Deserialize)]
struct Owner {
    /// [`Identity::build`].
    build: String,
    /// [`Identity::model`].
    model: String,
    /// Asset -> SHA-256.
    assets: BTreeMap<String, String>,
}

/// A claimed folder: the lock lives as long as this value.
pub struct Claim {
    _lock: File,
}

/// Locks `out` and makes it this job's folder: new, or built from the same job.
pub fn claim(out: &Path, job: &JobFile, identity: &Identity) -> anyhow::Result<Claim> {
    match std::fs::metadata(out) {
        Ok(m) if !m.is_dir() => bail!(
            "--out {} is a file, not a folder; pass a folder (it is created if missing)",
            out.display()
        ),
        Ok(_) => {
            let marked = out.join(".leap").exists() || out.join("job.toml").exists();
            let empty = std::fs::read_dir(out)
                .with_context(|| format!("cannot list {}", out.display()))?
                .next()
                .is_none();
            if !marked && !empty {
                bail!(
                    "{} exists and is not a leap dataset; pass another --out",
                    out.display()
                );
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", out.display())),
    }
    let lock = lock(out)?;
    let owner_path = out.join(".leap/identity.json");
    let job_copy = out.join("job.toml");
    match std::fs::read(&owner_path) {
        Ok(bytes) => {
            let owner: Owner = serde_json::from_slice(&bytes).with_context(|| {
                format!(
                    "{} is corrupt; this folder's owner is unknown: pass another --out or remove the folder",
                    owner_path.display()
                )
            })?;
            if owner.build != identity.build {
                if owner.model == identity.model {
                    let changed: Vec<&str> = identity
                        .assets
                        .iter()
                        .filter(|(k, v)| owner.assets.get(*k) != Some(*v))
                        .map(|(k, _)| k.as_str())
                        .chain(
                            owner
                                .assets
                                .keys()
                                .filter(|k| !identity.assets.contains_key(*k))
                                .map(String::as_str),
                        )
                        .collect();
                    bail!(
                        "{} was built from other assets ({} changed since); its shards would mix old and new geometry: pass another --out or remove it",
                        out.display(),
                        changed.join(", ")
                    );
                }
                bail!(
                    "{} holds a dataset of another job file (or other --set values); pass another --out or remove it",
                    out.display()
                );
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if job_copy.exists() {
                bail!(
                    "{} holds a job.toml but no owner record (.leap/identity.json): it was not built by this leap; pass another --out",
                    out.display()
                );
            }
            let owner = Owner {
                build: identity.build.clone(),
                model: identity.model.clone(),
                assets: identity.assets.clone(),
            };
            write(&owner_path, &serde_json::to_vec_pretty(&owner)?)?;
        }
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", owner_path.display())),
    }
    // The copy records the job the dataset was built from; an edit that changes
    // no output (a comment) leaves it alone, a missing or damaged one is rewritten.
    let intact = std::fs::read_to_string(&job_copy)
        .ok()
        .and_then(|text| JobFile::parse(&job.path, &text, &[]).ok())
        .and_then(|copy| leap_scene::assets::identity(&copy).ok())
        .is_some_and(|i| i.build == identity.build);
    if !intact {
        write(&job_copy, job.text.as_bytes())?;
    }
    Ok(Claim { _lock: lock })
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    leap_dataset::atomic::write(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Takes the folder's build lock (`.leap/lock`), released when the file closes.
fn lock(out: &Path) -> anyhow::Result<File> {
    let dir = out.join(".leap");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    lock_file(&dir.join("lock"), || {
        format!(
            "another `coordinator submit` is building {}; wait for it or use another --out",
            out.display()
        )
    })
}

/// Takes an exclusive lock on `path` (created if missing), held until the file
/// closes, even on SIGKILL; `busy` says who else holds it.
pub fn lock_file(path: &Path, busy: impl FnOnce() -> String) -> anyhow::Result<File> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .with_context(|| {
            format!(
                "cannot open {} (its folder must be one this user can write)",
                path.display()
            )
        })?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => bail!("{}", busy()),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
}

/// Removes the temporary files a killed build left in `out` (the caller holds
/// its lock). Symbolic links are neither followed nor removed, so a link to
/// elsewhere, or to the folder itself, is left alone.
pub fn remove_stale_temporaries(out: &Path, _claim: &Claim) -> anyhow::Result<Vec<PathBuf>> {
    remove_temporaries(out)
}

/// [`remove_stale_temporaries`] for a folder whose owner is known otherwise:
/// a service's version folders, which only the service holding the lock on
/// its `--state` writes.
pub fn remove_temporaries(out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut removed = Vec::new();
    let mut dirs = vec![out.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        let entries =
            std::fs::read_dir(&dir).with_context(|| format!("cannot list {}", dir.display()))?;
        for entry in entries {
            let entry = entry.with_context(|| format!("cannot list {}", dir.display()))?;
            // DirEntry::file_type does not follow links.
            let kind = entry
                .file_type()
                .with_context(|| format!("cannot read {}", entry.path().display()))?;
            let path = entry.path();
            if kind.is_dir() {
                dirs.push(path);
            } else if kind.is_file()
                && leap_dataset::atomic::is_temporary(&entry.file_name().to_string_lossy())
            {
                tracing::warn!("removing {} left by an interrupted build", path.display());
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
                removed.push(path);
            }
        }
    }
    Ok(removed)
}
