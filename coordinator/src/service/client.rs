//! The client side of the control plane: one request to a service, one reply.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use leap_protocol::codec::{self, DecodeError};
use leap_protocol::control::{Control, ControlReply};
use leap_protocol::keys;
use leap_protocol::rpc;
use leap_protocol::session::{self, Role};

/// Where a service listens unless `--to` says otherwise.
pub const DEFAULT_SERVICE: &str = "tcp/127.0.0.1:7447";

/// Sends `control` to the service at `to`; a refusal is an error carrying its reason.
pub fn request(to: &str, control: &Control) -> anyhow::Result<ControlReply> {
    let runtime = rpc::runtime().context("cannot start the async runtime")?;
    runtime.block_on(async {
        let connect = [to.to_string()];
        let deadline = Instant::now() + Duration::from_secs(10);
        let session = match rpc::open_retrying(Role::Worker, &connect, deadline, Duration::from_millis(200)).await {
            Ok(s) => s,
            Err(e @ session::SessionError::Endpoint { .. }) => return Err(e.into()),
            Err(e) => bail!(
                "no coordinator service answers at {to} ({e}); start one with `coordinator serve --listen {to} --state DIR`, or pass --to"
            ),
        };
        let result = ask(&session, to, control, deadline).await;
        let _ = session.close().await;
        result
    })
}

async fn ask(
    session: &zenoh::Session,
    to: &str,
    control: &Control,
    deadline: Instant,
) -> anyhow::Result<ControlReply> {
    let payload = codec::encode(control);
    loop {
        // Right after connecting, routes may not exist yet: no reply means ask again.
        let reply = rpc::ask(
            session,
            keys::CONTROL,
            payload.clone(),
            Duration::from_secs(60),
        )
        .await
        .map_err(anyhow::Error::msg)?;
        if let Some(bytes) = reply {
            return match codec::decode::<ControlReply>(&bytes) {
                Ok(ControlReply::Refused(why)) => bail!("{why}"),
                Ok(reply) => Ok(reply),
                Err(DecodeError::Refused(why)) => bail!("{why}"),
                Err(e) => Err(e).context("an unreadable answer from the service"),
            };
        }
        if Instant::now() >= deadline {
            bail!(
                "connected to {to}, but no coordinator service answered; is `coordinator serve` running there (a `coordinator submit --listen` build does not take requests)?"
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
