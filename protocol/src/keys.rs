//! The key expressions the protocol uses (documented in docs/protocol.md).
//!
//! `leap/hello` is the coordinator's door. Everything else lives under the
//! build's id, so workers of different builds on one Zenoh network never cross:
//! `leap/build/<id>/{claim, done, renew, release, input}` are queryables of the
//! coordinator; `leap/build/<id>/worker/<n>` are the workers' liveliness tokens.

/// Where workers say hello.
pub const HELLO: &str = "leap/hello";

/// Under which clients send a long-lived service its requests
/// ([`crate::control`]): reads on [`CONTROL_READ`], changes on an operator's
/// own key ([`control_operate`]), so that access control can tell them apart.
pub const CONTROL: &str = "leap/service/control";

/// Where status, logs and schedule lists are asked for.
pub const CONTROL_READ: &str = "leap/service/control/read";

/// The key expression of every operator's key (the service's queryable).
pub const CONTROL_OPERATE_ALL: &str = "leap/service/control/operate/*";

/// Where the operator `name` sends submits, cancels and schedule changes.
pub fn control_operate(name: &str) -> String {
    format!("{CONTROL}/operate/{name}")
}

/// Who sent a request on `key`: the operator whose key it is, or `None` for
/// the read key (or any other).
pub fn operator_of(key: &str) -> Option<&str> {
    key.strip_prefix(CONTROL)?
        .strip_prefix("/operate/")
        .filter(|name| !name.is_empty() && !name.contains('/'))
}

/// What a build's workers ask its coordinator: one queryable each, under
/// the build's key. Both sides name requests through this type, never a string.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Request {
    /// [`crate::messages::Claim`]: jobs to run.
    Claim,
    /// [`crate::messages::Done`]: a finished job's outputs.
    Done,
    /// [`crate::messages::Renew`]: the leases of running jobs.
    Renew,
    /// [`crate::messages::Renew`] too: jobs handed back unfinished.
    Release,
    /// [`crate::messages::Fetch`]: an earlier job's output, as an input.
    Input,
    /// [`crate::messages::Checkpoint`]: a running train job's last checkpoint.
    Checkpoint,
    /// [`crate::messages::Leave`]: a worker stopping on a signal says so.
    Leave,
}

impl Request {
    /// Every request, in the order the coordinator declares them.
    pub const ALL: [Request; 7] = [
        Request::Claim,
        Request::Done,
        Request::Renew,
        Request::Release,
        Request::Input,
        Request::Checkpoint,
        Request::Leave,
    ];

    /// The last part of its key.
    pub fn name(self) -> &'static str {
        match self {
            Request::Claim => "claim",
            Request::Done => "done",
            Request::Renew => "renew",
            Request::Release => "release",
            Request::Input => "input",
            Request::Checkpoint => "checkpoint",
            Request::Leave => "leave",
        }
    }
}

/// A build's key for `request`.
pub fn build_key(build: &str, request: Request) -> String {
    format!("leap/build/{build}/{}", request.name())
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
        assert_eq!(worker_tokens("abcd"), "leap/build/abcd/worker/*");
    }

    #[test]
    fn operate_keys_name_their_operator() {
        assert_eq!(operator_of(&control_operate("alice")), Some("alice"));
        assert_eq!(operator_of(CONTROL_READ), None);
        assert_eq!(operator_of("leap/service/control/operate/a/b"), None);
        assert_eq!(operator_of("leap/hello"), None);
    }

    /// Every request has its own key under the build's.
    #[test]
    fn requests_have_distinct_keys() {
        let keys: std::collections::BTreeSet<String> = Request::ALL
            .iter()
            .map(|&r| build_key("river-v3", r))
            .collect();
        assert_eq!(keys.len(), Request::ALL.len());
        assert!(keys.contains("leap/build/river-v3/claim"));
        assert!(keys.iter().all(|k| k.starts_with("leap/build/river-v3/")));
    }
}
