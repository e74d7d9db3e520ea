//! The shard writer: demo rows -> the bytes of one zstd Parquet file (the
//! coordinator writes them into the dataset, atomically, after checking them).

use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::DatasetError;
use crate::schema::{DemoRow, record_batch};

/// What a written shard holds, as the manifest lists it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// Path relative to the dataset folder.
    pub path: String,
    /// Rows (demos).
    pub rows: u64,
    /// File size.
    pub bytes: u64,
    /// SHA-256 of the file, hex.
    pub sha256: String,
}

/// Writes Parquet shards of demo rows.
pub struct ShardWriter {
    cameras: bool,
}

impl ShardWriter {
    /// A writer for rows with (or without) camera columns.
    pub fn new(cameras: bool) -> ShardWriter {
        ShardWriter { cameras }
    }

    /// Encodes `rows` as Parquet (zstd, one row group) in memory.
    pub fn encode(&self, rows: &[DemoRow]) -> Result<Vec<u8>, DatasetError> {
        let batch = record_batch(rows, self.cameras)?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3)?))
            .set_created_by("leap".to_string())
            .build();
        let mut out = Vec::new();
        let mut writer = ArrowWriter::try_new(&mut out, batch.schema(), Some(props))?;
        writer.write(&batch)?;
        writer.close()?;
        Ok(out)
    }
}

/// SHA-256 of bytes, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The top-level columns of a shard named in `names`, as a projection: a
/// reader that needs a few scalars leaves the images on disk.
pub fn only_columns<T>(
    builder: &parquet::arrow::arrow_reader::ArrowReaderBuilder<T>,
    names: &[&str],
) -> parquet::arrow::ProjectionMask {
    let roots = builder
        .schema()
        .fields()
        .iter()
        .enumerate()
        .filter(|(_, f)| names.contains(&f.name().as_str()))
        .map(|(i, _)| i);
    parquet::arrow::ProjectionMask::roots(builder.parquet_schema(), roots)
}
