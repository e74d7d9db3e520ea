//! Writes a file so that readers see either nothing or all of it: the bytes go to a
//! temporary file beside the target, are synced, and are renamed over it. The
//! temporary's name (`.NAME.leap-tmp-PID`, see [`is_temporary`]) marks it as
//! ours, so a later build may remove what a killed one left, and nothing else.

use std::io::Write;
use std::path::Path;

const TMP_MARK: &str = ".leap-tmp-";

/// Whether a file name is one of [`write`]'s temporaries: `.NAME.leap-tmp-PID`.
pub fn is_temporary(file_name: &str) -> bool {
    let Some(rest) = file_name.strip_prefix('.') else {
        return false;
    };
    match rest.rsplit_once(TMP_MARK) {
        Some((name, pid)) => {
            !name.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
        }
        None => false,
    }
}

/// Writes `bytes` to `path` atomically (same-directory temporary file + rename),
/// creating parent folders.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}{TMP_MARK}{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// [`write`]s `bytes` to `path` unless it already holds exactly them (a
/// resumed build leaves its unchanged files, and their times, alone).
pub fn write_if_changed(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if std::fs::read(path).ok().as_deref() == Some(bytes) {
        return Ok(());
    }
    write(path, bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn only_our_temporaries_are_recognised() {
        assert!(super::is_temporary(".file-000.parquet.leap-tmp-4242"));
        for other in [
            ".x.tmp-1",
            "file.leap-tmp-1",
            ".x.leap-tmp-",
            ".x.leap-tmp-12a",
            "..leap-tmp-1",
        ] {
            assert!(!super::is_temporary(other), "{other}");
        }
    }

    #[test]
    fn writes_and_replaces_without_leftovers() {
        let dir = std::env::temp_dir().join(format!("leap-atomic-{}", std::process::id()));
        let path = dir.join("a.json");
        super::write(&path, b"one").expect("writes");
        super::write(&path, b"two").expect("replaces");
        assert_eq!(std::fs::read(&path).expect("reads"), b"two");
        assert_eq!(
            std::fs::read_dir(&dir).expect("lists").count(),
            1,
            "no temporary file left"
        );
        std::fs::remove_dir_all(&dir).expect("cleans up");
    }
}
