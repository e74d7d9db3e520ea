//! How every message travels: `LEAP` (4 bytes), the protocol version (u32,
//! little endian), a kind byte, then the body. Kind 0 is a message whose body is
//! postcard (serde); kind 1 is a refusal whose body is UTF-8 text, which a peer
//! of any version can read, so both sides of a version mismatch can say why.
//!
//! postcard was chosen over JSON with the dispatch benchmark
//! (`cargo bench -p leap-protocol --bench encoding`, docs/BENCHMARKS.md): a
//! batch of 64 assignments encodes and decodes several times faster, and shard
//! bytes travel as they are instead of as JSON arrays of numbers.

use serde::Serialize;
use serde::de::DeserializeOwned;
use thiserror::Error;

use crate::PROTOCOL_VERSION;

const MAGIC: &[u8; 4] = b"LEAP";
const HEADER: usize = 9;
const KIND_MESSAGE: u8 = 0;
const KIND_REFUSAL: u8 = 1;

/// A body encoding (the protocol uses [`Encoding::Postcard`]; JSON is kept for
/// the benchmark that chose it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// postcard: compact, serde-driven, not self-describing.
    Postcard,
    /// serde_json.
    Json,
}

/// Why bytes are not a message of ours.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum DecodeError {
    /// No `LEAP` header: something else wrote on our key.
    #[error("not a leap message ({0} bytes without the LEAP header)")]
    NotLeap(usize),
    /// The peer speaks another protocol version.
    #[error(
        "the peer speaks leap protocol {theirs}, this side {ours}; run the same leap version on both"
    )]
    Version {
        /// The peer's version.
        theirs: u32,
        /// Ours.
        ours: u32,
    },
    /// The peer refused, saying why.
    #[error("refused: {0}")]
    Refused(String),
    /// The header is ours but the body does not decode.
    #[error("a malformed message body: {0}")]
    Body(String),
}

fn header(version: u32, kind: u8) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&version.to_le_bytes());
    out.push(kind);
    out
}

/// Encodes `message` in the protocol's encoding and version.
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    encode_with(Encoding::Postcard, PROTOCOL_VERSION, message)
}

/// Encodes `message` with another encoding or version (benchmarks, tests).
pub fn encode_with<T: Serialize>(encoding: Encoding, version: u32, message: &T) -> Vec<u8> {
    let mut out = header(version, KIND_MESSAGE);
    // Serialising our own types into a Vec cannot fail.
    match encoding {
        Encoding::Postcard => {
            if let Ok(body) = postcard::to_extend(message, out) {
                return body;
            }
            header(version, KIND_MESSAGE)
        }
        Encoding::Json => {
            let _ = serde_json::to_writer(&mut out, message);
            out
        }
    }
}

/// A refusal any version can read: why this side will not talk.
pub fn refusal(reason: &str) -> Vec<u8> {
    let mut out = header(PROTOCOL_VERSION, KIND_REFUSAL);
    out.extend_from_slice(reason.as_bytes());
    out
}

/// Decodes a message of ours, or says what the bytes are instead.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    decode_with(Encoding::Postcard, bytes)
}

/// Decodes with another encoding (benchmarks).
pub fn decode_with<T: DeserializeOwned>(
    encoding: Encoding,
    bytes: &[u8],
) -> Result<T, DecodeError> {
    if bytes.len() < HEADER || &bytes[..4] != MAGIC {
        return Err(DecodeError::NotLeap(bytes.len()));
    }
    let version = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
    let kind = bytes[8];
    let body = &bytes[HEADER..];
    if kind == KIND_REFUSAL {
        return Err(DecodeError::Refused(
            String::from_utf8_lossy(body).into_owned(),
        ));
    }
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version {
            theirs: version,
            ours: PROTOCOL_VERSION,
        });
    }
    if kind != KIND_MESSAGE {
        return Err(DecodeError::Body(format!("unknown message kind {kind}")));
    }
    match encoding {
        Encoding::Postcard => {
            postcard::from_bytes(body).map_err(|e| DecodeError::Body(e.to_string()))
        }
        Encoding::Json => {
            serde_json::from_slice(body).map_err(|e| DecodeError::Body(e.to_string()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{Claim, ClaimReply};

    #[test]
    fn messages_round_trip_in_both_encodings() {
        let claim = Claim {
            worker: 7,
            max: 3,
            wait_ms: 1000,
        };
        for encoding in [Encoding::Postcard, Encoding::Json] {
            let bytes = encode_with(encoding, PROTOCOL_VERSION, &claim);
            assert_eq!(decode_with::<Claim>(encoding, &bytes), Ok(claim.clone()));
        }
    }

    #[test]
    fn foreign_bytes_versions_and_refusals_are_told_apart() {
        assert_eq!(
            decode::<Claim>(b"{\"worker\": 1}"),
            Err(DecodeError::NotLeap(13))
        );
        let future = encode_with(
            Encoding::Postcard,
            PROTOCOL_VERSION + 1,
            &ClaimReply::Nothing,
        );
        assert_eq!(
            decode::<ClaimReply>(&future),
            Err(DecodeError::Version {
                theirs: PROTOCOL_VERSION + 1,
                ours: PROTOCOL_VERSION
            })
        );
        let no = refusal("wrong build");
        assert_eq!(
            decode::<ClaimReply>(&no),
            Err(DecodeError::Refused("wrong build".into()))
        );
        let mut junk = encode(&ClaimReply::Nothing);
        junk.truncate(HEADER);
        junk.push(200);
        assert!(matches!(
            decode::<ClaimReply>(&junk),
            Err(DecodeError::Body(_))
        ));
    }
}
