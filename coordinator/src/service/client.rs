//! The client side of the control plane: one request to a service, one reply.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::control::{Control, ControlReply};
use leap_protocol::keys;
use leap_protocol::rpc;
use leap_protocol::security::{self, Security};
use leap_protocol::session::{self, Role};

use crate::service::local_credential;

/// Where a service listens unless `--to` says otherwise.
pub const DEFAULT_SERVICE: &str = "tcp/127.0.0.1:7447";

/// How long one request waits for its answer: a refused one (access control
/// drops it without a word) costs this before the client says so.
const ANSWER_WITHIN: Duration = Duration::from_secs(15);

/// A service to ask, and who asks.
#[derive(Clone, Debug)]
pub struct ServiceClient {
    /// Its endpoint.
    pub to: String,
    security: Security,
    /// The name changes are sent under: the certificate's with TLS (which the
    /// service's access control holds it to), else the login name (unverified).
    caller: String,
}

impl ServiceClient {
    /// The service at `to`, asked as the identity in `tls` if given.
    pub fn new(to: &str, tls: Option<&Path>) -> anyhow::Result<ServiceClient> {
        let security = Security::connecting(tls)?;
        let caller = security.name().map_or_else(login_name, str::to_string);
        Ok(ServiceClient {
            to: to.to_string(),
            security,
            caller,
        })
    }
}

/// This process's user, as a name a key may carry.
fn login_name() -> String {
    std::env::var("USER")
        .ok()
        .filter(|u| security::check_name(u).is_ok())
        .unwrap_or_else(|| {
            use std::os::unix::fs::MetadataExt;
            let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
            format!("uid-{uid}")
        })
}

/// Sends `control` to `service`; a refusal is an error carrying its reason.
pub fn request(service: &ServiceClient, control: &Control) -> anyhow::Result<ControlReply> {
    let to = service.to.as_str();
    let key = if control.changes() {
        keys::control_operate(&service.caller)
    } else {
        keys::CONTROL_READ.to_string()
    };
    let runtime = rpc::runtime().context("cannot start the async runtime")?;
    runtime.block_on(async {
        let connect = [to.to_string()];
        let deadline = Instant::now() + Duration::from_secs(10);
        let session = match rpc::open_retrying(
            Role::Worker,
            &connect,
            &service.security,
            deadline,
            Duration::from_millis(200),
        )
        .await
        {
            Ok(s) => s,
            Err(e) if e.is_usage() => return Err(e.into()),
            Err(e) => bail!(
                "no coordinator service answers at {to} ({e}); start one with `coordinator serve --listen {to} --state DIR`, or pass --to"
            ),
        };
        // A loopback service in clear text takes changes from its user's
        // clients only: they present the credential it wrote for them.
        let credential = (control.changes() && !service.security.is_tls() && session::is_loopback(to))
            .then(|| session::port_of(to).and_then(local_credential::presented))
            .flatten();
        let who = (service.security.is_tls(), service.caller.as_str());
        let result = ask(&session, to, &key, control, credential, deadline, who).await;
        let _ = session.close().await;
        result
    })
}

async fn ask(
    session: &zenoh::Session,
    to: &str,
    key: &str,
    control: &Control,
    credential: Option<Vec<u8>>,
    deadline: Instant,
    (secured, caller): (bool, &str),
) -> anyhow::Result<ControlReply> {
    let payload = codec::encode(control);
    let answer = rpc::ask_until(
        session,
        key,
        &payload,
        credential.as_deref(),
        ANSWER_WITHIN,
        deadline,
    )
    .await;
    match answer {
        Ok(bytes) => match codec::decode::<ControlReply>(&bytes) {
            Ok(ControlReply::Refused(why)) => bail!("{why}"),
            Ok(reply) => Ok(reply),
            Err(DecodeError::Refused(why)) => bail!("{why}"),
            Err(e) => Err(e).context("an unreadable answer from the service"),
        },
        Err(rpc::AskError::Send(why)) => bail!("{why}"),
        Err(rpc::AskError::Unanswered(_)) if secured => bail!(
            "connected to {to}, but nothing answered {}: either no `coordinator serve` runs there, or its roster does not let {caller} do this (status, logs and schedule list take a client or operator; submit, cancel and schedule changes an operator)",
            control.name()
        ),
        Err(rpc::AskError::Unanswered(_)) => bail!(
            "connected to {to}, but no coordinator service answered; is `coordinator serve` running there (a `coordinator submit --listen` build does not take requests)?"
        ),
    }
}
