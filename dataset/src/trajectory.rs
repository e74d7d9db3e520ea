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

/// The LeRobot feature of a camera's colour frames, image or video.
pub fn colour_key(camera: &str) -> String {
    format!("observation.images.{camera}")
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
            cols.push(format!("observation.depth.{c}"));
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
pub fn encode(rows: &[FrameRow], layout: Layout) -> Result<Vec<u8>, DatasetError> {
    write_by_episode(&record_batch(rows, layout)?)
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

/// A worker's shard as a dataset data file: its `k`-th episode becomes
/// episode `episodes[k]` (`None`: left out), and its kept frames are numbered
/// from `first_index` on. Every other byte of every row is kept, but the
/// access units of a video layout, which come back beside the file.
pub fn reindex(
    shard: &[u8],
    layout: Layout,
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
    let renumbered_episodes = new_episode.finish();
    let videos = if layout.video {
        access_units(&kept, &renumbered_episodes)?
    } else {
        Vec::new()
    };
    let mut by_name: HashMap<&str, ArrayRef> = schema
        .fields()
        .iter()
        .zip(kept.columns())
        .map(|(f, c)| (f.name().as_str(), Arc::clone(c)))
        .collect();
    by_name.insert("episode_index", Arc::new(renumbered_episodes));
    by_name.insert("index", Arc::new(new_index.finish()));
    let schema = self::schema(layout);
    let columns = schema
        .fields()
        .iter()
        .map(|f| {
            by_name.get(f.name().as_str()).cloned().ok_or_else(|| {
                DatasetError::Invalid(format!(
                    "a trajectory shard has no {} (it was written for another layout of frames)",
                    f.name()
                ))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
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
    Ok(Reindexed {
        bytes,
        rows,
        videos,
    })
}

/// Every camera's access units of the kept rows, grouped by episode.
fn access_units(
    kept: &RecordBatch,
    episodes: &Int64Array,
) -> Result<Vec<CameraUnits>, DatasetError> {
    let mut out = Vec::new();
    for c in CAMERAS {
        let name = access_unit_column(c);
        let column = kept
            .column_by_name(&name)
            .and_then(|a| a.as_any().downcast_ref::<arrow_array::BinaryArray>())
            .ok_or_else(|| {
                DatasetError::Invalid(format!("a video trajectory shard has no {name} column"))
            })?;
        let mut camera = CameraUnits {
            key: colour_key(c),
            episodes: Vec::new(),
        };
        for row in 0..kept.num_rows() {
            if row == 0 || episodes.value(row) != episodes.value(row - 1) {
                camera.episodes.push(Vec::new());
            }
            if let Some(e) = camera.episodes.last_mut() {
                e.push(column.value(row).to_vec());
            }
        }
        out.push(camera);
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
