//! leap's stress test of the patch (PATCHED.md): one TLS link written and
//! read at full speed in both directions at once, as zenoh's TX and RX tasks
//! do, while TLS 1.3 key updates cross the traffic (the cipher suite's
//! confidentiality limit is lowered to 16 records, so rustls updates its keys
//! every 16 records each way). A key update arriving is a post-handshake
//! message that `process_new_packets` decodes on the read side: the moment
//! the published crate's shared stream failed a concurrent write with
//! "handshake not complete", or stalled for good (what this test sees of
//! 1.10.2 as published). Run it with `cargo test -p zenoh-link-tls` against
//! a new zenoh-link-tls (copied in with this file) before dropping the patch.

use std::sync::Arc;

use rustls::crypto::CryptoProvider;
use rustls::{CipherSuiteCommon, SupportedCipherSuite, Tls13CipherSuite};
use tokio::net::{TcpListener, TcpStream};
use tokio_rustls::{TlsAcceptor, TlsConnector, TlsStream};
use zenoh_link_commons::{LinkAuthId, LinkUnicastTrait};

use super::LinkUnicastTls;

/// Records sent under one set of traffic keys.
const RECORDS_PER_KEY: u64 = 16;
/// What each side sends: 2,048 full records, so about 128 key updates each way.
const BYTES_EACH_WAY: usize = 32 << 20;
/// One write: a full TLS record's plaintext.
const CHUNK: usize = 16 << 10;
/// How long the traffic may take: about 10 s with the patch on 2 cores.
const STALLED_AFTER: std::time::Duration = std::time::Duration::from_secs(90);

/// The ring provider with TLS 1.3 AES-128-GCM only, its keys good for
/// [`RECORDS_PER_KEY`] records.
fn quick_key_updates() -> Arc<CryptoProvider> {
    let SupportedCipherSuite::Tls13(suite) = rustls::crypto::ring::cipher_suite::TLS13_AES_128_GCM_SHA256
    else {
        unreachable!("a TLS 1.3 suite")
    };
    let quick: &'static Tls13CipherSuite = Box::leak(Box::new(Tls13CipherSuite {
        common: CipherSuiteCommon {
            confidentiality_limit: RECORDS_PER_KEY,
            ..suite.common
        },
        ..*suite
    }));
    let mut provider = rustls::crypto::ring::default_provider();
    provider.cipher_suites = vec![SupportedCipherSuite::Tls13(quick)];
    Arc::new(provider)
}

fn configs() -> (rustls::ServerConfig, rustls::ClientConfig) {
    let provider = quick_key_updates();
    let chain = rustls_pemfile::certs(&mut &include_bytes!("../tests/localhost.pem")[..])
        .collect::<Result<Vec<_>, _>>()
        .expect("the test certificate");
    let key = rustls_pemfile::private_key(&mut &include_bytes!("../tests/localhost.key")[..])
        .expect("the test key")
        .expect("a key");
    let server = rustls::ServerConfig::builder_with_provider(provider.clone())
        .with_protocol_versions(&[&rustls::version::TLS13])
        .expect("TLS 1.3")
        .with_no_client_auth()
        .with_single_cert(chain, key)
        .expect("a server config");
    let mut roots = rustls::RootCertStore::empty();
    for ca in rustls_pemfile::certs(&mut &include_bytes!("../tests/ca.pem")[..]) {
        roots.add(ca.expect("the test CA")).expect("a root");
    }
    let client = rustls::ClientConfig::builder_with_provider(provider)
        .with_protocol_versions(&[&rustls::version::TLS13])
        .expect("TLS 1.3")
        .with_root_certificates(roots)
        .with_no_client_auth();
    (server, client)
}

/// The bytes at `offset` of either direction's stream.
fn pattern(offset: usize, buf: &mut [u8]) {
    for (i, b) in buf.iter_mut().enumerate() {
        *b = ((offset + i) % 251) as u8;
    }
}

/// Sends [`BYTES_EACH_WAY`] on `link` while receiving as much and checking it.
async fn both_ways(link: Arc<LinkUnicastTls>) -> Result<(), String> {
    let writer = {
        let link = link.clone();
        tokio::spawn(async move {
            let mut buf = vec![0u8; CHUNK];
            for offset in (0..BYTES_EACH_WAY).step_by(CHUNK) {
                pattern(offset, &mut buf);
                link.write_all(&buf, None)
                    .await
                    .map_err(|e| format!("write at byte {offset}: {e}"))?;
            }
            Ok::<(), String>(())
        })
    };
    let (mut got, mut want) = (vec![0u8; CHUNK], vec![0u8; CHUNK]);
    for offset in (0..BYTES_EACH_WAY).step_by(CHUNK) {
        link.read_exact(&mut got, None)
            .await
            .map_err(|e| format!("read at byte {offset}: {e}"))?;
        pattern(offset, &mut want);
        if got != want {
            return Err(format!("the bytes read differ at byte {offset}"));
        }
    }
    writer.await.map_err(|e| e.to_string())?
}

#[test]
fn full_duplex_traffic_crosses_key_updates() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(4)
        .enable_all()
        .build()
        .expect("a runtime");
    let result = runtime.block_on(async {
        let (server, client) = configs();
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("an address");
        let acceptor = TlsAcceptor::from(Arc::new(server));
        let accepted = tokio::spawn(async move {
            let (tcp, peer) = listener.accept().await.expect("accept");
            let tls = acceptor.accept(tcp).await.expect("a server handshake");
            (TlsStream::Server(tls), peer)
        });
        let tcp = TcpStream::connect(addr).await.expect("connect");
        let local = tcp.local_addr().expect("an address");
        let name = rustls_pki_types::ServerName::try_from("localhost").expect("a name");
        let client_tls = TlsConnector::from(Arc::new(client))
            .connect(name, tcp)
            .await
            .expect("a client handshake");
        let (server_tls, peer) = accepted.await.expect("the server side");
        let a = Arc::new(LinkUnicastTls::new(
            TlsStream::Client(client_tls),
            local,
            addr,
            LinkAuthId::Tls(None),
            None,
        ));
        let b = Arc::new(LinkUnicastTls::new(
            server_tls,
            addr,
            peer,
            LinkAuthId::Tls(None),
            None,
        ));
        // Both links live until both sides are done: a side that closed on
        // finishing first, with a key update of the other's still unread,
        // reset the connection under the other's last records.
        let traffic = async {
            let (from_a, from_b) = tokio::join!(both_ways(a.clone()), both_ways(b.clone()));
            from_a.and(from_b)
        };
        // The published crate stalls here (a lost wakeup on its shared
        // stream) or fails a write; the patched one takes seconds.
        tokio::time::timeout(STALLED_AFTER, traffic)
            .await
            .unwrap_or_else(|_| Err(format!("no progress within {STALLED_AFTER:?}")))
    });
    result.expect("full-duplex traffic through key updates");
}
