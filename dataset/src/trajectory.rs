//! Trajectory shards: one row per frame, the robot's state and the expert's
//! action as vectors, the three camera views (as PNG images, or as the H.264
//! access units of their videos), and LeRobot's index columns; one Parquet
//! row group per episode (what lerobot's `aggregate` expects of a data file).
//!
//! A worker cannot know how many frames the episodes before its shard hold,
//! so it writes its shard with episode and frame indices counted from its
//! own start ([`encode`]); the coordinator renumbers them into the dataset's
//! data files once every shard is in ([`reindex`]), leaving out failed
//! episodes when the job file says so, and takes the access units out of
//! the rows for the videos (`crate::video`).

use std::collections::HashMap;
use std::sync::Arc;

use arrow_array::builder::{
    BinaryBuilder, FixedSizeListBuilder, Float32Builder, Int64Builder, StringBuilder, StructBuilder,
};
use arrow_array::{Array, ArrayRef, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::arrow_reader::{
    ArrowReaderMetadata, ArrowReaderOptions, ParquetRecordBatchReaderBuilder,
};
use parquet::arrow::arrow_writer::compute_leaves;
use parquet::arrow::{ArrowWriter, ProjectionMask};
use parquet::basic::{Compression, ZstdLevel};
use parquet::column::writer::ColumnCloseResult;
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;
use serde_json::{Value, json};

use leap_common::robot::{ACTION_LEN, ACTION_NAMES, STATE_LEN, STATE_NAMES};

use crate::DatasetError;
use crate::schema::{CAMERAS, CameraImages, colour_key, depth_key, dtype_name};

/// Where a worker's trajectory shard `file_index` is kept in the dataset
/// folder: `.leap/frames/chunk-XXX/file-YYY.parquet` (its renumbered copy is
/// `data/chunk-XXX/file-YYY.parquet`).
pub fn shard_path(file_index: u64) -> String {
    format!(
        ".leap/frames/{}",
        crate::lerobot::data_path(file_index).trim_start_matches("data/")
    )
}

/// How a trajectory dataset stores its camera frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Depth views beside the colour ones (16-bit PNG images, millimetres).
    pub depth: bool,
    /// Colour views as videos (`videos/`), not PNG images in the data files.
    pub video: bool,
}

impl Layout {
    /// The layout a job file's `[dataset]` asks for.
    pub fn of(spec: &leap_common::job_file::DatasetSpec) -> Layout {
        Layout {
            depth: spec.depth,
            video: spec.frames == leap_common::job_file::Frames::Video,
        }
    }
}

/// A worker shard's column of one camera's H.264 access units (video
/// layouts only; not in the dataset's data files).
pub fn access_unit_column(camera: &str) -> String {
    format!("h264.{camera}")
}

/// One frame of a trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRow {
    /// The three views (`front`, `left`, `right`), PNGs; depth empty when
    /// the dataset records none, colour empty when it records videos.
    pub cameras: Vec<CameraImages>,
    /// In a video layout, each camera's H.264 access unit, in [`CAMERAS`]
    /// order; empty otherwise.
    pub video: Vec<Vec<u8>>,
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

/// The data files' image columns: per camera the colour view (unless it is
/// a video), then the depth (if recorded).
pub fn image_columns(layout: Layout) -> Vec<String> {
    let mut cols = Vec::new();
    for c in CAMERAS {
        if !layout.video {
            cols.push(colour_key(c));
        }
        if layout.depth {
            cols.push(depth_key(c));
        }
    }
    cols
}

/// The video features (`videos/KEY/...`): every camera's colour view in a
/// video layout, none otherwise.
pub fn video_keys(layout: Layout) -> Vec<String> {
    if layout.video {
        CAMERAS.iter().map(|c| colour_key(c)).collect()
    } else {
        Vec::new()
    }
}

/// Every camera feature, image or video (their statistics are per channel).
pub fn camera_features(layout: Layout) -> Vec<String> {
    let mut keys = image_columns(layout);
    keys.extend(video_keys(layout));
    keys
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
pub fn lerobot_features(resolution: [u32; 2], fps: u32, layout: Layout) -> Value {
    let [w, h] = resolution;
    let mut f = serde_json::Map::new();
    for key in video_keys(layout) {
        // What lerobot's `get_video_info` reads from the stream, and that
        // no audio and no depth come with it.
        f.insert(
            key,
            json!({
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": "h264",
                    "video.pix_fmt": "yuv420p",
                    "video.fps": fps,
                    "video.channels": 3,
                    "video.g": crate::video::KEYFRAME_INTERVAL,
                    "has_audio": false,
                    "is_depth_map": false,
                },
            }),
        );
    }
    for col in image_columns(layout) {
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
fn hf_features(layout: Layout) -> Value {
    let mut f = serde_json::Map::new();
    for col in image_columns(layout) {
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
pub fn schema(layout: Layout) -> Arc<Schema> {
    with_access_units(layout, false)
}

/// The Arrow schema of a worker's shard: a data file's, with the access
/// unit columns first in a video layout.
fn shard_schema(layout: Layout) -> Arc<Schema> {
    with_access_units(layout, layout.video)
}

fn with_access_units(layout: Layout, units: bool) -> Arc<Schema> {
    let mut fields: Vec<Field> = Vec::new();
    if units {
        for c in CAMERAS {
            fields.push(Field::new(access_unit_column(c), DataType::Binary, false));
        }
    }
    fields.extend(
        image_columns(layout)
            .into_iter()
            .map(|c| Field::new(c, DataType::Struct(image_fields()), true)),
    );
    fields.push(Field::new("observation.state", vector(STATE_LEN), false));
    fields.push(Field::new("action", vector(ACTION_LEN), false));
    for (name, ty) in INDICES {
        fields.push(Field::new(name, ty, false));
    }
    let metadata: HashMap<String, String> =
        [("huggingface".to_string(), hf_features(layout).to_string())].into();
    Arc::new(Schema::new(fields).with_metadata(metadata))
}

/// The record batch of a worker shard's `rows`.
fn record_batch(rows: &[FrameRow], layout: Layout) -> Result<RecordBatch, DatasetError> {
    let mut columns: Vec<ArrayRef> = Vec::new();
    if layout.video {
        for (k, c) in CAMERAS.iter().enumerate() {
            let mut b = BinaryBuilder::new();
            for r in rows {
                let unit = r.video.get(k).ok_or_else(|| {
                    DatasetError::Invalid(format!("a video frame without the {c} camera's"))
                })?;
                b.append_value(unit);
            }
            columns.push(Arc::new(b.finish()));
        }
    }
    for c in CAMERAS {
        let camera = |r: &'_ FrameRow| r.cameras.iter().find(|v| v.name == c).cloned();
        let mut kinds = Vec::new();
        if !layout.video {
            kinds.push(false);
        }
        if layout.depth {
            kinds.push(true);
        }
        for is_depth in kinds {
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
    Ok(RecordBatch::try_new(shard_schema(layout), columns)?)
}

/// zstd, but for what is coded already: no dictionary for the images (no two
/// frames' PNGs are alike, and hashing every one cost more than zstd saved
/// after it), and the access units (H.264, which zstd does not shrink) stored
/// as they are. A data file's copied columns keep their shard's settings.
fn properties(layout: Layout) -> Result<WriterProperties, DatasetError> {
    let mut builder = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3)?))
        .set_created_by("leap".to_string());
    for key in image_columns(layout) {
        builder = builder
            .set_column_dictionary_enabled(ColumnPath::new(vec![key, "bytes".into()]), false);
    }
    if layout.video {
        for c in CAMERAS {
            let path = ColumnPath::from(access_unit_column(c));
            builder = builder
                .set_column_dictionary_enabled(path.clone(), false)
                .set_column_compression(path, Compression::UNCOMPRESSED);
        }
    }
    Ok(builder.build())
}

/// Writes `batch` with one row group per run of equal `episode_index`.
fn write_by_episode(batch: &RecordBatch, layout: Layout) -> Result<Vec<u8>, DatasetError> {
    let episodes = episode_column(batch)?;
    let mut out = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut out, batch.schema(), Some(properties(layout)?))?;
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
pub fn encode(rows: &[FrameRow], layout: Layout) -> Result<Vec<u8>, DatasetError> {
    write_by_episode(&record_batch(rows, layout)?, layout)
}

/// One camera's access units of the kept episodes, for its video file.
#[derive(Debug, Default)]
pub struct CameraUnits {
    /// The video feature (`observation.images.front`, ...).
    pub key: String,
    /// Per kept episode, in order, its frames' access units.
    pub episodes: Vec<Vec<Vec<u8>>>,
}

/// What [`reindex`] made of a shard.
#[derive(Debug)]
pub struct Reindexed {
    /// The data file's bytes.
    pub bytes: Vec<u8>,
    /// Frames it holds.
    pub rows: u64,
    /// In a video layout, every camera's access units (taken out of the
    /// rows); empty otherwise.
    pub videos: Vec<CameraUnits>,
}

/// A worker's shard as a dataset data file: its `k`-th episode (its `k`-th
/// row group) becomes episode `episodes[k]` (`None`: left out), and its kept
/// frames are numbered from `first_index` on. Every other column chunk is
/// copied as the worker encoded and compressed it (the bulk of a file, its
/// PNGs, is not decoded and compressed again), but the access units of a
/// video layout, which come back beside the file.
pub fn reindex(
    shard: &[u8],
    layout: Layout,
    episodes: &[Option<i64>],
    first_index: i64,
) -> Result<Reindexed, DatasetError> {
    let shard = bytes::Bytes::copy_from_slice(shard);
    let meta = ArrowReaderMetadata::load(&shard, ArrowReaderOptions::default())?;
    let groups = meta.metadata().row_groups();
    if groups.is_empty() {
        return Err(DatasetError::Invalid(
            "a trajectory shard holds no rows".into(),
        ));
    }
    let out_schema = self::schema(layout);
    for field in out_schema.fields() {
        let same = meta
            .schema()
            .field_with_name(field.name())
            .is_ok_and(|f| f.data_type() == field.data_type());
        if !same {
            return Err(DatasetError::Invalid(format!(
                "a trajectory shard has no {} (it was written for another layout of frames)",
                field.name()
            )));
        }
    }
    // Which episode each row group holds, and the access units if any.
    let mut read = vec!["episode_index".to_string()];
    if layout.video {
        read.extend(CAMERAS.iter().map(|c| access_unit_column(c)));
    }
    let roots = read
        .iter()
        .map(|name| {
            meta.schema().index_of(name).map_err(|_| {
                DatasetError::Invalid(format!("a trajectory shard has no {name} column"))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mask = ProjectionMask::roots(meta.parquet_schema(), roots);
    let reader = ParquetRecordBatchReaderBuilder::new_with_metadata(shard.clone(), meta.clone())
        .with_projection(mask)
        .build()?;
    let projected_schema = arrow_array::RecordBatchReader::schema(&reader);
    let mut batches = Vec::new();
    for b in reader {
        batches.push(b?);
    }
    let projected = arrow_select::concat::concat_batches(&projected_schema, &batches)?;
    let local = episode_column(&projected)?;
    let mut kept = Vec::new();
    let mut row = 0;
    for (k, group) in groups.iter().enumerate() {
        let n = usize::try_from(group.num_rows())
            .map_err(|_| DatasetError::Invalid("a row group of negative length".into()))?;
        let holds = |v: i64| row + n <= local.len() && (row..row + n).all(|r| local.value(r) == v);
        if n == 0 || !holds(k as i64) {
            return Err(DatasetError::Invalid(format!(
                "row group {k} of a trajectory shard is not its episode {k} alone"
            )));
        }
        let target = *episodes.get(k).ok_or_else(|| {
            DatasetError::Invalid(format!(
                "the shard holds episode {k}, its report {} episodes",
                episodes.len()
            ))
        })?;
        if let Some(episode) = target {
            kept.push(KeptEpisode {
                group: k,
                episode,
                first_row: row,
                rows: n,
            });
        }
        row += n;
    }
    if row != local.len() {
        return Err(DatasetError::Invalid(
            "a trajectory shard's row groups do not add up to its rows".into(),
        ));
    }
    let videos = if layout.video {
        access_units(&projected, &kept)?
    } else {
        Vec::new()
    };
    Ok(Reindexed {
        bytes: renumbered_copy(&shard, &meta, &out_schema, layout, &kept, first_index)?,
        rows: kept.iter().map(|e| e.rows as u64).sum(),
        videos,
    })
}

/// A shard's row group that goes into the data file, as episode `episode`.
struct KeptEpisode {
    group: usize,
    episode: i64,
    first_row: usize,
    rows: usize,
}

/// The data file of `kept` (of schema `out_schema`): per episode a row group
/// of the shard's column chunks, but `episode_index` and `index` (from
/// `first_index` on).
fn renumbered_copy(
    shard: &bytes::Bytes,
    meta: &ArrowReaderMetadata,
    out_schema: &Arc<Schema>,
    layout: Layout,
    kept: &[KeptEpisode],
    first_index: i64,
) -> Result<Vec<u8>, DatasetError> {
    let mut out = Vec::new();
    let writer = ArrowWriter::try_new(&mut out, out_schema.clone(), Some(properties(layout)?))?;
    if kept.is_empty() {
        writer.close()?;
    } else {
        let (mut file, factory) = writer.into_serialized_writer()?;
        let leaves = file.schema_descr().clone();
        let shard_leaves: HashMap<&[String], usize> = meta
            .parquet_schema()
            .columns()
            .iter()
            .enumerate()
            .map(|(i, c)| (c.path().parts(), i))
            .collect();
        let groups = meta.metadata().row_groups();
        let mut next = first_index;
        for (g, e) in kept.iter().enumerate() {
            let n = e.rows;
            let writers = factory.create_column_writers(g)?;
            let mut group = file.next_row_group()?;
            for (leaf, mut writer) in leaves.columns().iter().zip(writers) {
                let name = leaf.path().parts()[0].as_str();
                let renumbered: Option<ArrayRef> = match name {
                    "episode_index" => Some(Arc::new(Int64Array::from(vec![e.episode; n]))),
                    "index" => Some(Arc::new(Int64Array::from_iter_values(
                        next..next + n as i64,
                    ))),
                    _ => None,
                };
                if let Some(array) = renumbered {
                    for column in compute_leaves(out_schema.field_with_name(name)?, &array)? {
                        writer.write(&column)?;
                    }
                    writer.close()?.append_to_row_group(&mut group)?;
                    continue;
                }
                let i = *shard_leaves.get(leaf.path().parts()).ok_or_else(|| {
                    DatasetError::Invalid(format!(
                        "a trajectory shard has no {} column",
                        leaf.path()
                    ))
                })?;
                let chunk = groups[e.group].column(i);
                group.append_column(
                    shard,
                    ColumnCloseResult {
                        bytes_written: chunk.compressed_size() as u64,
                        rows_written: n as u64,
                        metadata: chunk.clone(),
                        bloom_filter: None,
                        column_index: None,
                        offset_index: None,
                    },
                )?;
            }
            group.close()?;
            next += n as i64;
        }
        file.close()?;
    }
    Ok(out)
}

/// Every camera's access units of the kept episodes (`shard`: the shard's
/// rows, its access-unit columns among them), one list per episode.
fn access_units(
    shard: &RecordBatch,
    kept: &[KeptEpisode],
) -> Result<Vec<CameraUnits>, DatasetError> {
    let mut out = Vec::new();
    for c in CAMERAS {
        let name = access_unit_column(c);
        let column = shard
            .column_by_name(&name)
            .and_then(|a| a.as_any().downcast_ref::<arrow_array::BinaryArray>())
            .ok_or_else(|| {
                DatasetError::Invalid(format!("a video trajectory shard has no {name} column"))
            })?;
        out.push(CameraUnits {
            key: colour_key(c),
            episodes: kept
                .iter()
                .map(|e| {
                    (e.first_row..e.first_row + e.rows)
                        .map(|r| column.value(r).to_vec())
                        .collect()
                })
                .collect(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::cast::AsArray;

    const IMAGES: Layout = Layout {
        depth: false,
        video: false,
    };
    const DEPTH: Layout = Layout {
        depth: true,
        video: false,
    };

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
                    video: CAMERAS.iter().map(|_| vec![e as u8, f as u8]).collect(),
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
        let bytes = encode(&rows(&[3, 1, 2]), DEPTH).expect("encodes");
        let (batch, groups) = read(&bytes);
        assert_eq!(groups, 3);
        assert_eq!(batch.num_rows(), 6);
        assert_eq!(ints(&batch, "episode_index"), [0, 0, 0, 1, 2, 2]);
    }

    #[test]
    fn reindexing_numbers_kept_frames_from_the_offset_and_drops_the_rest() {
        let bytes = encode(&rows(&[3, 1, 2]), IMAGES).expect("encodes");
        let out = reindex(&bytes, IMAGES, &[Some(10), None, Some(11)], 100).expect("reindexes");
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
            reindex(&bytes, IMAGES, &[Some(10), None, Some(11)], 100)
                .expect("again")
                .bytes
        );
        assert!(out.videos.is_empty());
    }

    /// The compressed bytes of column `name`'s chunk in row group `group`.
    fn chunk_bytes(file: &[u8], group: usize, name: &[&str]) -> Vec<u8> {
        let meta = parquet::file::metadata::ParquetMetaDataReader::new()
            .parse_and_finish(&bytes::Bytes::copy_from_slice(file))
            .expect("metadata");
        let rg = meta.row_group(group);
        let chunk = rg
            .columns()
            .iter()
            .find(|c| c.column_path().parts() == name)
            .expect("column");
        let (start, len) = chunk.byte_range();
        file[start as usize..(start + len) as usize].to_vec()
    }

    #[test]
    fn reindexing_copies_the_frames_column_chunks_as_the_worker_wrote_them() {
        let bytes = encode(&rows(&[2, 3, 1]), DEPTH).expect("encodes");
        let out = reindex(&bytes, DEPTH, &[None, Some(7), Some(8)], 40).expect("reindexes");
        for column in [
            &["observation.depth.left", "bytes"][..],
            &["observation.images.front", "bytes"],
            &["observation.state", "list", "item"],
            &["frame_index"],
        ] {
            assert_eq!(
                chunk_bytes(&out.bytes, 0, column),
                chunk_bytes(&bytes, 1, column),
                "{column:?}"
            );
            assert_eq!(
                chunk_bytes(&out.bytes, 1, column),
                chunk_bytes(&bytes, 2, column)
            );
        }
        // The renumbered columns are written anew.
        let (batch, _) = read(&out.bytes);
        assert_eq!(ints(&batch, "index"), [40, 41, 42, 43]);
        assert_eq!(ints(&batch, "episode_index"), [7, 7, 7, 8]);
    }

    #[test]
    fn a_shard_whose_row_groups_are_not_its_episodes_is_refused() {
        // One row group holding two episodes: not a shard `encode` writes.
        let batch = record_batch(&rows(&[1, 1]), IMAGES).expect("batch");
        let mut bytes = Vec::new();
        let mut writer = ArrowWriter::try_new(
            &mut bytes,
            batch.schema(),
            Some(properties(IMAGES).expect("props")),
        )
        .expect("writer");
        writer.write(&batch).expect("write");
        writer.close().expect("close");
        let err = reindex(&bytes, IMAGES, &[Some(0), Some(1)], 0).expect_err("refused");
        assert!(err.to_string().contains("row group 0"), "{err}");
    }

    #[test]
    fn a_video_shard_gives_its_access_units_back_by_kept_episode() {
        let layout = Layout {
            depth: true,
            video: true,
        };
        let bytes = encode(&rows(&[2, 1, 2]), layout).expect("encodes");
        let out = reindex(&bytes, layout, &[Some(4), None, Some(5)], 0).expect("reindexes");
        assert_eq!(out.rows, 4);
        assert_eq!(out.videos.len(), CAMERAS.len());
        assert_eq!(out.videos[0].key, "observation.images.front");
        assert_eq!(
            out.videos[2].episodes,
            [vec![vec![0, 0], vec![0, 1]], vec![vec![2, 0], vec![2, 1]]]
        );
        // The data file holds neither the access units nor colour images,
        // and is what a data file of the layout is.
        let (batch, _) = read(&out.bytes);
        assert_eq!(batch.schema().fields(), schema(layout).fields());
        assert!(batch.column_by_name("h264.front").is_none());
        assert!(batch.column_by_name("observation.images.front").is_none());
        assert!(batch.column_by_name("observation.depth.front").is_some());
        let err = reindex(&bytes, IMAGES, &[Some(0), None, Some(1)], 0).expect_err("refused");
        assert!(err.to_string().contains("another layout"), "{err}");
    }

    #[test]
    fn an_episode_the_report_does_not_know_is_refused() {
        let bytes = encode(&rows(&[1, 1]), IMAGES).expect("encodes");
        let err = reindex(&bytes, IMAGES, &[Some(0)], 0).expect_err("refused");
        assert!(err.to_string().contains("episode 1"), "{err}");
    }

    #[test]
    fn features_name_every_vector_component() {
        let f = lerobot_features([256, 192], 10, DEPTH);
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
            lerobot_features([256, 192], 10, IMAGES)
                .get("observation.depth.front")
                .is_none()
        );
        let video = lerobot_features(
            [256, 192],
            10,
            Layout {
                depth: false,
                video: true,
            },
        );
        assert_eq!(video["observation.images.left"]["dtype"], "video");
        assert_eq!(video["observation.images.left"]["info"]["video.fps"], 10);
    }
}
