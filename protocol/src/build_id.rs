//! A build's id, the one name a build goes by in keys, messages, the
//! service's store and its logs. Three kinds are made, each by its own
//! constructor so their formats live in one place: a one-off build
//! (`coordinator submit`) by its identity, a service's dataset version by its
//! task and number, and a version's training step after its version.

use std::borrow::Borrow;
use std::fmt;

use serde::{Deserialize, Serialize};

/// A build's id (travels and is stored as its text).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct BuildId(String);

impl BuildId {
    /// A one-off build: the first 16 hex digits of its identity
    /// (`leap_common::identity::Identity::build`).
    pub fn of_identity(identity_build: &str) -> BuildId {
        BuildId(identity_build.chars().take(16).collect())
    }

    /// Version `version` of `task` on a service: `<task>-v<N>`.
    pub fn version(task: &str, version: u32) -> BuildId {
        BuildId(format!("{task}-v{version}"))
    }

    /// The training step of this build (`[train]`): `<id>-train`.
    pub fn training_step(&self) -> BuildId {
        BuildId(format!("{}-train", self.0))
    }

    /// An id as a user or the store wrote it (`coordinator cancel river-v3`).
    pub fn named(text: &str) -> BuildId {
        BuildId(text.to_string())
    }

    /// Its text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for BuildId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl AsRef<str> for BuildId {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

/// An id reads as its text wherever text is asked for (keys, logs, SQL).
impl std::ops::Deref for BuildId {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

/// A command line's id (`coordinator cancel river-v3`).
impl std::str::FromStr for BuildId {
    type Err = std::convert::Infallible;
    fn from_str(text: &str) -> Result<BuildId, Self::Err> {
        Ok(BuildId::named(text))
    }
}

/// Maps keyed by id are looked up by text.
impl Borrow<str> for BuildId {
    fn borrow(&self) -> &str {
        &self.0
    }
}

impl PartialEq<str> for BuildId {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

impl PartialEq<&str> for BuildId {
    fn eq(&self, other: &&str) -> bool {
        self.0 == *other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_has_its_format() {
        assert_eq!(BuildId::of_identity(&"f".repeat(64)).as_str().len(), 16);
        let v = BuildId::version("river", 3);
        assert_eq!(v, "river-v3");
        assert_eq!(v.training_step(), "river-v3-train");
        assert_eq!(BuildId::named("river-v3"), v);
    }

    /// On the wire and in JSON it is its text, so the protocol did not change.
    #[test]
    fn it_travels_as_its_text() {
        let v = BuildId::version("hanoi", 12);
        assert_eq!(serde_json::to_string(&v).expect("json"), "\"hanoi-v12\"");
        let bytes = postcard::to_stdvec(&v).expect("postcard");
        assert_eq!(bytes, postcard::to_stdvec("hanoi-v12").expect("postcard"));
        let map: std::collections::BTreeMap<BuildId, u32> = [(v.clone(), 1)].into();
        assert_eq!(map.get("hanoi-v12"), Some(&1));
    }
}
