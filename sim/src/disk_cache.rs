//! What a process works out once and every later process reads: convex
//! decompositions (`collider`), the simplified meshes drawn
//! (`render::simplify`) and the settling check's answers (`settling`). One
//! file per entry, named by a hash of its inputs: its key, the SHA-256 of the
//! rest, then the entry as JSON. An entry is trusted only where its folder is
//! writable by its owner alone and the key and hash match; the mesh kinds
//! check what they read against the mesh too, so a damaged or planted file
//! costs them time, never a result. Entries are written
//! whole and renamed, so a reader never sees half of one.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

/// `$LEAP_CACHE_DIR`, else `$XDG_CACHE_HOME/leap`, else `~/.cache/leap`,
/// with the kind's folder; `None` where none can be named.
pub fn folder(kind: &str) -> Option<PathBuf> {
    let base = std::env::var_os("LEAP_CACHE_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("leap")))
        .or_else(|| std::env::var_os("HOME").map(|d| PathBuf::from(d).join(".cache/leap")))?;
    Some(base.join(kind))
}

/// The JSON of the entry at `file` under `key`, at most `max_bytes` read;
/// `None` where it is missing or not to be trusted.
pub fn read(file: &Path, key: &str, max_bytes: u64) -> Option<String> {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::fs::metadata(file.parent()?).ok()?;
    if dir.permissions().mode() & 0o022 != 0 {
        return None;
    }
    let bytes = leap_scene::assets::source::read_capped(file, max_bytes).ok()?;
    let text = String::from_utf8(bytes).ok()?;
    let (first, rest) = text.split_once('\n')?;
    let (hash, json) = rest.split_once('\n')?;
    (first == key && hash == content_hash(json)).then(|| json.to_string())
}

/// Stores `json` at `file` under `key`, its folder made the owner's alone.
pub fn write(file: &Path, key: &str, json: &str) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::DirBuilderExt;
    let dir = file.parent().unwrap_or(Path::new("."));
    // The owner's alone: `read` trusts no other folder.
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)?;
    let text = format!("{key}\n{}\n{json}", content_hash(json));
    // Written whole, then renamed: a reader never sees half a file. A fresh
    // name, never a link someone left in its place.
    let name = file
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let mut out = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)?;
    out.write_all(text.as_bytes())?;
    drop(out);
    std::fs::rename(&tmp, file)
}

fn content_hash(json: &str) -> String {
    leap_common::identity::hex(&Sha256::digest(json.as_bytes()))
}
