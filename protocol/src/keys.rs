//! The key expressions the protocol uses (documented in docs/protocol.md).
//!
//! `leap/hello` is the coordinator's door. Everything else lives under the
//! build's id, so workers of different builds on one Zenoh network never cross:
//! `leap/build/<id>/{claim, done, renew, release, input}` are queryables of the
//! coordinator; `leap/build/<id>/worker/<n>` are the workers' liveliness tokens.

/// Where workers say hello.
pub const HELLO: &str = "leap/hello";

/// Where clients send a long-lived service its requests ([`crate::control`]).
pub const CONTROL: &str = "leap/service/control";

/// Every build key of `kind` (`claim`, `done`, ...): what a service with several
/// builds declares once, reading the build from each query's key.
pub fn any_build_key(kind: &str) -> String {
    format!("leap/build/*/{kind}")
}

/// The key expression matching every worker token of every build.
pub const ALL_WORKER_TOKENS: &str = "leap/build/*/worker/*";

/// The build id inside a build key (`leap/build/<id>/...`).
pub fn build_of_key(key: &str) -> Option<&str> {
    key.strip_prefix("leap/build/")?.split('/').next()
}

/// The short id of a build in keys and messages: the first 16 hex digits of its
/// identity (`leap_common::identity::Identity::build`).
pub fn build_id(identity_build: &str) -> String {
    identity_build.chars().take(16).collect()
}

/// A build's key for requests of `kind` (`claim`, `done`, `renew`, `release`, `input`).
pub fn build_key(build: &str, kind: &str) -> String {
    format!("leap/build/{build}/{kind}")
}

/// The liveliness token of worker `worker` of `build`.
pub fn worker_token(build: &str, worker: u64) -> String {
    format!("leap/build/{build}/worker/{worker}")
}

/// The key expression matching every worker token of `build`.
pub fn worker_tokens(build: &str) -> String {
    format!("leap/build/{build}/worker/*")
}

/// The worker id at the end of a worker token's key.
pub fn worker_of_token(key: &str) -> Option<u64> {
    key.rsplit('/').next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_name_their_worker() {
        let key = worker_token("abcd", 42);
        assert_eq!(key, "leap/build/abcd/worker/42");
        assert_eq!(worker_of_token(&key), Some(42));
        assert_eq!(build_id(&"f".repeat(64)).len(), 16);
        assert_eq!(
            build_of_key(&build_key("river-v3", "claim")),
            Some("river-v3")
        );
        assert_eq!(build_of_key(&key), Some("abcd"));
        assert_eq!(build_of_key("leap/hello"), None);
    }
}
