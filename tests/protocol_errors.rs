//! Bad input to the protocol, with bounded waits: an unreachable endpoint, a
//! peer of another protocol version (both directions, both sides say why), a
//! malformed message on a job key, a worker for another build. The foreign
//! peers are real Zenoh sessions speaking through `leap_protocol::codec`.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use leap_protocol::codec::{self, DecodeError, Encoding};
use leap_protocol::messages::{Hello, HelloReply};
use leap_protocol::rpc;
use leap_protocol::security::Security;
use leap_protocol::session::{self, Role};
use leap_protocol::{PROTOCOL_VERSION, keys};

use crate::support::{Watched, free_port, raw_client, repo};

const LIMIT: Duration = Duration::from_secs(60);

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

/// A coordinator waiting for workers on `port`; the build id it serves.
fn waiting_coordinator(out: &Path, port: u16) -> (Watched, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", "jobs/river.toml", "--json", "--out", path(out)])
        .args(["--set", "dataset.demos_per_transition=1"])
        .args([
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
            "--workers",
            "0",
        ])
        .current_dir(repo());
    let c = Watched::spawn(&mut cmd);
    let line = c.wait_for("serving build ", LIMIT);
    let build = line
        .split("serving build ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .expect("a build id")
        .to_string();
    (c, build)
}

fn hello() -> Hello {
    raw_client::hello("0.0.0-test", "foreign")
}

/// One request from a raw client session: the first reply's bytes.
async fn ask(port: u16, key: &str, payload: Vec<u8>) -> Vec<u8> {
    let s = raw_client::open(&format!("tcp/127.0.0.1:{port}")).await;
    let bytes = raw_client::ask_answered(&s, key, payload, LIMIT).await;
    let _ = s.close().await;
    bytes
}

fn runtime() -> tokio::runtime::Runtime {
    rpc::runtime().expect("runtime")
}

#[test]
fn an_unreachable_endpoint_is_an_error_in_bounded_time() {
    let port = free_port();
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--connect-timeout",
            "2",
        ])
        .env_remove("RUST_LOG")
        .output()
        .expect("runs");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{msg}");
    assert!(
        msg.contains(&format!(
            "no coordinator or router answers at tcp/127.0.0.1:{port} within 2s"
        )),
        "{msg}"
    );
    assert!(started.elapsed() < Duration::from_secs(30));
    // Zenoh retried every few hundred ms, each time with a warning naming
    // its source files (40-100 lines): now each reason once, readable.
    let quiet = |msg: &str| {
        assert!(
            msg.lines().count() <= 4 && msg.contains("Connection refused") && !msg.contains(".rs:"),
            "{msg}"
        );
    };
    quiet(&msg);
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["status", "--to", &format!("tcp/127.0.0.1:{port}")])
        .env_remove("RUST_LOG")
        .output()
        .expect("runs");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && msg.contains("no coordinator service answers"),
        "{msg}"
    );
    quiet(&msg);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args([
            "submit",
            "jobs/river.toml",
            "--out",
            path(&dir.path().join("d")),
        ])
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--workers",
            "0",
        ])
        .current_dir(repo())
        .output()
        .expect("runs");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{msg}");
    assert!(
        msg.contains("cannot open the coordinator's Zenoh session"),
        "{msg}"
    );
    assert!(started.elapsed() < Duration::from_secs(60));
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(["--connect", "tcp/no-such-host:notaport"])
        .output()
        .expect("runs");
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not a Zenoh endpoint"));
}

#[test]
fn foreign_messages_are_refused_and_the_build_goes_on() {
    let dir = tempfile::tempdir().expect("temp dir");
    let port = free_port();
    let (mut coordinator, build) = waiting_coordinator(&dir.path().join("d"), port);
    let rt = runtime();
    // A worker of another protocol version: refused, and told why.
    let future = codec::encode_with(Encoding::Postcard, PROTOCOL_VERSION + 1, &hello());
    let reply = rt.block_on(ask(port, keys::HELLO, future));
    let why = match codec::decode::<HelloReply>(&reply) {
        Err(DecodeError::Refused(why)) => why,
        other => panic!("not a refusal: {other:?}"),
    };
    let expected = format!("the worker speaks leap protocol {}", PROTOCOL_VERSION + 1);
    assert!(why.contains(&expected), "{why}");
    coordinator.wait_for(&expected, LIMIT);
    // A worker of another leap version on this protocol: refused, it could
    // write other bytes under the same job ids.
    let reply = rt.block_on(ask(port, keys::HELLO, codec::encode(&hello())));
    let why = match codec::decode::<HelloReply>(&reply) {
        Ok(HelloReply::Refused(why)) => why,
        other => panic!("not refused: {other:?}"),
    };
    let expected = "the worker runs leap 0.0.0-test";
    assert!(why.contains(expected), "{why}");
    coordinator.wait_for(expected, LIMIT);
    // Junk on a job key: logged, answered with a refusal, nothing else happens.
    let reply = rt.block_on(ask(
        port,
        &keys::build_key(&build, keys::Request::Claim),
        b"junk".to_vec(),
    ));
    assert!(
        matches!(codec::decode::<HelloReply>(&reply), Err(DecodeError::Refused(w)) if w.contains("malformed claim message"))
    );
    coordinator.wait_for("malformed claim message", LIMIT);
    // A worker pinned to another build: refused on both sides.
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--build",
            "0000000000000000",
        ])
        .args(["--connect-timeout", "20"])
        .output()
        .expect("runs");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{msg}");
    let expected =
        format!("the worker serves build 0000000000000000, this coordinator runs build {build}");
    assert!(msg.contains(&expected), "{msg}");
    coordinator.wait_for(&expected, LIMIT);
    // The build itself is untouched: a proper worker finishes it.
    let mut worker = Command::new(env!("CARGO_BIN_EXE_worker"));
    worker
        .args([
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--slots",
            "2",
        ])
        .current_dir(dir.path());
    let mut worker = Watched::spawn(&mut worker);
    let (status, stdout) = coordinator.finish(Duration::from_secs(300));
    assert!(status.success(), "{}", coordinator.stderr());
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("JSON");
    assert_eq!(v["demos"], 92);
    assert!(worker.finish(LIMIT).0.success(), "{}", worker.stderr());
}

#[test]
fn a_coordinator_of_another_version_is_refused_by_the_worker() {
    let port = free_port();
    let rt = runtime();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    // A foreign coordinator: it answers hello in protocol version + 1.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let foreign = rt.spawn({
        let endpoint = endpoint.clone();
        async move {
            let s = session::open(Role::Coordinator, &[endpoint], &[], &Security::Plain)
                .await
                .expect("listens");
            let q = s.declare_queryable(keys::HELLO).await.expect("queryable");
            let _ = ready_tx.send(());
            while let Ok(query) = q.recv_async().await {
                let reply = codec::encode_with(
                    Encoding::Postcard,
                    PROTOCOL_VERSION + 1,
                    &HelloReply::Refused("from the future".into()),
                );
                let _ = query.reply(query.key_expr().clone(), reply).await;
            }
        }
    });
    ready_rx
        .recv_timeout(LIMIT)
        .expect("the foreign coordinator listens");
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(["--connect", &endpoint, "--connect-timeout", "20"])
        .output()
        .expect("runs");
    foreign.abort();
    let msg = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{msg}");
    assert!(
        msg.contains(&format!(
            "the coordinator speaks leap protocol {}, this worker {PROTOCOL_VERSION}",
            PROTOCOL_VERSION + 1
        )),
        "{msg}"
    );
}
