//! leap's dataset format: Parquet shards of demo rows ([`shard`], [`schema`]),
//! LeRobot v3.0 metadata ([`lerobot`]), statistics ([`stats`]) and the manifest
//! that readers trust ([`manifest`]). Everything is written atomically ([`atomic`]).
//! Trajectory datasets (frames of state, action and camera views) in [`trajectory`].
//! [`ravens`] lays demos out as Ravens / CLIPort episodes (pickles, [`pickle`]).

pub mod atomic;
pub mod lerobot;
pub mod manifest;
pub mod pickle;
pub mod ravens;
pub mod schema;
pub mod shard;
pub mod stats;
pub mod trajectory;
pub mod verify;
pub mod video;

use thiserror::Error;

/// Why a dataset file could not be written or read.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// A file operation failed.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    /// Arrow rejected the data.
    #[error(transparent)]
    Arrow(#[from] arrow_schema::ArrowError),
    /// Parquet rejected the data.
    #[error(transparent)]
    Parquet(#[from] parquet::errors::ParquetError),
    /// JSON could not be written.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A file of the dataset cannot be read back as what it should be.
    #[error("{path} is corrupt ({reason}); {advice}")]
    Corrupt {
        /// The file.
        path: String,
        /// What the reader said.
        reason: String,
        /// What to do.
        advice: &'static str,
    },
    /// The folder holds something else.
    #[error("{0}")]
    Invalid(String),
}
