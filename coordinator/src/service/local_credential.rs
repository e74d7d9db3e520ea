//! Who may change a service that listens on loopback without TLS: the user
//! who started it. Every local user can reach a loopback port, and a login
//! name in a key proves nothing (`USER=root coordinator cancel ...`), so the
//! service writes a random credential where only its user can read it, one
//! file per port; that user's clients present it with every change, and a
//! change without it is refused. Reading (status, logs) stays open, as the
//! README says. Several users of one service need `--tls` and a roster.

use std::path::{Path, PathBuf};

use anyhow::Context;

/// A credential a service wrote, removed again when the service stops.
pub struct LocalCredential {
    token: String,
    files: Vec<PathBuf>,
}

/// Where the credential for a loopback service on `port` is kept:
/// `$XDG_RUNTIME_DIR/leap`, else `~/.cache/leap/run`.
pub fn path_for(port: u16) -> Option<PathBuf> {
    let dir = std::env::var_os("XDG_RUNTIME_DIR")
        .filter(|d| !d.is_empty())
        .map(|d| PathBuf::from(d).join("leap"))
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/leap/run")))?;
    Some(dir.join(format!("service-{port}.credential")))
}

impl LocalCredential {
    /// A fresh credential, written (0600, in a 0700 folder) for each port.
    pub fn create(ports: &[u16]) -> anyhow::Result<LocalCredential> {
        let files = ports
            .iter()
            .map(|&port| {
                path_for(port).context(
                    "neither XDG_RUNTIME_DIR nor HOME is set: no place for the service's local credential",
                )
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        LocalCredential::create_at(files)
    }

    fn create_at(files: Vec<PathBuf>) -> anyhow::Result<LocalCredential> {
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes)
            .map_err(|e| anyhow::anyhow!("cannot draw the service's credential: {e}"))?;
        let token = leap_common::identity::hex(&bytes);
        for path in &files {
            write_private(path, &token)?;
        }
        Ok(LocalCredential { token, files })
    }

    /// Whether `presented` is this credential.
    pub fn admits(&self, presented: Option<&[u8]>) -> bool {
        // Compared whole: a 256-bit secret read from a 0600 file.
        presented == Some(self.token.as_bytes())
    }

    /// Where the clients find it, for messages.
    pub fn shown(&self) -> String {
        self.files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl Drop for LocalCredential {
    fn drop(&mut self) {
        for f in &self.files {
            let _ = std::fs::remove_file(f);
        }
    }
}

/// What a client of this user presents to the loopback service on `port`.
pub fn presented(port: u16) -> Option<Vec<u8>> {
    std::fs::read(path_for(port)?).ok()
}

fn write_private(path: &Path, token: &str) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
    let dir = path.parent().context("a credential path has a folder")?;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .with_context(|| format!("cannot create {}", dir.display()))?;
    // A fresh file: never one someone left (or linked) in its place.
    let tmp = dir.join(format!(
        ".{}.{}",
        std::process::id(),
        path.file_name()
            .map_or_else(Default::default, |n| n.to_string_lossy())
    ));
    let _ = std::fs::remove_file(&tmp);
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&tmp)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    file.write_all(token.as_bytes())?;
    drop(file);
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_credential_is_the_users_alone_and_goes_with_the_service() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("leap/service-54321.credential");
        let credential = LocalCredential::create_at(vec![file.clone()]).expect("written");
        let mode = |p: &Path| std::fs::metadata(p).expect("meta").permissions().mode() & 0o777;
        assert_eq!(
            (mode(&file), mode(file.parent().expect("folder"))),
            (0o600, 0o700)
        );
        let token = std::fs::read(&file).expect("readable by its user");
        assert_eq!(token.len(), 64);
        assert!(credential.admits(Some(&token)));
        assert!(!credential.admits(None));
        assert!(!credential.admits(Some(b"guess")));
        let again = LocalCredential::create_at(vec![file.clone()]).expect("a restart");
        assert!(!again.admits(Some(&token)), "a new one each start");
        drop(again);
        assert!(!file.exists(), "removed with the service");
        assert!(path_for(7447).is_some_and(|p| p.ends_with("service-7447.credential")));
    }
}
