//! Trajectory shards: one row per frame, the robot's state and the expert's
//! action as vectors, the three camera views as PNG images, and LeRobot's
//! index columns; one Parquet row group per episode (what lerobot's
//! `aggregate` expects of a data file).
//!
//! A worker cannot know how many frames the episodes before its shard hold,
//! so it writes its shard with episode and frame indices counted from its
//! own start ([`encode`]); the coordinator renumbers them into the dataset's
//! data files once every shard is in ([`reindex`]), leaving out failed
//! episodes when the job file says so.

use std::collections::HashMap;
use std::sync::Arc;

use arrow_array::builder::{
    BinaryBuilder, FixedSizeListBuilder, Float32Builder, Int64Builder, StringBuilder, StructBuilder,
};
use arrow_array::{Array, ArrayRef, BooleanArray, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

use leap_common::robot::{ACTION_LEN, ACTION_NAMES, STATE_LEN, STATE_NAMES};

use crate::DatasetError;
use crate::schema::{CAMERAS, CameraImages, dtype_name};

/// Where a worker's trajectory shard `file_index` is kept in the dataset
/// folder: `.leap/frames/chunk-XXX/file-YYY.parquet` (its renumbered copy is
/// `data/chunk-XXX/file-YYY.parquet`).
pub fn shard_path(file_index: u64) -> String {
    format!(
        ".leap/frames/{}",
        crate::lerobot::data_path(file_index).trim_start_matches("data/")
    )
}

/// One frame of a trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRow {
    /// The three views (`front`, `left`, `right`), PNGs; depth empty when
    /// the dataset records none.
    pub cameras: Vec<CameraImages>,
    /// `observation.state` ([`STATE_NAMES`]).
    pub state: [f32; STATE_LEN],
    /// `action` ([`ACTION_NAMES`]): the next frame's joints and suction.
    pub action: [f32; ACTION_LEN],
    /// Seconds since the episode's first frame (`frame_index / fps`).
    pub timestamp: f32,
    /// Frame within the episode.
    pub frame_index: i64,
    /// Episode (in a worker's shard: counted from the shard's first).
    pub episode_index: i64,
    /// Frame in the dataset (in a worker's shard: counted from its first).
    pub index: i64,
    /// Index into `meta/tasks.parquet` (the goal).
    pub task_index: i64,
}

/// Image column names: per camera the colour view, then (with `depth`) the depth.
pub fn image_columns(depth: bool) -> Vec<String> {
    let mut cols = Vec::new();
    for c in CAMERAS {
        cols.push(format!("observation.images.{c}"));
        if depth {
            cols.push(format!("observation.depth.{c}"));
        }
    }
    cols
}

/// Index columns with their Arrow types, after the images and the two vectors.
const INDICES: [(&str, DataType); 5] = [
    ("timestamp", DataType::Float32),
    ("frame_index", DataType::Int64),
    ("episode_index", DataType::Int64),
    ("index", DataType::Int64),
    ("task_index", DataType::Int64),
];

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

fn vector(len: usize) -> DataType {
    DataType::FixedSizeList(
        Arc::new(Field::new("item", DataType::Float32, true)),
        len as i32,
    )
}

/// LeRobot v3.0 `features` of a trajectory dataset's `meta/info.json`;
/// `resolution` is `[width, height]`.
pub fn lerobot_features(resolution: [u32; 2], depth: bool) -> Value {
    let [w, h] = resolution;
    let mut f = serde_json::Map::new();
    for col in image_columns(depth) {
        let mut feature = json!({"dtype": "image", "names": ["height", "width", "channels"]});
        if col.contains("depth") {
            feature["shape"] = json!([h, w, 1]);
            feature["info"] = json!({"is_depth_map": true, "depth_unit": "mm"});
        } else {
            feature["shape"] = json!([h, w, 3]);
        }
        f.insert(col, feature);
    }
    f.insert(
        "observation.state".into(),
        json!({"dtype": "float32", "shape": [STATE_LEN], "names": STATE_NAMES}),
    );
    f.insert(
        "action".into(),
        json!({"dtype": "float32", "shape": [ACTION_LEN], "names": ACTION_NAMES}),
    );
    for (name, ty) in &INDICES {
        f.insert(
            (*name).into(),
            json!({"dtype": dtype_name(ty), "shape": [1], "names": null}),
        );
    }
    Value::Object(f)
}

/// HF `datasets` features, under the `huggingface` schema metadata key.
fn hf_features(depth: bool) -> Value {
    let mut f = serde_json::Map::new();
    for col in image_columns(depth) {
        f.insert(col, json!({"_type": "Image"}));
    }
    for (name, len) in [("observation.state", STATE_LEN), ("action", ACTION_LEN)] {
        f.insert(
            name.into(),
            json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": len, "_type": "Sequence"}),
        );
    }
    for (name, ty) in &INDICES {
        f.insert(
            (*name).into(),
            json!({"dtype": dtype_name(ty), "_type": "Value"}),
        );
    }
    json!({"info": {"features": f}})
}

/// The Arrow schema of a trajectory data file.
pub fn schema(depth: bool) -> Arc<Schema> {
    let mut fields: Vec<Field> = image_columns(depth)
        .into_iter()
        .map(|c| Field::new(c, DataType::Struct(image_fields()), true))
        .collect();
    fields.push(Field::new("observation.state", vector(STATE_LEN), false));
    fields.push(Field::new("action", vector(ACTION_LEN), false));
    for (name, ty) in INDICES {
        fields.push(Field::new(name, ty, false));
    }
    let metadata: HashMap<String, String> =
        [("huggingface".to_string(), hf_features(depth).to_string())].into();
    Arc::new(Schema::new(fields).with_metadata(metadata))
}

/// The record batch of `rows`.
pub fn record_batch(rows: &[FrameRow], depth: bool) -> Result<RecordBatch, DatasetError> {
    let mut columns: Vec<ArrayRef> = Vec::new();
    for c in CAMERAS {
        let camera = |r: &'_ FrameRow| r.cameras.iter().find(|v| v.name == c).cloned();
        let kinds: &[bool] = if depth { &[false, true] } else { &[false] };
        for &is_depth in kinds {
            let mut b = StructBuilder::new(
                image_fields(),
                vec![
                    Box::new(BinaryBuilder::new()),
                    Box::new(StringBuilder::new()),
                ],
            );
            for r in rows {
                let view = camera(r);
                let png = view.as_ref().map_or(&[][..], |v| {
                    if is_depth {
                        v.depth_png.as_slice()
                    } else {
                        v.rgb_png.as_slice()
                    }
                });
                if let Some(f) = b.field_builder::<BinaryBuilder>(0) {
                    f.append_value(png);
                }
                if let Some(f) = b.field_builder::<StringBuilder>(1) {
                    f.append_null();
                }
                b.append(true);
            }
            columns.push(Arc::new(b.finish()));
        }
    }
    let mut state = FixedSizeListBuilder::new(Float32Builder::new(), STATE_LEN as i32);
    let mut action = FixedSizeListBuilder::new(Float32Builder::new(), ACTION_LEN as i32);
    for r in rows {
        state.values().append_slice(&r.state);
        state.append(true);
        action.values().append_slice(&r.action);
        action.append(true);
    }
    columns.push(Arc::new(state.finish()));
    columns.push(Arc::new(action.finish()));
    let mut timestamp = Float32Builder::new();
    rows.iter()
        .for_each(|r| timestamp.append_value(r.timestamp));
    columns.push(Arc::new(timestamp.finish()));
    let int = |f: &dyn Fn(&FrameRow) -> i64| -> ArrayRef {
        let mut b = Int64Builder::new();
        rows.iter().for_each(|r| b.append_value(f(r)));
        Arc::new(b.finish())
    };
    columns.push(int(&|r| r.frame_index));
    columns.push(int(&|r| r.episode_index));
    columns.push(int(&|r| r.index));
    columns.push(int(&|r| r.task_index));
    Ok(RecordBatch::try_new(schema(depth), columns)?)
}

fn properties() -> Result<WriterProperties, DatasetError> {
    Ok(WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3)?))
        .set_created_by("leap".to_string())
        .build())
}

/// Writes `batch` with one row group per run of equal `episode_index`.
fn write_by_episode(batch: &RecordBatch) -> Result<Vec<u8>, DatasetError> {
    let episodes = episode_column(batch)?;
    let mut out = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut out, batch.schema(), Some(properties()?))?;
    let mut start = 0;
    while start < batch.num_rows() {
        let e = episodes.value(start);
        let mut end = start + 1;
        while end < batch.num_rows() && episodes.value(end) == e {
            end += 1;
        }
        writer.write(&batch.slice(start, end - start))?;
        writer.flush()?;
        start = end;
    }
    writer.close()?;
    Ok(out)
}

fn episode_column(batch: &RecordBatch) -> Result<Int64Array, DatasetError> {
    let column = batch
        .column_by_name("episode_index")
        .and_then(|c| c.as_any().downcast_ref::<Int64Array>())
        .ok_or_else(|| DatasetError::Invalid("a trajectory shard has no episode_index".into()))?;
    Ok(column.clone())
}

/// A worker's shard: `rows` (episodes in order, their frames in order) as
/// zstd Parquet, one row group per episode.
pub fn encode(rows: &[FrameRow], depth: bool) -> Result<Vec<u8>, DatasetError> {
    write_by_episode(&record_batch(rows, depth)?)
}

/// What [`reindex`] made of a shard.
#[derive(Debug)]
pub struct Reindexed {
    /// The data file's bytes.
    pub bytes: Vec<u8>,
    /// Frames it holds.
    pub rows: u64,
}

/// A worker's shard as a dataset data file: its `k`-th episode becomes
/// episode `episodes[k]` (`None`: left out), and its kept frames are numbered
/// from `first_index` on. Every other byte of every row is kept.
pub fn reindex(
    shard: &[u8],
    episodes: &[Option<i64>],
    first_index: i64,
) -> Result<Reindexed, DatasetError> {
    let reader =
        ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::copy_from_slice(shard))?.build()?;
    let mut batches = Vec::new();
    for b in reader {
        batches.push(b?);
    }
    let Some(first) = batches.first() else {
        return Err(DatasetError::Invalid(
            "a trajectory shard holds no rows".into(),
        ));
    };
    let schema = first.schema();
    let batch = arrow_select::concat::concat_batches(&schema, &batches)?;
    let local = episode_column(&batch)?;
    let mut keep = Vec::with_capacity(batch.num_rows());
    let mut new_episode = Int64Builder::new();
    let mut new_index = Int64Builder::new();
    let mut next = first_index;
    for row in 0..batch.num_rows() {
        let k = usize::try_from(local.value(row))
            .map_err(|_| DatasetError::Invalid("a negative episode in a shard".into()))?;
        let target = *episodes.get(k).ok_or_else(|| {
            DatasetError::Invalid(format!(
                "the shard holds episode {k}, its report {} episodes",
                episodes.len()
            ))
        })?;
        keep.push(target.is_some());
        if let Some(e) = target {
            new_episode.append_value(e);
            new_index.append_value(next);
            next += 1;
        }
    }
    let kept = arrow_select::filter::filter_record_batch(&batch, &BooleanArray::from(keep))?;
    let mut columns = kept.columns().to_vec();
    let position = |name: &str| {
        schema
            .index_of(name)
            .map_err(|_| DatasetError::Invalid(format!("a trajectory shard has no {name}")))
    };
    columns[position("episode_index")?] = Arc::new(new_episode.finish());
    columns[position("index")?] = Arc::new(new_index.finish());
    let rows = kept.num_rows() as u64;
    let batch = RecordBatch::try_new(schema.clone(), columns)?;
    let bytes = if rows == 0 {
        let mut out = Vec::new();
        let writer = ArrowWriter::try_new(&mut out, schema, Some(properties()?))?;
        writer.close()?;
        out
    } else {
        write_by_episode(&batch)?
    };
    Ok(Reindexed { bytes, rows })
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::cast::AsArray;

    fn rows(episodes: &[usize]) -> Vec<FrameRow> {
        let mut out = Vec::new();
        let mut index = 0;
        for (e, &n) in episodes.iter().enumerate() {
            for f in 0..n {
                out.push(FrameRow {
                    cameras: CAMERAS
                        .iter()
                        .map(|c| CameraImages {
                            name: (*c).into(),
                            rgb_png: vec![e as u8, f as u8],
                            depth_png: vec![9],
                        })
                        .collect(),
                    state: [f as f32; STATE_LEN],
                    action: [e as f32; ACTION_LEN],
                    timestamp: f as f32 / 10.0,
                    frame_index: f as i64,
                    episode_index: e as i64,
                    index,
                    task_index: 3,
                });
                index += 1;
            }
        }
        out
    }

    fn read(bytes: &[u8]) -> (RecordBatch, usize) {
        let builder =
            ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::copy_from_slice(bytes))
                .expect("parquet");
        let groups = builder.metadata().num_row_groups();
        let schema = builder.schema().clone();
        let batches: Vec<RecordBatch> = builder
            .build()
            .expect("reader")
            .map(|b| b.expect("batch"))
            .collect();
        (
            arrow_select::concat::concat_batches(&schema, &batches).expect("concat"),
            groups,
        )
    }

    fn ints(batch: &RecordBatch, name: &str) -> Vec<i64> {
        batch
            .column_by_name(name)
            .expect("column")
            .as_primitive::<arrow_array::types::Int64Type>()
            .values()
            .to_vec()
    }

    #[test]
    fn a_shard_has_one_row_group_per_episode() {
        let bytes = encode(&rows(&[3, 1, 2]), true).expect("encodes");
        let (batch, groups) = read(&bytes);
        assert_eq!(groups, 3);
        assert_eq!(batch.num_rows(), 6);
        assert_eq!(ints(&batch, "episode_index"), [0, 0, 0, 1, 2, 2]);
    }

    #[test]
    fn reindexing_numbers_kept_frames_from_the_offset_and_drops_the_rest() {
        let bytes = encode(&rows(&[3, 1, 2]), false).expect("encodes");
        let out = reindex(&bytes, &[Some(10), None, Some(11)], 100).expect("reindexes");
        assert_eq!(out.rows, 5);
        let (batch, groups) = read(&out.bytes);
        assert_eq!(groups, 2);
        assert_eq!(ints(&batch, "episode_index"), [10, 10, 10, 11, 11]);
        assert_eq!(ints(&batch, "index"), [100, 101, 102, 103, 104]);
        assert_eq!(ints(&batch, "frame_index"), [0, 1, 2, 0, 1]);
        assert_eq!(ints(&batch, "task_index"), [3; 5]);
        // The images of the third episode stayed with it.
        let images = batch
            .column_by_name("observation.images.front")
            .expect("front")
            .as_struct()
            .column(0)
            .as_binary::<i32>()
            .value(3)
            .to_vec();
        assert_eq!(images, vec![2, 0]);
        assert_eq!(
            out.bytes,
            reindex(&bytes, &[Some(10), None, Some(11)], 100)
                .expect("again")
                .bytes
        );
    }

    #[test]
    fn an_episode_the_report_does_not_know_is_refused() {
        let bytes = encode(&rows(&[1, 1]), false).expect("encodes");
        let err = reindex(&bytes, &[Some(0)], 0).expect_err("refused");
        assert!(err.to_string().contains("episode 1"), "{err}");
    }

    #[test]
    fn features_name_every_vector_component() {
        let f = lerobot_features([256, 192], true);
        assert_eq!(
            f["observation.state"]["names"].as_array().map(Vec::len),
            Some(STATE_LEN)
        );
        assert_eq!(
            f["action"]["names"].as_array().map(Vec::len),
            Some(ACTION_LEN)
        );
        assert_eq!(f["observation.images.left"]["shape"], json!([192, 256, 3]));
        assert_eq!(f["observation.depth.left"]["shape"], json!([192, 256, 1]));
        assert!(
            lerobot_features([256, 192], false)
                .get("observation.depth.front")
                .is_none()
        );
    }
}
