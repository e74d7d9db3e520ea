//! The cluster's certificate authority (`coordinator certs`): a CA folder, the
//! identities it issues (one folder each, ready to mount on a machine) and the
//! roster a coordinator enforces (each name's role, the denied names).
//!
//! ```text
//! CA/ca.pem, CA/ca.key        the CA (its key never leaves this folder)
//! CA/roster.toml              names, roles, expiry, denied
//! CA/NAME/{ca,cert,key}.pem   an identity; a coordinator's also holds roster.toml
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use leap_protocol::security::{self, CA_FILE, CERT_FILE, KEY_FILE, Role, Roster};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use serde::{Deserialize, Serialize};

/// The CA's private key in its folder.
pub const CA_KEY_FILE: &str = "ca.key";
/// The roster in a CA folder and in a coordinator's identity folder.
pub const ROSTER_FILE: &str = "roster.toml";

/// `roster.toml`.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RosterFile {
    /// Names refused wherever they connect, though their certificates are valid.
    #[serde(default)]
    pub denied: Vec<String>,
    /// Every issued identity by name.
    #[serde(default)]
    pub identities: BTreeMap<String, Issued>,
}

/// One issued identity.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Issued {
    /// `worker`, `client`, `operator` or `coordinator`.
    pub role: String,
    /// Its certificate's last valid day (UTC), YYYY-MM-DD.
    pub expires: String,
}

impl RosterFile {
    /// Reads `path`, saying which file and line is wrong.
    pub fn read(path: &Path) -> anyhow::Result<RosterFile> {
        let text = std::fs::read_to_string(path).with_context(|| {
            format!(
                "cannot read the roster {}; `coordinator certs issue` writes it beside a coordinator's certificate",
                path.display()
            )
        })?;
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// What a listener enforces: each name's role; denied names in none.
    pub fn roster(&self) -> anyhow::Result<Roster> {
        let mut roster = Roster::default();
        for (name, issued) in &self.identities {
            let role: Role = issued.role.parse().map_err(anyhow::Error::msg)?;
            roster.members.insert(name.clone(), role);
        }
        roster.denied = self.denied.iter().cloned().collect();
        Ok(roster)
    }

    fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = format!(
            "# The identities of this cluster, written by `coordinator certs`; a\n# coordinator reads it at start (restart it after a change).\n{}",
            toml::to_string(self)?
        );
        write_atomically(path, text.as_bytes(), 0o644)
    }
}

/// The roster a listener with identity `folder` enforces (`folder/roster.toml`).
pub fn listener_roster(folder: &Path) -> anyhow::Result<Roster> {
    let path = folder.join(ROSTER_FILE);
    leap_protocol::security::check_not_writable_by_others(&path)?;
    RosterFile::read(&path)?.roster()
}

/// Creates `dir` (and missing parents) for the owner alone, whatever the
/// umask: a CA or identity folder others could write to is refused at use.
fn create_private_dir(dir: &Path) -> anyhow::Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .with_context(|| format!("cannot create {}", dir.display()))
}

/// `coordinator certs init DIR`: a new CA, valid for `days`.
pub fn init(dir: &Path, days: u32) -> anyhow::Result<()> {
    if dir.join(CA_KEY_FILE).exists() {
        bail!(
            "{} already holds a CA; give another folder (a second CA would not trust the first's identities)",
            dir.display()
        );
    }
    create_private_dir(dir)?;
    let key = KeyPair::generate()?;
    let mut params = CertificateParams::default();
    params.distinguished_name = rcgen::DistinguishedName::new();
    params
        .distinguished_name
        .push(DnType::CommonName, "leap cluster CA");
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    (params.not_before, params.not_after) = validity(0, i64::from(days))?;
    let cert = params.self_signed(&key)?;
    write_atomically(
        &dir.join(CA_KEY_FILE),
        key.serialize_pem().as_bytes(),
        0o600,
    )?;
    write_atomically(&dir.join(CA_FILE), cert.pem().as_bytes(), 0o644)?;
    RosterFile::default().write(&dir.join(ROSTER_FILE))
}

/// What `certs issue` is asked for.
#[derive(Debug, Clone)]
pub struct IssueRequest {
    /// The common name (what access control and logs know it by).
    pub name: String,
    /// What it may do.
    pub role: Role,
    /// Host names and addresses it is reached at (coordinators: what workers dial).
    pub hosts: Vec<String>,
    /// Valid from this many days from now (negative: in the past).
    pub from_days: i64,
    /// Valid until this many days from now.
    pub days: i64,
}

/// `coordinator certs issue`: a key and a certificate signed by the CA in
/// `dir`, written to `dir/NAME/` with the CA's certificate; the roster records
/// it. Returns the identity folder.
pub fn issue(dir: &Path, request: &IssueRequest) -> anyhow::Result<PathBuf> {
    security::check_name(&request.name).map_err(anyhow::Error::msg)?;
    if request.name == "ca" {
        bail!("`ca` names the CA's own files; choose another name");
    }
    let roster_path = dir.join(ROSTER_FILE);
    let mut roster = RosterFile::read(&roster_path)?;
    if roster.identities.contains_key(&request.name) {
        bail!(
            "{} is already issued in {}; choose another name (or deny it with `coordinator certs deny`)",
            request.name,
            dir.display()
        );
    }
    let ca_pem = read_text(&dir.join(CA_FILE))?;
    let ca_key = KeyPair::from_pem(&read_text(&dir.join(CA_KEY_FILE))?)
        .context("the CA's key does not parse")?;
    let issuer =
        Issuer::from_ca_cert_pem(&ca_pem, ca_key).context("the CA's certificate does not parse")?;

    let mut hosts = request.hosts.clone();
    if request.role == Role::Coordinator {
        // Its own local workers dial it on loopback.
        hosts.extend(["localhost".to_string(), "127.0.0.1".to_string()]);
    }
    hosts.dedup();
    let mut params = CertificateParams::new(hosts)?;
    params.distinguished_name = rcgen::DistinguishedName::new();
    params
        .distinguished_name
        .push(DnType::CommonName, request.name.as_str());
    params
        .distinguished_name
        .push(DnType::OrganizationalUnitName, request.role.name());
    params.key_usages = vec![
        KeyUsagePurpose::DigitalSignature,
        KeyUsagePurpose::KeyEncipherment,
    ];
    // Every identity both dials and (a coordinator, or a worker's local
    // coordinator) may be dialled.
    params.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ClientAuth,
        ExtendedKeyUsagePurpose::ServerAuth,
    ];
    params.use_authority_key_identifier_extension = true;
    (params.not_before, params.not_after) = validity(request.from_days, request.days)?;
    let key = KeyPair::generate()?;
    let cert = params.signed_by(&key, &issuer)?;

    let folder = dir.join(&request.name);
    create_private_dir(&folder)?;
    write_atomically(
        &folder.join(KEY_FILE),
        key.serialize_pem().as_bytes(),
        0o600,
    )?;
    write_atomically(&folder.join(CERT_FILE), cert.pem().as_bytes(), 0o644)?;
    write_atomically(&folder.join(CA_FILE), ca_pem.as_bytes(), 0o644)?;
    let expires = chrono::Utc::now() + chrono::Duration::days(request.days);
    roster.identities.insert(
        request.name.clone(),
        Issued {
            role: request.role.name().into(),
            expires: expires.format("%Y-%m-%d").to_string(),
        },
    );
    roster.write(&roster_path)?;
    refresh_coordinators(dir, &roster)?;
    Ok(folder)
}

/// `coordinator certs deny DIR NAME`: let `name` in nowhere from the next
/// start of each coordinator on.
pub fn deny(dir: &Path, name: &str) -> anyhow::Result<()> {
    let roster_path = dir.join(ROSTER_FILE);
    let mut roster = RosterFile::read(&roster_path)?;
    if !roster.identities.contains_key(name) {
        bail!("{name} is not issued in {}", dir.display());
    }
    if !roster.denied.iter().any(|d| d == name) {
        roster.denied.push(name.to_string());
        roster.denied.sort();
    }
    roster.write(&roster_path)?;
    refresh_coordinators(dir, &roster)
}

/// The CA folder's roster, for `certs list`.
pub fn list(dir: &Path) -> anyhow::Result<RosterFile> {
    RosterFile::read(&dir.join(ROSTER_FILE))
}

/// Each coordinator's identity folder carries the roster it enforces: keep
/// every copy the same as the CA's.
fn refresh_coordinators(dir: &Path, roster: &RosterFile) -> anyhow::Result<()> {
    for (name, issued) in &roster.identities {
        let folder = dir.join(name);
        if issued.role == Role::Coordinator.name() && folder.is_dir() {
            roster.write(&folder.join(ROSTER_FILE))?;
        }
    }
    Ok(())
}

fn validity(
    from_days: i64,
    days: i64,
) -> anyhow::Result<(time::OffsetDateTime, time::OffsetDateTime)> {
    if days <= from_days {
        bail!("a certificate valid for {days} days would never be valid; give --days 1 or more");
    }
    let now = time::OffsetDateTime::now_utc();
    Ok((
        now + time::Duration::days(from_days) - time::Duration::minutes(5),
        now + time::Duration::days(days),
    ))
}

fn read_text(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| {
        format!(
            "cannot read {}; is this a CA folder made by `coordinator certs init`?",
            path.display()
        )
    })
}

/// Writes `bytes` to `path` through a temporary file in its folder, so a
/// crash leaves the old file or the new one, with `mode` from the start
/// (`leap_dataset::atomic::write` takes the umask's: a key must never be
/// readable by others, not even for a moment).
fn write_atomically(path: &Path, bytes: &[u8], mode: u32) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::PermissionsExt;
    let folder = path.parent().unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(folder)
        .with_context(|| format!("cannot write in {}", folder.display()))?;
    tmp.as_file()
        .set_permissions(std::fs::Permissions::from_mode(mode))?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use leap_protocol::security::Identity;

    fn request(name: &str, role: Role) -> IssueRequest {
        IssueRequest {
            name: name.into(),
            role,
            hosts: vec!["node1".into()],
            from_days: 0,
            days: 30,
        }
    }

    #[test]
    fn issued_identities_open_with_their_names_and_the_roster_follows() {
        let dir = tempfile::tempdir().expect("temp dir");
        let ca = dir.path().join("ca");
        init(&ca, 365).expect("init");
        assert!(init(&ca, 365).is_err(), "a second CA in the same folder");
        let coord = issue(&ca, &request("coord", Role::Coordinator)).expect("issue");
        let alice = issue(&ca, &request("alice", Role::Operator)).expect("issue");
        assert!(
            issue(&ca, &request("alice", Role::Worker)).is_err(),
            "twice"
        );
        assert!(
            issue(&ca, &request("a/b", Role::Worker)).is_err(),
            "a bad name"
        );
        assert_eq!(Identity::open(&alice).expect("open").name(), "alice");
        assert_eq!(Identity::open(&coord).expect("open").name(), "coord");

        let roster = listener_roster(&coord).expect("the coordinator's copy");
        assert_eq!(roster.members.get("alice"), Some(&Role::Operator));
        deny(&ca, "alice").expect("deny");
        let roster = listener_roster(&coord).expect("refreshed");
        assert!(roster.denied.contains("alice"));
        assert!(deny(&ca, "nobody").is_err());
    }

    #[test]
    fn keys_are_private_and_refused_when_not() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().expect("temp dir");
        let ca = dir.path().join("ca");
        init(&ca, 365).expect("init");
        let w = issue(&ca, &request("w1", Role::Worker)).expect("issue");
        let mode = |p: &Path| std::fs::metadata(p).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode(&ca.join(CA_KEY_FILE)), 0o600);
        assert_eq!(mode(&w.join(KEY_FILE)), 0o600);
        std::fs::set_permissions(w.join(KEY_FILE), std::fs::Permissions::from_mode(0o644))
            .expect("chmod");
        let err = Identity::open(&w).expect_err("a readable key").to_string();
        assert!(err.contains("chmod 600"), "{err}");
    }

    /// Under umask 000 the folders were 0777: another user could swap ca.pem
    /// or roster.toml. They are made the owner's, and refused when writable.
    #[test]
    fn identity_folders_are_the_owners_and_refused_when_others_may_write() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().expect("temp dir");
        let ca = dir.path().join("ca");
        init(&ca, 365).expect("init");
        let coord = issue(&ca, &request("coord", Role::Coordinator)).expect("issue");
        let mode = |p: &Path| std::fs::metadata(p).expect("meta").permissions().mode() & 0o777;
        assert_eq!((mode(&ca), mode(&coord)), (0o700, 0o700));
        let open = |p: &Path, m: u32| {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(m)).expect("chmod")
        };
        open(&coord, 0o777);
        let err = Identity::open(&coord)
            .expect_err("a writable folder")
            .to_string();
        assert!(err.contains("chmod go-w"), "{err}");
        open(&coord, 0o755);
        assert!(Identity::open(&coord).is_ok(), "readable by others is fine");
        open(&coord.join(CA_FILE), 0o666);
        assert!(Identity::open(&coord).is_err(), "a writable ca.pem");
        open(&coord.join(CA_FILE), 0o644);
        open(&coord.join(ROSTER_FILE), 0o646);
        let err = listener_roster(&coord)
            .expect_err("a writable roster")
            .to_string();
        assert!(
            err.contains("roster.toml") && err.contains("chmod go-w"),
            "{err}"
        );
    }

    #[test]
    fn a_roster_with_a_typo_names_its_file() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join(ROSTER_FILE);
        std::fs::write(
            &path,
            "[identities.a]\nrole = \"wrker\"\nexpires = \"2030-01-01\"\n",
        )
        .expect("write");
        let err = RosterFile::read(&path)
            .and_then(|r| r.roster())
            .expect_err("a bad role")
            .to_string();
        assert!(err.contains("wrker"), "{err}");
    }
}
