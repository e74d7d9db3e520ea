//! The protocol between a coordinator and its workers, in one place both sides
//! depend on: the messages ([`messages`]), how they travel ([`codec`]: a magic
//! number and the protocol version before every body), the key expressions
//! they travel on ([`keys`], under a [`build_id::BuildId`]) and how a Zenoh session is opened ([`session`]), with
//! mutual TLS and access control by role ([`security`]).
//! The service's control plane ([`control`]: submit, status, cancel, logs,
//! schedules) travels the same way. `docs/protocol.md` describes the conversation.
//!
//! The protocol is pull-based: workers ask for jobs in batches sized to their
//! free slots, hold each under a lease they renew, and send each finished job's
//! output and report back; the coordinator checks, commits and acknowledges.

pub mod build_id;
pub mod codec;
pub mod control;
pub mod keys;
pub mod logging;
pub mod messages;
pub mod rpc;
pub mod security;
pub mod session;

#[cfg(test)]
mod round_trip;

/// The protocol version; both sides refuse a peer of another one, saying why.
pub const PROTOCOL_VERSION: u32 = 9;

/// This build of leap (`CARGO_PKG_VERSION`), reported in hellos.
pub const LEAP_VERSION: &str = env!("CARGO_PKG_VERSION");
