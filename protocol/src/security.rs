//! Who a session is, and whom a listener lets in: mutual TLS under one cluster
//! CA (zenoh's `transport_tls`), and Zenoh's access control by certificate
//! common name, one rule set per [`Role`] over the protocol's keys. Nothing
//! here trusts a field of a message: a peer's role is its certificate's name,
//! checked by Zenoh before a message reaches leap.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use thiserror::Error;

use crate::keys::{self, Request};

/// The CA's certificate in an identity folder.
pub const CA_FILE: &str = "ca.pem";
/// The identity's certificate (signed by the CA) in its folder.
pub const CERT_FILE: &str = "cert.pem";
/// The identity's private key in its folder (readable by its owner only).
pub const KEY_FILE: &str = "key.pem";

/// What an identity may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// Runs jobs: hello, claim, done, renew, release, input, its liveliness token.
    Worker,
    /// Reads a service: status, logs, schedule list.
    Client,
    /// Changes a service: submit, cancel, schedule add and remove (and reads).
    Operator,
    /// Listens for the others (and may run local workers under its own name).
    Coordinator,
}

impl Role {
    /// Every role, as `certs issue --role` lists them.
    pub const ALL: [Role; 4] = [
        Role::Worker,
        Role::Client,
        Role::Operator,
        Role::Coordinator,
    ];

    /// Its name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Role::Worker => "worker",
            Role::Client => "client",
            Role::Operator => "operator",
            Role::Coordinator => "coordinator",
        }
    }
}

impl std::str::FromStr for Role {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Role::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| {
                format!("`{s}` is not a role; give worker, client, operator or coordinator")
            })
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Checks a name for a certificate: it becomes a key expression chunk (an
/// operator's key) and a folder name, so letters, digits, `.`, `_` and `-`.
pub fn check_name(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with(['.', '-'])
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "`{name}` is not a usable name: 1 to 64 letters, digits, `.`, `_` or `-`, not starting with `.` or `-`"
        ))
    }
}

/// Why an identity or a roster cannot be used.
#[derive(Debug, Error)]
pub enum SecurityError {
    /// A file the folder must hold is missing or unreadable.
    #[error("{path}: {reason}; `coordinator certs issue` writes ca.pem, cert.pem and key.pem")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The certificate does not parse or names nobody.
    #[error("{path}: {reason}")]
    Certificate {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// An identity folder: the cluster CA's certificate, this identity's
/// certificate and its private key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    folder: PathBuf,
    name: String,
    role: Option<Role>,
}

impl Identity {
    /// Opens `folder`, checking its three files and reading the certificate's
    /// common name (the name access control knows it by).
    pub fn open(folder: &Path) -> Result<Self, SecurityError> {
        for file in [CA_FILE, CERT_FILE, KEY_FILE] {
            let path = folder.join(file);
            std::fs::File::open(&path).map_err(|e| SecurityError::File {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        }
        // Whoever may replace ca.pem or cert.pem decides whom this trusts.
        check_not_writable_by_others(folder)?;
        for file in [CA_FILE, CERT_FILE] {
            check_not_writable_by_others(&folder.join(file))?;
        }
        let key = folder.join(KEY_FILE);
        check_private(&key)?;
        let cert = folder.join(CERT_FILE);
        let pem = std::fs::read(&cert).map_err(|e| SecurityError::File {
            path: cert.clone(),
            reason: e.to_string(),
        })?;
        let name = common_name(&pem)
            .map_err(|reason| SecurityError::Certificate { path: cert, reason })?;
        let role = issued_role(&pem);
        let folder = std::path::absolute(folder).unwrap_or_else(|_| folder.to_path_buf());
        Ok(Identity { folder, name, role })
    }

    /// The certificate's common name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The role `certs issue` wrote into the certificate (its organisational
    /// unit), where it names one: what the holder says it is, for a clear
    /// error before connecting. The listener's roster is what is enforced.
    pub fn role(&self) -> Option<Role> {
        self.role
    }

    /// The folder (absolute), for handing to a child process.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    fn file(&self, name: &str) -> String {
        self.folder.join(name).to_string_lossy().into_owned()
    }
}

/// A key others can read is a key others can use: refuse it, as ssh does.
fn check_private(key: &Path) -> Result<(), SecurityError> {
    refuse_mode(key, 0o077, |mode| {
        format!("the private key is readable by others (mode {mode:o}); `chmod 600` it")
    })
}

/// An identity folder, its certificates or a roster that others may write
/// to lets them swap whom it trusts: refused, as ssh refuses such a folder.
pub fn check_not_writable_by_others(path: &Path) -> Result<(), SecurityError> {
    refuse_mode(path, 0o022, |mode| {
        format!(
            "others may write to it (mode {mode:o}), and so change whom it trusts; `chmod go-w` it"
        )
    })
}

/// Refuses `path` where its mode has any of the bits in `mask`; `why` words it.
fn refuse_mode(path: &Path, mask: u32, why: impl Fn(u32) -> String) -> Result<(), SecurityError> {
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(path)
        .map_err(|e| SecurityError::File {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?
        .permissions()
        .mode();
    if mode & mask != 0 {
        return Err(SecurityError::File {
            path: path.to_path_buf(),
            reason: why(mode & 0o777),
        });
    }
    Ok(())
}

/// The subject common name of the first certificate in `pem`.
pub fn common_name(pem: &[u8]) -> Result<String, String> {
    let (_, pem) = x509_parser::pem::parse_x509_pem(pem)
        .map_err(|e| format!("not a PEM certificate ({e})"))?;
    let cert = pem
        .parse_x509()
        .map_err(|e| format!("not an X.509 certificate ({e})"))?;
    let name = cert
        .subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .ok_or("the certificate has no common name")?;
    check_name(name)?;
    Ok(name.to_string())
}

/// The role in the first certificate's organisational unit, if it names one.
fn issued_role(pem: &[u8]) -> Option<Role> {
    let (_, pem) = x509_parser::pem::parse_x509_pem(pem).ok()?;
    let cert = pem.parse_x509().ok()?;
    let unit = cert
        .subject()
        .iter_organizational_unit()
        .next()?
        .as_str()
        .ok()?;
    unit.parse().ok()
}

/// Who a listener lets in, by certificate common name: each name's role, and
/// the names refused although their certificates are valid.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Roster {
    /// Every admitted name and its role.
    pub members: BTreeMap<String, Role>,
    /// Names let in nowhere.
    pub denied: BTreeSet<String>,
}

impl Roster {
    fn names(&self, role: Role) -> Vec<&str> {
        self.members
            .iter()
            .filter(|(name, r)| **r == role && !self.denied.contains(*name))
            .map(|(name, _)| name.as_str())
            .collect()
    }
}

/// How a session proves who it is.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum Security {
    /// Plain TCP, no identities: loopback, or a network the user vouches for (`--insecure`).
    #[default]
    Plain,
    /// Mutual TLS as `identity`; a listener also enforces `roster`.
    Tls {
        /// This process's certificate and key.
        identity: Identity,
        /// Who may do what (listeners only; `None` on a connecting side).
        roster: Option<Roster>,
    },
}

impl Security {
    /// The security of a connecting side (a worker, a client): mutual TLS as
    /// the identity in `folder`, plain without one.
    pub fn connecting(folder: Option<&Path>) -> Result<Security, SecurityError> {
        Ok(match folder {
            Some(folder) => Security::Tls {
                identity: Identity::open(folder)?,
                roster: None,
            },
            None => Security::Plain,
        })
    }

    /// The certificate's name, under TLS.
    pub fn name(&self) -> Option<&str> {
        match self {
            Security::Tls { identity, .. } => Some(identity.name()),
            Security::Plain => None,
        }
    }

    /// Whether peers are authenticated.
    pub fn is_tls(&self) -> bool {
        matches!(self, Security::Tls { .. })
    }

    /// The Zenoh configuration entries (key, JSON value) this security needs.
    pub fn zenoh_entries(&self) -> Vec<(&'static str, Value)> {
        let Security::Tls { identity, roster } = self else {
            return Vec::new();
        };
        let (ca, cert, key) = (
            identity.file(CA_FILE),
            identity.file(CERT_FILE),
            identity.file(KEY_FILE),
        );
        let mut entries = vec![(
            "transport/link/tls",
            json!({
                "root_ca_certificate": ca,
                "listen_certificate": cert,
                "listen_private_key": key,
                "connect_certificate": cert,
                "connect_private_key": key,
                "enable_mtls": true,
                "verify_name_on_connect": true,
                // A certificate that expires ends its links, not only new ones.
                "close_link_on_expiration": true,
            }),
        )];
        if let Some(roster) = roster {
            entries.push(("access_control", access_control(roster, identity.name())));
        }
        entries
    }
}

/// The keys a worker queries (and is answered on): the hello and every
/// build's requests.
fn worker_queries() -> Vec<String> {
    let mut keys = vec![keys::HELLO.to_string()];
    keys.extend(Request::ALL.map(|r| keys::build_key("*", r)));
    keys
}

/// Zenoh's `access_control` for a listener named `own_name`: deny by default;
/// workers reach the hello and the builds' keys, clients the service's read
/// key, operators that and their own operate key; the listener's own name
/// (its local workers) is a worker. Denied and unknown names match no subject.
pub fn access_control(roster: &Roster, own_name: &str) -> Value {
    let worker_keys = worker_queries();
    let read = [keys::CONTROL_READ.to_string()];
    let control = [format!("{}/**", keys::CONTROL)];
    let mut rules = vec![
        rule("worker-asks", &["query"], "ingress", &worker_keys),
        rule(
            "worker-answered",
            &["reply", "declare_queryable"],
            "egress",
            &worker_keys,
        ),
        rule(
            "worker-token",
            &["liveliness_token"],
            "ingress",
            &[keys::worker_tokens("*")],
        ),
        rule("client-asks", &["query"], "ingress", &read),
        rule(
            "client-answered",
            &["reply", "declare_queryable"],
            "egress",
            &control,
        ),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut workers: Vec<&str> = roster.names(Role::Worker);
    if !roster.denied.contains(own_name) {
        workers.push(own_name);
    }
    let mut readers = roster.names(Role::Client);
    readers.extend(roster.names(Role::Operator));
    for (id, names, rule_ids) in [
        (
            "workers",
            workers,
            vec!["worker-asks", "worker-answered", "worker-token"],
        ),
        ("readers", readers, vec!["client-asks", "client-answered"]),
    ] {
        if names.is_empty() {
            continue;
        }
        subjects.push(json!({ "id": id, "cert_common_names": names }));
        policies.push(json!({ "subjects": [id], "rules": rule_ids }));
    }
    // One operate key per operator, so that the key a request arrives on names
    // who sent it, and nobody can send on another's.
    for (i, name) in roster.names(Role::Operator).into_iter().enumerate() {
        let (rule_id, subject_id) = (format!("operate-{i}"), format!("operator-{i}"));
        rules.push(rule(
            &rule_id,
            &["query"],
            "ingress",
            &[keys::control_operate(name)],
        ));
        subjects.push(json!({ "id": subject_id, "cert_common_names": [name] }));
        policies.push(json!({ "subjects": [subject_id], "rules": [rule_id] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

fn rule(id: &str, messages: &[&str], flow: &str, key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roster() -> Roster {
        let mut r = Roster::default();
        r.members.insert("w1".into(), Role::Worker);
        r.members.insert("reader".into(), Role::Client);
        r.members.insert("alice".into(), Role::Operator);
        r.members.insert("mallory".into(), Role::Operator);
        r.denied.insert("mallory".into());
        r
    }

    fn subject<'a>(acl: &'a Value, id: &str) -> &'a Value {
        acl["subjects"]
            .as_array()
            .and_then(|s| s.iter().find(|s| s["id"] == id))
            .unwrap_or_else(|| panic!("no subject {id} in {acl}"))
    }

    #[test]
    fn each_role_gets_its_own_rules_and_denied_names_none() {
        let acl = access_control(&roster(), "coord");
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(
            subject(&acl, "workers")["cert_common_names"],
            json!(["w1", "coord"])
        );
        assert_eq!(
            subject(&acl, "readers")["cert_common_names"],
            json!(["reader", "alice"])
        );
        assert_eq!(
            subject(&acl, "operator-0")["cert_common_names"],
            json!(["alice"])
        );
        assert!(!acl.to_string().contains("mallory"), "{acl}");
        let operate = acl["rules"]
            .as_array()
            .and_then(|r| r.iter().find(|r| r["id"] == "operate-0"))
            .expect("alice's rule");
        assert_eq!(
            operate["key_exprs"],
            json!([keys::control_operate("alice")])
        );
    }

    #[test]
    fn zenoh_takes_the_generated_configuration() {
        let dir = tempfile::tempdir().expect("temp dir");
        let identity = Identity {
            folder: dir.path().to_path_buf(),
            name: "coord".into(),
            role: Some(Role::Coordinator),
        };
        let security = Security::Tls {
            identity,
            roster: Some(roster()),
        };
        let mut c = zenoh::Config::default();
        for (key, value) in security.zenoh_entries() {
            c.insert_json5(key, &value.to_string())
                .unwrap_or_else(|e| panic!("{key}: {e}"));
        }
    }

    #[test]
    fn names_are_key_and_folder_safe() {
        for good in ["alice", "worker-3", "node07.cluster", "a_b"] {
            assert!(check_name(good).is_ok(), "{good}");
        }
        for bad in ["", "a/b", "*", "a b", "-x", ".x", "ä", &"x".repeat(65)] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn roles_parse_from_their_names_only() {
        for role in Role::ALL {
            assert_eq!(role.name().parse::<Role>(), Ok(role));
        }
        assert!("admin".parse::<Role>().is_err());
    }
}
