//! Opening a Zenoh session the way leap needs it: multicast scouting off (it
//! cross-talks between parallel builds and fails in CI), explicit endpoints,
//! quick reconnects so workers find a restarted coordinator within a second;
//! mutual TLS and access control where [`Security`] asks for them.

use thiserror::Error;

use crate::security::Security;

/// Why a session could not be opened.
#[derive(Debug, Error)]
pub enum SessionError {
    /// An endpoint that Zenoh does not parse.
    #[error(
        "`{endpoint}` is not a Zenoh endpoint ({reason}); write it as tcp/HOST:PORT, or tls/HOST:PORT with --tls"
    )]
    Endpoint {
        /// As given.
        endpoint: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// A clear-text endpoint with TLS, or a TLS one without.
    #[error("`{endpoint}`: {reason}")]
    Transport {
        /// As given.
        endpoint: String,
        /// What does not fit.
        reason: String,
    },
    /// Zenoh refused to open (a port in use, nothing listening).
    #[error("{0}")]
    Open(String),
}

impl SessionError {
    /// Whether the endpoint as written is wrong, so trying again cannot help.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            SessionError::Endpoint { .. } | SessionError::Transport { .. }
        )
    }
}

/// How this process joins the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// A peer that listens (and may also connect to a `zenohd` router).
    Coordinator,
    /// A client of one coordinator or router.
    Worker,
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".into())
}

/// The Zenoh configuration for `role` with these endpoints and `security`.
pub fn config(
    role: Role,
    listen: &[String],
    connect: &[String],
    security: &Security,
) -> Result<zenoh::Config, SessionError> {
    for endpoint in listen.iter().chain(connect) {
        check_endpoint(endpoint)?;
        check_transport(endpoint, security)?;
    }
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: &str| {
        c.insert_json5(key, value)
            .map_err(|e| SessionError::Open(format!("zenoh config {key}: {e}")))
    };
    let mode = match role {
        Role::Coordinator => "\"peer\"",
        Role::Worker => "\"client\"",
    };
    set(&mut c, "mode", mode)?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "listen/endpoints", &json_list(listen))?;
    set(&mut c, "connect/endpoints", &json_list(connect))?;
    if role == Role::Coordinator && !connect.is_empty() {
        // A router that cannot be reached is an error within 10 s, not a silent wait.
        set(&mut c, "connect/timeout_ms", "10000")?;
        set(&mut c, "connect/exit_on_failure", "true")?;
    }
    // Reconnect soon after a coordinator restarts; callers bound the first connect.
    set(
        &mut c,
        "connect/retry",
        "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }",
    )?;
    for (key, value) in security.zenoh_entries() {
        set(&mut c, key, &value.to_string())?;
    }
    Ok(c)
}

/// With TLS every endpoint is `tls/`: one plain endpoint beside them would let
/// anyone in unauthenticated; without TLS there are no certificates to show.
fn check_transport(endpoint: &str, security: &Security) -> Result<(), SessionError> {
    let tls = endpoint.starts_with("tls/");
    let reason = match (security.is_tls(), tls) {
        (true, false) => "with --tls every endpoint is tls/HOST:PORT",
        (false, true) => {
            "a tls/ endpoint needs --tls FOLDER (an identity from `coordinator certs issue`)"
        }
        _ => return Ok(()),
    };
    Err(SessionError::Transport {
        endpoint: endpoint.to_string(),
        reason: reason.into(),
    })
}

/// Zenoh parses endpoints leniently and fails only when it dials them; catch
/// a bad port or a missing host at once.
fn check_endpoint(endpoint: &str) -> Result<(), SessionError> {
    let bad = |reason: String| SessionError::Endpoint {
        endpoint: endpoint.to_string(),
        reason,
    };
    endpoint
        .parse::<zenoh::config::EndPoint>()
        .map_err(|e| bad(e.to_string()))?;
    if let Some(hostport) = host_port(endpoint) {
        let (host, port) = hostport
            .rsplit_once(':')
            .ok_or_else(|| bad("no port".into()))?;
        if host.is_empty() {
            return Err(bad("no host".into()));
        }
        port.parse::<u16>()
            .map_err(|_| bad(format!("`{port}` is not a port number")))?;
    }
    Ok(())
}

/// The `HOST:PORT` of a `tcp/` or `tls/` endpoint, without its options.
fn host_port(endpoint: &str) -> Option<&str> {
    let address = endpoint.split(['?', '#']).next().unwrap_or(endpoint);
    address
        .strip_prefix("tcp/")
        .or_else(|| address.strip_prefix("tls/"))
}

/// The port of a `tcp/` or `tls/HOST:PORT` endpoint.
pub fn port_of(endpoint: &str) -> Option<u16> {
    host_port(endpoint)?.rsplit_once(':')?.1.parse().ok()
}

/// Whether `endpoint` (`tcp/` or `tls/HOST:PORT`) can be reached from this
/// machine only.
pub fn is_loopback(endpoint: &str) -> bool {
    let Some(hostport) = host_port(endpoint) else {
        return false;
    };
    let host = hostport
        .rsplit_once(':')
        .map_or(hostport, |(h, _)| h)
        .trim_start_matches('[')
        .trim_end_matches(']');
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Opens a session with [`config`].
pub async fn open(
    role: Role,
    listen: &[String],
    connect: &[String],
    security: &Security,
) -> Result<zenoh::Session, SessionError> {
    let c = config(role, listen, connect, security)?;
    zenoh::open(c)
        .await
        .map_err(|e| SessionError::Open(crate::logging::without_locations(&e.to_string())))
}

/// A free TCP port on 127.0.0.1, for the embedded default's loopback endpoint.
pub fn free_loopback_endpoint() -> std::io::Result<String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", listener.local_addr()?.port()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_before_dialling() {
        assert!(check_endpoint("tcp/127.0.0.1:7447").is_ok());
        assert!(check_endpoint("tcp/[::1]:7447").is_ok());
        assert!(check_endpoint("tcp/router.example:7447").is_ok());
        assert!(check_endpoint("tls/node1:7447").is_ok());
        for bad in [
            "tcp/host:port",
            "tcp/:7447",
            "tcp/host",
            "tls/host",
            "nonsense",
        ] {
            assert!(check_endpoint(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn ports_are_read_from_endpoints() {
        assert_eq!(port_of("tcp/127.0.0.1:7447"), Some(7447));
        assert_eq!(port_of("tls/[::1]:1?x=y"), Some(1));
        assert_eq!(port_of("udp/127.0.0.1:7447"), None);
        assert_eq!(port_of("tcp/localhost"), None);
    }

    #[test]
    fn loopback_is_told_from_the_network() {
        for e in [
            "tcp/127.0.0.1:7447",
            "tcp/127.8.0.1:1",
            "tls/[::1]:7447",
            "tcp/localhost:1",
        ] {
            assert!(is_loopback(e), "{e}");
        }
        for e in [
            "tcp/0.0.0.0:7447",
            "tcp/10.0.0.1:7447",
            "tls/[::]:1",
            "tcp/node1:7447",
        ] {
            assert!(!is_loopback(e), "{e}");
        }
    }

    #[test]
    fn plain_and_tls_endpoints_do_not_mix() {
        let plain = Security::Plain;
        assert!(config(Role::Worker, &[], &["tls/h:1".into()], &plain).is_err());
        assert!(config(Role::Worker, &[], &["tcp/h:1".into()], &plain).is_ok());
    }
}
