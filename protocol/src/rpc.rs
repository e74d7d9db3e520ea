//! The request/reply plumbing both sides use over a Zenoh session: the async
//! runtime, opening a session until the other side answers, one query and its
//! reply's bytes, and answering a query. Messages and their meaning are
//! [`crate::messages`] and [`crate::control`]; this is only how they travel.

use std::time::{Duration, Instant};

use zenoh::query::{Query, Reply};

use crate::security::Security;
use crate::session::{self, Role, SessionError};

/// The tokio runtime every leap process runs Zenoh on (it needs a
/// multi-thread one; two threads serve a coordinator, a worker or a client).
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
}

/// Opens a session as `role`, trying again every `pause` until `deadline`
/// while nothing answers at `connect`. An endpoint that does not parse fails
/// at once; otherwise the last error comes back at the deadline.
pub async fn open_retrying(
    role: Role,
    connect: &[String],
    security: &Security,
    deadline: Instant,
    pause: Duration,
) -> Result<zenoh::Session, SessionError> {
    loop {
        match session::open(role, &[], connect, security).await {
            Ok(s) => return Ok(s),
            Err(e) if e.is_usage() => return Err(e),
            Err(e) if Instant::now() >= deadline => return Err(e),
            Err(e) => {
                tracing::debug!("{connect:?} not reachable yet: {e}");
                tokio::time::sleep(pause).await;
            }
        }
    }
}

/// The bytes of a reply, an answer or an error reply alike (a refusal
/// travels as an error reply; [`crate::codec::decode`] tells them apart).
pub fn reply_bytes(reply: &Reply) -> Vec<u8> {
    match reply.result() {
        Ok(sample) => sample.payload().to_bytes().into_owned(),
        Err(err) => err.payload().to_bytes().into_owned(),
    }
}

/// Sends one query to `key` and waits up to `timeout` for the first reply's
/// bytes; `None` when none came (no route yet, or nobody answered).
pub async fn ask(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
) -> Result<Option<Vec<u8>>, String> {
    ask_with(session, key, payload, None, timeout).await
}

/// [`ask`] with `attachment` beside the payload (a credential, say).
pub async fn ask_with(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    attachment: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Option<Vec<u8>>, String> {
    let mut get = session.get(key).payload(payload).timeout(timeout);
    if let Some(a) = attachment {
        get = get.attachment(a);
    }
    let replies = get
        .await
        .map_err(|e| format!("cannot send to {key}: {e}"))?;
    Ok(replies.recv_async().await.ok().map(|r| reply_bytes(&r)))
}

/// Why [`ask_until`] gave up.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum AskError {
    /// The query could not be sent.
    #[error("{0}")]
    Send(String),
    /// Nothing answered on the key before the deadline.
    #[error("nothing answered on {0}")]
    Unanswered(String),
}

/// Pause between two tries of [`ask_until`].
pub const ASK_AGAIN_AFTER: Duration = Duration::from_millis(200);

/// Asks `key` until an answer comes, each try waiting up to `per_try`: right
/// after connecting no route may exist yet, so silence means ask again (after
/// [`ASK_AGAIN_AFTER`]), until `deadline`.
pub async fn ask_until(
    session: &zenoh::Session,
    key: &str,
    payload: &[u8],
    attachment: Option<&[u8]>,
    per_try: Duration,
    deadline: Instant,
) -> Result<Vec<u8>, AskError> {
    loop {
        let reply = ask_with(
            session,
            key,
            payload.to_vec(),
            attachment.map(<[u8]>::to_vec),
            per_try,
        )
        .await
        .map_err(AskError::Send)?;
        if let Some(bytes) = reply {
            return Ok(bytes);
        }
        if Instant::now() >= deadline {
            return Err(AskError::Unanswered(key.to_string()));
        }
        tokio::time::sleep(ASK_AGAIN_AFTER).await;
    }
}

/// Answers `query` on its own key; a peer gone meanwhile is only logged.
pub async fn answer(query: &Query, bytes: Vec<u8>) {
    if let Err(e) = query.reply(query.key_expr().clone(), bytes).await {
        tracing::debug!("cannot answer on {}: {e}", query.key_expr());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec;
    use crate::messages::{Claim, ClaimReply};

    /// A query and its answer through a real session on loopback, and no
    /// answer where nobody listens.
    #[test]
    fn a_query_gets_its_answer_and_silence_is_none() {
        let runtime = runtime().expect("runtime");
        runtime.block_on(async {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|l| l.local_addr())
                .expect("a free port")
                .port();
            let endpoint = format!("tcp/127.0.0.1:{port}");
            let server = session::open(
                Role::Coordinator,
                std::slice::from_ref(&endpoint),
                &[],
                &Security::Plain,
            )
            .await
            .expect("listens");
            let queryable = server
                .declare_queryable("leap/test/rpc")
                .await
                .expect("queryable");
            let serving = tokio::spawn(async move {
                let query = queryable.recv_async().await.expect("a query");
                let claim: Claim = codec::decode(&query.payload().expect("a payload").to_bytes())
                    .expect("a claim");
                assert_eq!(claim.max, 3);
                answer(&query, codec::encode(&ClaimReply::Nothing)).await;
            });
            let client = open_retrying(
                Role::Worker,
                &[endpoint],
                &Security::Plain,
                Instant::now() + Duration::from_secs(10),
                Duration::from_millis(50),
            )
            .await
            .expect("connects");
            let claim = codec::encode(&Claim {
                worker: 1,
                max: 3,
                wait_ms: 0,
            });
            // Right after connecting a route may not exist yet: ask until one does.
            let bytes = ask_until(
                &client,
                "leap/test/rpc",
                &claim,
                None,
                Duration::from_secs(2),
                Instant::now() + Duration::from_secs(10),
            )
            .await
            .expect("an answer");
            assert_eq!(codec::decode::<ClaimReply>(&bytes), Ok(ClaimReply::Nothing));
            serving.await.expect("served");
            let silent = ask(
                &client,
                "leap/test/nobody",
                claim.clone(),
                Duration::from_millis(300),
            )
            .await
            .expect("sent");
            assert_eq!(silent, None);
            let unanswered = ask_until(
                &client,
                "leap/test/nobody",
                &claim,
                None,
                Duration::from_millis(100),
                Instant::now() + Duration::from_millis(300),
            )
            .await;
            assert_eq!(
                unanswered,
                Err(AskError::Unanswered("leap/test/nobody".into()))
            );
        });
    }

    #[test]
    fn a_bad_endpoint_fails_at_once() {
        let runtime = runtime().expect("runtime");
        let started = Instant::now();
        let result = runtime.block_on(open_retrying(
            Role::Worker,
            &["not an endpoint".to_string()],
            &Security::Plain,
            Instant::now() + Duration::from_secs(30),
            Duration::from_millis(50),
        ));
        assert!(matches!(result, Err(SessionError::Endpoint { .. })));
        assert!(started.elapsed() < Duration::from_secs(30));
    }
}
