//! The demo row and its Arrow schema: one row per demonstration, images as PNG in
//! `struct<bytes, path>`, the action as `fixed_size_list<float32>[14]`, and the
//! schema metadata that lets LeRobot and HF `datasets` decode it.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::builder::{
    BinaryBuilder, BooleanBuilder, FixedSizeListBuilder, Float32Builder, Int64Builder,
    StringBuilder, StructBuilder,
};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Fields, Schema};
use serde_json::{Value, json};

/// Length of the action vector: pick position (3) + quaternion (4), place position (3) + quaternion (4).
pub const ACTION_LEN: usize = 14;

/// Names of the action's components.
pub const ACTION_NAMES: [&str; ACTION_LEN] = [
    "pick_x", "pick_y", "pick_z", "pick_qx", "pick_qy", "pick_qz", "pick_qw", "place_x", "place_y",
    "place_z", "place_qx", "place_qy", "place_qz", "place_qw",
];

/// One camera's images of a demo.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraImages {
    /// `front`, `left` or `right`.
    pub name: String,
    /// RGB PNG.
    pub rgb_png: Vec<u8>,
    /// 16-bit depth PNG, millimetres.
    pub depth_png: Vec<u8>,
}

/// One demonstration.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoRow {
    /// Global episode index (one frame per episode).
    pub episode_index: i64,
    /// Index into `meta/tasks.parquet` (the goal).
    pub task_index: i64,
    /// The language goal.
    pub goal: String,
    /// Colour map PNG, 320x160 RGB.
    pub colormap_png: Vec<u8>,
    /// Heightmap PNG, 320x160, 16-bit, millimetres.
    pub heightmap_png: Vec<u8>,
    /// Camera views, if the job asked for them.
    pub cameras: Vec<CameraImages>,
    /// Pick pose then place pose, each position + quaternion `[x, y, z, w]`.
    pub action: [f32; ACTION_LEN],
    /// Transition id (-1 in random-placement mode).
    pub transition: i64,
    /// Operation id.
    pub operation_id: i64,
    /// Operation name.
    pub operation: String,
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
    /// Why not, when not; empty on success. Never null: loaders batch every
    /// column through torch's `default_collate`, which refuses `None`.
    pub failure: String,
    /// Physics steps.
    pub sim_steps: i64,
}

/// Where a demo comes from in the state machine, as a dataset records it:
/// in random-placement mode there is no state, so the ids are -1 and the
/// names `random placement` and empty.
#[derive(Clone, Debug, PartialEq)]
pub struct Provenance {
    /// Transition id.
    pub transition: i64,
    /// Source state id.
    pub from_state: i64,
    /// Target state id.
    pub to_state: i64,
    /// Source state name.
    pub from_name: String,
    /// Target state name.
    pub to_name: String,
}

impl Provenance {
    /// The provenance of a demo of transition `t` of `smsl`.
    pub fn of(
        smsl: &leap_common::smsl::Smsl,
        t: &leap_common::smsl::SmslTransition,
        random: bool,
    ) -> Provenance {
        if random {
            return Provenance {
                transition: -1,
                from_state: -1,
                to_state: -1,
                from_name: "random placement".into(),
                to_name: String::new(),
            };
        }
        let name = |s: leap_common::ids::StateId| smsl.states[s.0 as usize].name.clone();
        Provenance {
            transition: i64::from(t.id.0),
            from_state: i64::from(t.from.0),
            to_state: i64::from(t.to.0),
            from_name: name(t.from),
            to_name: name(t.to),
        }
    }
}

/// Camera names a dataset with cameras carries, in column order.
pub const CAMERAS: [&str; 3] = ["front", "left", "right"];

/// The column (LeRobot feature) of a camera's colour frames, image or video.
pub fn colour_key(camera: &str) -> String {
    format!("observation.images.{camera}")
}

/// The column (LeRobot feature) of a camera's depth frames.
pub fn depth_key(camera: &str) -> String {
    format!("observation.depth.{camera}")
}

fn image_type() -> DataType {
    DataType::Struct(image_fields())
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// Image column names: colour map, heightmap, then per camera RGB and depth.
pub fn image_columns(cameras: bool) -> Vec<String> {
    let mut cols = vec![
        "observation.image".to_string(),
        "observation.heightmap".to_string(),
    ];
    if cameras {
        for c in CAMERAS {
            cols.push(colour_key(c));
            cols.push(depth_key(c));
        }
    }
    cols
}

/// Scalar columns with their Arrow types, after the images and the action.
const SCALARS: [(&str, DataType); 17] = [
    ("timestamp", DataType::Float32),
    ("frame_index", DataType::Int64),
    ("episode_index", DataType::Int64),
    ("index", DataType::Int64),
    ("task_index", DataType::Int64),
    ("goal", DataType::Utf8),
    ("transition", DataType::Int64),
    ("operation_id", DataType::Int64),
    ("operation", DataType::Utf8),
    ("from_state", DataType::Int64),
    ("to_state", DataType::Int64),
    ("from_name", DataType::Utf8),
    ("to_name", DataType::Utf8),
    ("seed", DataType::Int64),
    ("success", DataType::Boolean),
    ("failure", DataType::Utf8),
    ("sim_steps", DataType::Int64),
];

/// The dtype name LeRobot and HF `datasets` share for a scalar column.
pub(crate) fn dtype_name(ty: &DataType) -> &'static str {
    match ty {
        DataType::Float32 => "float32",
        DataType::Int64 => "int64",
        DataType::Boolean => "bool",
        _ => "string",
    }
}

/// LeRobot v3.0 `features` of `meta/info.json`.
pub fn lerobot_features(cameras: bool) -> Value {
    let mut f = serde_json::Map::new();
    for col in image_columns(cameras) {
        let (shape, depth) = if col.contains("heightmap") {
            (json!([320, 160, 1]), true)
        } else if col.contains("depth") {
            (json!([480, 640, 1]), true)
        } else if col == "observation.image" {
            (json!([320, 160, 3]), false)
        } else {
            (json!([480, 640, 3]), false)
        };
        let mut feature =
            json!({"dtype": "image", "shape": shape, "names": ["height", "width", "channels"]});
        if depth {
            feature["info"] = json!({"is_depth_map": true, "depth_unit": "mm"});
        }
        f.insert(col, feature);
    }
    f.insert(
        "action".into(),
        json!({"dtype": "float32", "shape": [ACTION_LEN], "names": ACTION_NAMES}),
    );
    for (name, ty) in &SCALARS {
        let dtype = dtype_name(ty);
        f.insert(
            (*name).into(),
            json!({"dtype": dtype, "shape": [1], "names": null}),
        );
    }
    Value::Object(f)
}

/// HF `datasets` features, stored under the `huggingface` schema metadata key.
fn hf_features(cameras: bool) -> Value {
    let mut f = serde_json::Map::new();
    for col in image_columns(cameras) {
        f.insert(col, json!({"_type": "Image"}));
    }
    f.insert(
        "action".into(),
        json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": ACTION_LEN, "_type": "Sequence"}),
    );
    for (name, ty) in &SCALARS {
        let dtype = dtype_name(ty);
        f.insert((*name).into(), json!({"dtype": dtype, "_type": "Value"}));
    }
    json!({"info": {"features": f}})
}

/// The Arrow schema of a shard.
pub fn schema(cameras: bool) -> Arc<Schema> {
    let mut fields: Vec<Field> = image_columns(cameras)
        .into_iter()
        .map(|c| Field::new(c, image_type(), true))
        .collect();
    fields.push(Field::new(
        "action",
        DataType::FixedSizeList(
            Arc::new(Field::new("item", DataType::Float32, true)),
            ACTION_LEN as i32,
        ),
        false,
    ));
    for (name, ty) in SCALARS {
        fields.push(Field::new(name, ty, false));
    }
    let mut metadata = BTreeMap::new();
    metadata.insert("huggingface".to_string(), hf_features(cameras).to_string());
    Arc::new(
        Schema::new(fields).with_metadata(
            metadata
                .into_iter()
                .collect::<std::collections::HashMap<String, String>>(),
        ),
    )
}

/// A row's PNGs in the order of [`image_columns`].
fn row_images(r: &DemoRow, cameras: bool) -> Vec<&[u8]> {
    let mut images = vec![r.colormap_png.as_slice(), r.heightmap_png.as_slice()];
    if cameras {
        for name in CAMERAS {
            let camera = r.cameras.iter().find(|c| c.name == name);
            images.push(camera.map_or(&[][..], |c| c.rgb_png.as_slice()));
            images.push(camera.map_or(&[][..], |c| c.depth_png.as_slice()));
        }
    }
    images
}

/// Builds the record batch of `rows` (all with or all without cameras).
pub fn record_batch(
    rows: &[DemoRow],
    cameras: bool,
) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let schema = schema(cameras);
    let mut columns: Vec<ArrayRef> = Vec::new();
    let per_row: Vec<Vec<&[u8]>> = rows.iter().map(|r| row_images(r, cameras)).collect();
    for column in 0..image_columns(cameras).len() {
        let mut b = StructBuilder::new(
            image_fields(),
            vec![
                Box::new(BinaryBuilder::new()),
                Box::new(StringBuilder::new()),
            ],
        );
        for images in &per_row {
            if let Some(f) = b.field_builder::<BinaryBuilder>(0) {
                f.append_value(images[column]);
            }
            if let Some(f) = b.field_builder::<StringBuilder>(1) {
                f.append_null();
            }
            b.append(true);
        }
        columns.push(Arc::new(b.finish()));
    }
    let mut action = FixedSizeListBuilder::new(Float32Builder::new(), ACTION_LEN as i32);
    for r in rows {
        action.values().append_slice(&r.action);
        action.append(true);
    }
    columns.push(Arc::new(action.finish()));
    let int = |f: &dyn Fn(&DemoRow) -> i64| -> ArrayRef {
        let mut b = Int64Builder::new();
        rows.iter().for_each(|r| b.append_value(f(r)));
        Arc::new(b.finish())
    };
    let text = |f: &dyn Fn(&DemoRow) -> Option<&str>| -> ArrayRef {
        let mut b = StringBuilder::new();
        rows.iter().for_each(|r| b.append_option(f(r)));
        Arc::new(b.finish())
    };
    let mut timestamp = Float32Builder::new();
    rows.iter().for_each(|_| timestamp.append_value(0.0));
    columns.push(Arc::new(timestamp.finish()));
    columns.push(int(&|_| 0));
    columns.push(int(&|r| r.episode_index));
    columns.push(int(&|r| r.episode_index));
    columns.push(int(&|r| r.task_index));
    columns.push(text(&|r| Some(r.goal.as_str())));
    columns.push(int(&|r| r.transition));
    columns.push(int(&|r| r.operation_id));
    columns.push(text(&|r| Some(r.operation.as_str())));
    columns.push(int(&|r| r.from_state));
    columns.push(int(&|r| r.to_state));
    columns.push(text(&|r| Some(r.from_name.as_str())));
    columns.push(text(&|r| Some(r.to_name.as_str())));
    columns.push(int(&|r| r.seed));
    let mut success = BooleanBuilder::new();
    rows.iter().for_each(|r| success.append_value(r.success));
    columns.push(Arc::new(success.finish()));
    columns.push(text(&|r| Some(r.failure.as_str())));
    columns.push(int(&|r| r.sim_steps));
    RecordBatch::try_new(schema, columns)
}
