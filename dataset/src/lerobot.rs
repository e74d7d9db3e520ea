//! LeRobot v3.0 metadata: `meta/info.json`, `meta/tasks.parquet`,
//! `meta/episodes/chunk-000/file-000.parquet`, `meta/stats.json`. Each demo is one
//! episode of one frame; shards are the data files.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use serde_json::{Value, json};

use crate::DatasetError;

/// LeRobot tasks in task-index order: every transition's goal, once, in the
/// order transitions first name it.
pub fn tasks(smsl: &leap_common::smsl::Smsl) -> Vec<String> {
    // First-appearance order, not sorted: rewording one operation's goals
    // leaves every other goal's index (a shard's `task_index`) where it was, so
    // an incremental build reruns only the shards that hold the reworded ones.
    let mut seen = std::collections::HashSet::new();
    smsl.transitions
        .iter()
        .filter(|t| seen.insert(t.goal.as_str()))
        .map(|t| t.goal.clone())
        .collect()
}
use crate::schema::lerobot_features;
use crate::stats::Moments;

/// Files per chunk folder.
pub const CHUNKS_SIZE: u64 = 1000;

/// `data/chunk-XXX/file-YYY.parquet` of shard `file_index`.
pub fn data_path(file_index: u64) -> String {
    format!(
        "data/chunk-{:03}/file-{:03}.parquet",
        file_index / CHUNKS_SIZE,
        file_index % CHUNKS_SIZE
    )
}

/// One episode's entry in `meta/episodes`.
#[derive(Clone, Debug)]
pub struct Episode {
    /// Global episode index.
    pub index: i64,
    /// Its goal.
    pub task: String,
    /// Shard number.
    pub file_index: i64,
}

fn write_parquet(path: &Path, batch: &RecordBatch) -> Result<(), DatasetError> {
    let mut out = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut out, batch.schema(), None)?;
    writer.write(batch)?;
    writer.close()?;
    crate::atomic::write(path, &out).map_err(|e| DatasetError::Io(path.display().to_string(), e))
}

fn write_json(path: &Path, value: &Value) -> Result<(), DatasetError> {
    let mut bytes = serde_json::to_vec_pretty(value)?;
    bytes.push(b'\n');
    crate::atomic::write(path, &bytes).map_err(|e| DatasetError::Io(path.display().to_string(), e))
}

/// `meta/info.json` of a dataset of one-frame demos.
pub fn write_info(
    dir: &Path,
    episodes: u64,
    tasks: u64,
    cameras: bool,
) -> Result<(), DatasetError> {
    write_info_of(
        dir,
        Totals {
            episodes,
            frames: episodes,
            tasks,
            fps: 1,
            videos: false,
        },
        lerobot_features(cameras),
    )
}

/// What `meta/info.json` counts.
#[derive(Clone, Copy, Debug)]
pub struct Totals {
    /// Episodes.
    pub episodes: u64,
    /// Frames, over all episodes.
    pub frames: u64,
    /// Tasks (goals).
    pub tasks: u64,
    /// Frames per second.
    pub fps: u32,
    /// Whether camera frames are videos (`video_path` is set).
    pub videos: bool,
}

/// `meta/info.json` with these totals and features.
pub fn write_info_of(dir: &Path, totals: Totals, features: Value) -> Result<(), DatasetError> {
    let info = json!({
        "codebase_version": "v3.0",
        "robot_type": "ur5_suction",
        "total_episodes": totals.episodes,
        "total_frames": totals.frames,
        "total_tasks": totals.tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "fps": totals.fps,
        "splits": {"train": format!("0:{}", totals.episodes)},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": totals.videos.then_some(
            "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
        ),
        "features": features,
    });
    write_json(&dir.join("meta/info.json"), &info)
}

/// One trajectory episode's entry in `meta/episodes`: LeRobot's columns,
/// then what leap knows of the demo.
#[derive(Clone, Debug)]
pub struct TrajectoryEpisode {
    /// Global episode index.
    pub index: i64,
    /// Its goal.
    pub task: String,
    /// Frames.
    pub length: i64,
    /// Data file number.
    pub file_index: i64,
    /// Its first frame's `index`.
    pub from_index: i64,
    /// Operation name.
    pub operation: String,
    /// Transition id (-1 in random-placement mode).
    pub transition: i64,
    /// Source state id (-1 in random-placement mode).
    pub from_state: i64,
    /// Target state id (-1 in random-placement mode).
    pub to_state: i64,
    /// Source state name.
    pub from_name: String,
    /// Target state name.
    pub to_name: String,
    /// Scene seed.
    pub seed: i64,
    /// Whether the expert reached the target state within tolerance.
    pub success: bool,
    /// Why not; empty on success.
    pub failure: String,
    /// In a video layout, its first frame's time in its video files and the
    /// time after its last (the same in every camera's).
    pub video: Option<(f64, f64)>,
    /// Its frames' statistics per feature (`stats/KEY/STAT` columns).
    pub stats: BTreeMap<String, crate::stats::Moments>,
}

/// `meta/episodes/chunk-000/file-000.parquet` of a trajectory dataset:
/// LeRobot's columns, then what leap knows of each demo.
pub fn write_trajectory_episodes(
    dir: &Path,
    episodes: &[TrajectoryEpisode],
    video_keys: &[String],
    camera_features: &[String],
) -> Result<(), DatasetError> {
    let spans: Vec<Span<'_>> = episodes
        .iter()
        .map(|e| Span {
            index: e.index,
            task: &e.task,
            length: e.length,
            file_index: e.file_index,
            from_index: e.from_index,
        })
        .collect();
    let (mut fields, mut columns) = lerobot_episode_columns(&spans);
    let int = |name: &str| Field::new(name, DataType::Int64, false);
    let text = |name: &str| Field::new(name, DataType::Utf8, false);
    fields.extend([
        text("operation"),
        int("transition"),
        int("from_state"),
        int("to_state"),
        text("from_name"),
        text("to_name"),
        int("seed"),
        Field::new("success", DataType::Boolean, false),
        text("failure"),
    ]);
    let column = |f: &dyn Fn(&TrajectoryEpisode) -> i64| -> ArrayRef {
        let mut b = Int64Builder::new();
        episodes.iter().for_each(|e| b.append_value(f(e)));
        Arc::new(b.finish())
    };
    let strings = |f: &dyn Fn(&TrajectoryEpisode) -> &str| -> ArrayRef {
        let mut b = StringBuilder::new();
        episodes.iter().for_each(|e| b.append_value(f(e)));
        Arc::new(b.finish())
    };
    let mut success = arrow_array::builder::BooleanBuilder::new();
    episodes
        .iter()
        .for_each(|e| success.append_value(e.success));
    columns.extend([
        strings(&|e| &e.operation),
        column(&|e| e.transition),
        column(&|e| e.from_state),
        column(&|e| e.to_state),
        strings(&|e| &e.from_name),
        strings(&|e| &e.to_name),
        column(&|e| e.seed),
        Arc::new(success.finish()) as ArrayRef,
        strings(&|e| &e.failure),
    ]);
    // Where each episode's frames lie in its videos: the data file's numbers.
    if !video_keys.is_empty() {
        let spans = episodes
            .iter()
            .map(|e| {
                e.video.ok_or_else(|| {
                    DatasetError::Invalid(format!("episode {} has no place in the videos", e.index))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let seconds = |end: bool| -> ArrayRef {
            Arc::new(arrow_array::Float64Array::from_iter_values(
                spans.iter().map(|s| if end { s.1 } else { s.0 }),
            ))
        };
        for key in video_keys {
            fields.push(int(&format!("videos/{key}/chunk_index")));
            columns.push(column(&|e| e.file_index / CHUNKS_SIZE as i64));
            fields.push(int(&format!("videos/{key}/file_index")));
            columns.push(column(&|e| e.file_index % CHUNKS_SIZE as i64));
            for (name, end) in [("from_timestamp", false), ("to_timestamp", true)] {
                fields.push(Field::new(
                    format!("videos/{key}/{name}"),
                    DataType::Float64,
                    false,
                ));
                columns.push(seconds(end));
            }
        }
    }
    let (stat_fields, stat_columns) = episode_stats_columns(episodes, camera_features)?;
    fields.extend(stat_fields);
    columns.extend(stat_columns);
    write_parquet(
        &dir.join("meta/episodes/chunk-000/file-000.parquet"),
        &RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)?,
    )
}

/// Each episode's statistics as lerobot writes them beside its episodes:
/// `stats/KEY/{min,max,mean,std}` lists of float64 (nested `[[v]]` per
/// channel for camera features, as in `meta/stats.json`) and
/// `stats/KEY/count` (frames).
fn episode_stats_columns(
    episodes: &[TrajectoryEpisode],
    camera_features: &[String],
) -> Result<(Vec<Field>, Vec<ArrayRef>), DatasetError> {
    use arrow_array::builder::Float64Builder;
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    let Some(first) = episodes.first() else {
        return Ok((fields, columns));
    };
    let item = |t: DataType| Arc::new(Field::new("item", t, true));
    for key in first.stats.keys() {
        let image = camera_features.contains(key);
        let stats = episodes
            .iter()
            .map(|e| {
                e.stats.get(key).map(|m| m.to_json(image)).ok_or_else(|| {
                    DatasetError::Invalid(format!("episode {} has no statistics of {key}", e.index))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        for stat in ["min", "max", "mean", "std"] {
            let values = |v: &Value| -> Vec<f64> {
                v.as_array()
                    .map(|a| {
                        a.iter()
                            .map(|x| x.as_f64().or_else(|| x[0][0].as_f64()).unwrap_or(f64::NAN))
                            .collect()
                    })
                    .unwrap_or_default()
            };
            let name = format!("stats/{key}/{stat}");
            if image {
                let mut b =
                    ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
                for s in &stats {
                    for v in values(&s[stat]) {
                        b.values().values().values().append_value(v);
                        b.values().values().append(true);
                        b.values().append(true);
                    }
                    b.append(true);
                }
                let t = DataType::List(item(DataType::List(item(DataType::List(item(
                    DataType::Float64,
                ))))));
                fields.push(Field::new(name, t, false));
                columns.push(Arc::new(b.finish()));
            } else {
                let mut b = ListBuilder::new(Float64Builder::new());
                for s in &stats {
                    b.values().append_slice(&values(&s[stat]));
                    b.append(true);
                }
                fields.push(Field::new(
                    name,
                    DataType::List(item(DataType::Float64)),
                    false,
                ));
                columns.push(Arc::new(b.finish()));
            }
        }
        let mut count = ListBuilder::new(Int64Builder::new());
        for e in episodes {
            let frames = e.stats.get(key).map_or(0, |m| m.frames as i64);
            count.values().append_value(frames);
            count.append(true);
        }
        fields.push(Field::new(
            format!("stats/{key}/count"),
            DataType::List(item(DataType::Int64)),
            false,
        ));
        columns.push(Arc::new(count.finish()));
    }
    Ok((fields, columns))
}

/// `meta/tasks.parquet`: a pandas frame indexed by the task string.
pub fn write_tasks(dir: &Path, tasks: &[String]) -> Result<(), DatasetError> {
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "leap", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    });
    let schema = Schema::new(vec![
        Field::new("task_index", DataType::Int64, false),
        Field::new("task", DataType::Utf8, false),
    ])
    .with_metadata(
        [("pandas".to_string(), pandas.to_string())]
            .into_iter()
            .collect::<std::collections::HashMap<String, String>>(),
    );
    let mut index = Int64Builder::new();
    let mut task = StringBuilder::new();
    for (i, t) in tasks.iter().enumerate() {
        index.append_value(i as i64);
        task.append_value(t);
    }
    let columns: Vec<ArrayRef> = vec![Arc::new(index.finish()), Arc::new(task.finish())];
    write_parquet(
        &dir.join("meta/tasks.parquet"),
        &RecordBatch::try_new(Arc::new(schema), columns)?,
    )
}

/// `meta/episodes/chunk-000/file-000.parquet`.
pub fn write_episodes(dir: &Path, episodes: &[Episode]) -> Result<(), DatasetError> {
    let spans: Vec<Span<'_>> = episodes
        .iter()
        .map(|e| Span {
            index: e.index,
            task: &e.task,
            length: 1,
            file_index: e.file_index,
            from_index: e.index,
        })
        .collect();
    let (fields, columns) = lerobot_episode_columns(&spans);
    write_parquet(
        &dir.join("meta/episodes/chunk-000/file-000.parquet"),
        &RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)?,
    )
}

/// Where one episode lies: what LeRobot's own `meta/episodes` columns say.
struct Span<'a> {
    index: i64,
    task: &'a str,
    length: i64,
    file_index: i64,
    from_index: i64,
}

/// LeRobot's own `meta/episodes` columns (episode, tasks, length, data file,
/// frame range, the episodes file) with their fields.
fn lerobot_episode_columns(spans: &[Span<'_>]) -> (Vec<Field>, Vec<ArrayRef>) {
    let int = |name: &str| Field::new(name, DataType::Int64, false);
    let fields = vec![
        int("episode_index"),
        Field::new(
            "tasks",
            DataType::List(Arc::new(Field::new("item", DataType::Utf8, true))),
            false,
        ),
        int("length"),
        int("data/chunk_index"),
        int("data/file_index"),
        int("dataset_from_index"),
        int("dataset_to_index"),
        int("meta/episodes/chunk_index"),
        int("meta/episodes/file_index"),
    ];
    let column = |f: &dyn Fn(&Span<'_>) -> i64| -> ArrayRef {
        let mut b = Int64Builder::new();
        spans.iter().for_each(|e| b.append_value(f(e)));
        Arc::new(b.finish())
    };
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for e in spans {
        tasks.values().append_value(e.task);
        tasks.append(true);
    }
    let columns: Vec<ArrayRef> = vec![
        column(&|e| e.index),
        Arc::new(tasks.finish()),
        column(&|e| e.length),
        column(&|e| e.file_index / CHUNKS_SIZE as i64),
        column(&|e| e.file_index % CHUNKS_SIZE as i64),
        column(&|e| e.from_index),
        column(&|e| e.from_index + e.length),
        column(&|_| 0),
        column(&|_| 0),
    ];
    (fields, columns)
}

/// `meta/stats.json` from merged per-feature moments; `images` names image features.
pub fn write_stats(
    dir: &Path,
    stats: &BTreeMap<String, Moments>,
    images: &[String],
) -> Result<(), DatasetError> {
    let mut out = serde_json::Map::new();
    for (name, m) in stats {
        out.insert(name.clone(), m.to_json(images.contains(name)));
    }
    write_json(&dir.join("meta/stats.json"), &Value::Object(out))
}
