//! Where an asset's files come from, and how the names inside them resolve.
//!
//! Every file is named by its path inside the job's assets folder (`hanoi/disk0.obj`),
//! whether it is read from that folder or from the bytes a coordinator sent: a
//! URDF's relative mesh path resolves against the URDF's folder, a
//! `package://NAME/...` URI against the folder `[scene] packages` maps NAME to,
//! and no name may leave the assets folder (no `..` past its root, no absolute
//! path, no symbolic link out of it). What a build reads is therefore exactly
//! what it hashes and ships ([`Recorded`]).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use leap_common::identity::{Identity, asset_files, asset_key};
use leap_common::job_file::{JobError, JobFile};

use super::{Asset, AssetError, mesh};

/// Where a scene's asset files come from.
#[derive(Clone, Debug)]
pub enum AssetSource {
    /// A folder on disk: the job file's `scene.assets`, relative to the job file.
    Dir(PathBuf),
    /// Files by their name inside the assets folder, e.g. as a coordinator sent them.
    Memory(BTreeMap<String, Vec<u8>>),
}

/// What reads asset files by their name inside the assets folder.
pub trait Files {
    /// The bytes of `name` (already resolved, see [`resolve`]), refused
    /// without reading them where there are more than `max_bytes`.
    fn read(&self, name: &str, max_bytes: u64) -> std::io::Result<Vec<u8>>;
}

/// Bytes a URDF or an MTL file may have: the largest robot description
/// shipped (a UR5 with its materials) has under 20 kB.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;

/// Reads `path` if it is a regular file of at most `max_bytes`: a device
/// (`/dev/zero`), a FIFO or an oversized file is refused before a byte of it
/// is read, and what is read stops at the cap even if the file grows.
pub fn read_capped(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    // Before opening: opening a FIFO waits for a writer.
    regular_within(&std::fs::metadata(path)?, max_bytes)?;
    let file = std::fs::File::open(path)?;
    // Again on what was opened, should the name now lead elsewhere.
    let len = regular_within(&file.metadata()?, max_bytes)?;
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(max_bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(bytes.len() as u64, max_bytes));
    }
    Ok(bytes)
}

/// The length of a regular file within `max_bytes`, else why not.
fn regular_within(meta: &std::fs::Metadata, max_bytes: u64) -> std::io::Result<u64> {
    if !meta.is_file() {
        let what = if meta.is_dir() {
            "a folder"
        } else {
            "a device, FIFO or socket"
        };
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("it is {what}, not a regular file; leap reads asset files only"),
        ));
    }
    if meta.len() > max_bytes {
        return Err(too_large(meta.len(), max_bytes));
    }
    Ok(meta.len())
}

fn too_large(len: u64, max_bytes: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::FileTooLarge,
        format!(
            "it has {:.1} MB, more than the {:.1} MB such a file may have",
            len as f64 / 1e6,
            max_bytes as f64 / 1e6
        ),
    )
}

/// How a job file asks for its assets to be read.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// `package://NAME/...` -> folder inside the assets folder.
    pub packages: BTreeMap<String, String>,
    /// The most triangles one mesh file may have.
    pub max_triangles: u64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            packages: BTreeMap::new(),
            max_triangles: mesh::DEFAULT_MAX_TRIANGLES,
        }
    }
}

impl LoadOptions {
    /// The `[scene]` settings of a job file.
    pub fn of_job(job: &JobFile) -> LoadOptions {
        match &job.spec.scene {
            Some(scene) => LoadOptions {
                packages: scene.packages.clone(),
                max_triangles: scene
                    .max_mesh_triangles
                    .unwrap_or(mesh::DEFAULT_MAX_TRIANGLES),
            },
            None => LoadOptions::default(),
        }
    }
}

impl AssetSource {
    /// The assets folder a job file names.
    pub fn of_job(job: &JobFile) -> AssetSource {
        let base = job.path.parent().unwrap_or(Path::new("."));
        let folder = job
            .spec
            .scene
            .as_ref()
            .map_or("../assets", |s| s.assets.as_str());
        AssetSource::Dir(base.join(folder))
    }

    /// Loads asset `name` (a path inside the assets folder) with its meshes.
    pub fn load(&self, name: &str, options: &LoadOptions) -> Result<Asset, AssetError> {
        super::urdf::load_asset(self, name, options)
    }
}

impl Files for AssetSource {
    fn read(&self, name: &str, max_bytes: u64) -> std::io::Result<Vec<u8>> {
        match self {
            AssetSource::Dir(dir) => {
                let path = dir.join(name);
                // A symbolic link inside the folder must not lead out of it;
                // checked before anything is opened.
                let (root, file) = (dir.canonicalize()?, path.canonicalize()?);
                if !file.starts_with(&root) {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::PermissionDenied,
                        format!(
                            "it is a link to {}, outside the assets folder {}",
                            file.display(),
                            root.display()
                        ),
                    ));
                }
                read_capped(&file, max_bytes)
            }
            AssetSource::Memory(files) => {
                let bytes = files.get(name).ok_or_else(|| {
                    std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "not among the assets the coordinator sent",
                    )
                })?;
                if bytes.len() as u64 > max_bytes {
                    return Err(too_large(bytes.len() as u64, max_bytes));
                }
                Ok(bytes.clone())
            }
        }
    }
}

/// Reads through another source and keeps every file it read: what a build
/// hashes into its identity and sends to workers is what loading it took.
pub struct Recorded<'a> {
    source: &'a dyn Files,
    files: RefCell<BTreeMap<String, Vec<u8>>>,
}

impl<'a> Recorded<'a> {
    /// Records what is read from `source`.
    pub fn new(source: &'a dyn Files) -> Recorded<'a> {
        Recorded {
            source,
            files: RefCell::new(BTreeMap::new()),
        }
    }

    /// Every file read so far, by name.
    pub fn into_files(self) -> BTreeMap<String, Vec<u8>> {
        self.files.into_inner()
    }
}

impl Files for Recorded<'_> {
    fn read(&self, name: &str, max_bytes: u64) -> std::io::Result<Vec<u8>> {
        if let Some(bytes) = self.files.borrow().get(name) {
            return Ok(bytes.clone());
        }
        let bytes = self.source.read(name, max_bytes)?;
        self.files
            .borrow_mut()
            .insert(name.to_string(), bytes.clone());
        Ok(bytes)
    }
}

/// Every file loading the job's scene reads (its URDFs, their meshes and
/// materials), by name inside the assets folder: what the build's identity
/// hashes and what workers are sent. An unusable asset is refused here, at the
/// job file's line that names it.
pub fn read_assets(job: &JobFile) -> Result<BTreeMap<String, Vec<u8>>, JobError> {
    read_assets_in(job, &AssetSource::of_job(job))
}

/// [`read_assets`] from `source` (a service holds a submission's files in
/// memory): only what loading reads is kept, whatever else was sent.
pub fn read_assets_in(
    job: &JobFile,
    source: &AssetSource,
) -> Result<BTreeMap<String, Vec<u8>>, JobError> {
    let recorded = Recorded::new(source);
    let options = LoadOptions::of_job(job);
    for (name, _) in asset_files(job) {
        super::urdf::load_asset(&recorded, &name, &options)
            .map_err(|e| job.error_at_key(&asset_key(job, &name), e.to_string()))?;
    }
    Ok(recorded.into_files())
}

/// The identity of a job's output: its model and every asset file it reads.
pub fn identity(job: &JobFile) -> Result<Identity, JobError> {
    Identity::of_assets(job, &read_assets(job)?)
}

/// The name inside the assets folder of `reference`, as written in the file
/// `from` (itself a name inside the folder; `""` for the job file's own names).
pub fn resolve(
    from: &str,
    reference: &str,
    packages: &BTreeMap<String, String>,
) -> Result<String, String> {
    let reference = reference.trim();
    let joined = if let Some(rest) = reference.strip_prefix("package://") {
        let (package, inner) = rest.split_once('/').unwrap_or((rest, ""));
        let Some(folder) = packages.get(package) else {
            return Err(format!(
                "`{reference}` names package `{package}`, which the job file does not map; add `packages = {{ {package} = \"FOLDER\" }}` to [scene], FOLDER inside the assets folder"
            ));
        };
        format!("{folder}/{inner}")
    } else if reference.contains("://") {
        return Err(format!(
            "`{reference}` is a URI leap does not read; give a path relative to the URDF or a package:// URI"
        ));
    } else if reference.starts_with('/') || reference.starts_with('\\') {
        return Err(format!(
            "`{reference}` is an absolute path; give it relative to the URDF, inside the assets folder"
        ));
    } else {
        match from.rsplit_once('/') {
            Some((folder, _)) => format!("{folder}/{reference}"),
            None => reference.to_string(),
        }
    };
    normalize(&joined).ok_or_else(|| {
        format!("`{reference}` leads outside the assets folder; keep every asset file inside it")
    })
}

/// `a/./b/../c` -> `a/c`; `None` where `..` climbs past the root or nothing is named.
fn normalize(path: &str) -> Option<String> {
    let mut parts: Vec<&str> = Vec::new();
    for part in path.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => {
                parts.pop()?;
            }
            p => parts.push(p),
        }
    }
    (!parts.is_empty()).then(|| parts.join("/"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packages() -> BTreeMap<String, String> {
        BTreeMap::from([("ur_description".to_string(), "ur5".to_string())])
    }

    #[test]
    fn relative_paths_resolve_against_the_urdf_folder() {
        let p = packages();
        assert_eq!(
            resolve("hanoi/disk0.urdf", "disk0.obj", &p),
            Ok("hanoi/disk0.obj".into())
        );
        assert_eq!(
            resolve("a/b/x.urdf", "../meshes/./m.stl", &p),
            Ok("a/meshes/m.stl".into())
        );
        assert_eq!(resolve("x.urdf", "m.dae", &p), Ok("m.dae".into()));
        assert_eq!(
            resolve("", "hanoi/stand.urdf", &p),
            Ok("hanoi/stand.urdf".into())
        );
    }

    #[test]
    fn package_uris_map_to_the_named_folder() {
        assert_eq!(
            resolve(
                "ur5/ur5.urdf",
                "package://ur_description/meshes/base.stl",
                &packages()
            ),
            Ok("ur5/meshes/base.stl".into())
        );
        let e = resolve("x.urdf", "package://other/m.stl", &packages()).unwrap_err();
        assert!(e.contains("package `other`") && e.contains("packages = { other"));
    }

    #[test]
    fn nothing_leaves_the_assets_folder() {
        for bad in [
            "../x.stl",
            "a/../../x.stl",
            "/etc/passwd",
            "file:///etc/x.stl",
        ] {
            assert!(
                resolve("disk0.urdf", bad, &packages())
                    .err()
                    .is_some_and(|e| e.contains(bad)),
                "{bad}"
            );
        }
        assert!(resolve("d.urdf", "a/..", &packages()).is_err());
    }

    /// A folder of its own under the system's temporary folder.
    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("leap-source-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch folder");
        dir
    }

    #[test]
    fn only_regular_files_within_the_cap_are_read() {
        let dir = scratch("capped");
        std::fs::write(dir.join("small.urdf"), b"<robot/>").expect("write");
        assert_eq!(
            read_capped(&dir.join("small.urdf"), 8).expect("fits"),
            b"<robot/>"
        );
        let err = read_capped(&dir.join("small.urdf"), 7).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::FileTooLarge, "{err}");

        // A sparse file of 64 GiB is refused by its size, not after reading it.
        let sparse = std::fs::File::create(dir.join("huge.stl")).expect("create");
        sparse.set_len(64 << 30).expect("sparse length");
        let err = read_capped(&dir.join("huge.stl"), MAX_TEXT_BYTES).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::FileTooLarge, "{err}");
        assert!(err.to_string().contains("68719.5 MB"), "{err}");

        // A device never ends; a FIFO would block the reader forever.
        let err = read_capped(Path::new("/dev/zero"), MAX_TEXT_BYTES).unwrap_err();
        assert!(err.to_string().contains("not a regular file"), "{err}");
        let fifo = dir.join("pipe.urdf");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let err = read_capped(&fifo, MAX_TEXT_BYTES).unwrap_err();
            assert!(err.to_string().contains("not a regular file"), "{err}");
        }
        let err = read_capped(&dir, MAX_TEXT_BYTES).unwrap_err();
        assert!(err.to_string().contains("a folder"), "{err}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    #[test]
    fn a_link_out_of_the_assets_folder_is_refused_before_it_is_opened() {
        let dir = scratch("links");
        std::os::unix::fs::symlink("/dev/zero", dir.join("zero.stl")).expect("link");
        let source = AssetSource::Dir(dir.clone());
        let err = source.read("zero.stl", MAX_TEXT_BYTES).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::PermissionDenied, "{err}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
