//! A foreign client of the protocol: a raw Zenoh session speaking
//! `leap_protocol`'s messages, for tests that play a worker by hand.

use std::time::{Duration, Instant};

use leap_protocol::messages::Hello;
use leap_protocol::rpc;
use leap_protocol::security::Security;
use leap_protocol::session::{self, Role};

/// A plain session to the coordinator listening at `endpoint`.
pub async fn open(endpoint: &str) -> zenoh::Session {
    session::open(Role::Worker, &[], &[endpoint.to_string()], &Security::Plain)
        .await
        .expect("connects")
}

/// A worker's hello of one slot, for leap `leap_version`, named `name`.
pub fn hello(leap_version: &str, name: &str) -> Hello {
    Hello {
        leap_version: leap_version.into(),
        name: name.into(),
        host: "test".into(),
        pid: std::process::id(),
        slots: 1,
        capabilities: vec!["sim".into()],
        build: None,
    }
}

/// `payload` on `key`, asked again until an answer comes (routes to the
/// coordinator's queryable may take a moment after connecting), for at most
/// `limit`: the first reply's bytes.
pub async fn ask_answered(
    s: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    limit: Duration,
) -> Vec<u8> {
    let deadline = Instant::now() + limit;
    rpc::ask_until(s, key, &payload, None, Duration::from_secs(2), deadline)
        .await
        .unwrap_or_else(|e| panic!("{e}"))
}
