//! The hub's Zenoh glue, and only that: it declares the queryables and the
//! token watch, turns every query and vanished token into an [`Incoming`] on
//! one channel, decodes request bodies and sends replies. The rules live in
//! [`crate::hub::handlers`], a build's state in [`crate::hub::build_run`].

use leap_protocol::build_id::BuildId;
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::keys::{self, Request};
use leap_protocol::rpc;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tokio::sync::mpsc;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;

/// What reaches the hub's loop from the network.
pub enum Incoming {
    /// A worker's hello.
    Hello(Query),
    /// A request to one build.
    Request {
        /// The build its key names.
        build: BuildId,
        /// Which request.
        kind: Request,
        /// The query, to decode and answer.
        query: Query,
    },
    /// A worker's liveliness token vanished.
    Gone {
        /// The build its token was under.
        build: BuildId,
        /// The worker's id.
        worker: u64,
    },
}

/// The Zenoh declarations of one build; dropping them undeclares them.
pub struct Registration {
    _queryables: Vec<Queryable<()>>,
    _tokens: zenoh::pubsub::Subscriber<()>,
}

/// Declares the door every worker says hello at.
pub async fn declare_hello(
    session: &zenoh::Session,
    tx: mpsc::UnboundedSender<Incoming>,
) -> anyhow::Result<Queryable<()>> {
    session
        .declare_queryable(keys::HELLO)
        .callback(move |q| {
            let _ = tx.send(Incoming::Hello(q));
        })
        .await
        .map_err(|e| anyhow::anyhow!("cannot declare {}: {e}", keys::HELLO))
}

/// Declares a build's request queryables and watches its workers' tokens.
pub async fn register(
    session: &zenoh::Session,
    build: &BuildId,
    incoming: &mpsc::UnboundedSender<Incoming>,
) -> anyhow::Result<Registration> {
    let mut queryables = Vec::new();
    for kind in Request::ALL {
        let key = keys::build_key(build.as_str(), kind);
        let (tx, b) = (incoming.clone(), build.clone());
        let q = session
            .declare_queryable(key.clone())
            .callback(move |query| {
                let _ = tx.send(Incoming::Request {
                    build: b.clone(),
                    kind,
                    query,
                });
            })
            .await
            .map_err(|e| anyhow::anyhow!("cannot declare {key}: {e}"))?;
        queryables.push(q);
    }
    let (tx, b) = (incoming.clone(), build.clone());
    let tokens = session
        .liveliness()
        .declare_subscriber(keys::worker_tokens(build.as_str()))
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete
                && let Some(worker) = keys::worker_of_token(sample.key_expr().as_str())
            {
                let _ = tx.send(Incoming::Gone {
                    build: b.clone(),
                    worker,
                });
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("cannot watch worker tokens: {e}"))?;
    Ok(Registration {
        _queryables: queryables,
        _tokens: tokens,
    })
}

/// Answers a query with a message.
pub async fn reply<T: Serialize>(q: &Query, message: &T) {
    rpc::answer(q, codec::encode(message)).await;
}

/// Decodes a request without answering it (to look before routing).
pub fn peek<T: DeserializeOwned>(q: &Query) -> Result<T, DecodeError> {
    codec::decode::<T>(&body(q))
}

/// Decodes a request; on failure answers it with the refusal (logged) and
/// returns `None`.
pub async fn decode<T: DeserializeOwned>(q: &Query, what: &str) -> Option<T> {
    match codec::decode::<T>(&body(q)) {
        Ok(message) => Some(message),
        Err(e) => {
            let why = match &e {
                DecodeError::Version { theirs, ours } => format!(
                    "the worker speaks leap protocol {theirs}, this coordinator {ours}; run the same leap version on both"
                ),
                other => format!("a malformed {what} message ({other}); ignored"),
            };
            tracing::warn!(key = %q.key_expr(), "{why}");
            rpc::answer(q, codec::refusal(&why)).await;
            None
        }
    }
}

fn body(q: &Query) -> Vec<u8> {
    q.payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default()
}
