//! The job file: what a user writes to define a task (TOML, see `docs/job-format.md`).
//!
//! [`JobFile::load`] reads the text, applies `--set key=value` overrides and
//! deserializes it into [`JobSpec`], rejecting unknown keys. [`JobFile::compile`]
//! resolves names and compiles the constraint expressions into a [`Task`].

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use toml::Spanned;

use crate::task::Task;

/// Why a job file was rejected. Every message says where and what to do.
#[derive(Debug, Error)]
pub enum JobError {
    /// The file could not be read.
    #[error("{path}: cannot read the job file: {reason}")]
    Io {
        /// The path given.
        path: String,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The file is malformed or inconsistent at a known place.
    #[error("{path}:{line}:{column}: {message}")]
    Invalid {
        /// The path given.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong and how to fix it.
        message: String,
    },
    /// A `--set key=value` override could not be applied.
    #[error("--set {setting}: {message}")]
    Override {
        /// The override as given.
        setting: String,
        /// What is wrong.
        message: String,
    },
}

/// The whole job file, as written. Sections for scenes, clusters and schedules join
/// as the features that read them land; until then they are unknown keys (an error).
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Name and description.
    pub task: TaskSpec,
    /// The movable things, in the order states list them.
    pub entities: Vec<EntitySpec>,
    /// Where entities can be.
    pub positions: Vec<PositionSpec>,
    /// Which positions `adjacent(p, q)` connects.
    #[serde(default)]
    pub adjacency: AdjacencySpec,
    /// The initial state: position name -> entities, bottom to top.
    #[schemars(with = "BTreeMap<String, Vec<String>>")]
    pub initial: Spanned<BTreeMap<String, Vec<Spanned<String>>>>,
    /// The state a whole puzzle must reach, written like `[initial]`.
    #[serde(default)]
    #[schemars(with = "Option<BTreeMap<String, Vec<String>>>")]
    pub goal: Option<Spanned<BTreeMap<String, Vec<Spanned<String>>>>>,
    /// Named sub-expressions: `name = "expression"`, usable by name in
    /// constraints, operations' `requires` and `only`, and other defines.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    #[schemars(with = "BTreeMap<String, String>")]
    pub define: BTreeMap<String, Spanned<String>>,
    /// State and transition constraints.
    #[serde(default)]
    pub constraints: ConstraintsSpec,
    /// Operation templates.
    pub operations: Vec<OperationSpec>,
    /// Planner settings.
    #[serde(default)]
    pub plan: PlanSpec,
    /// Dataset settings.
    #[serde(default)]
    pub dataset: DatasetSpec,
    /// Scene geometry for the simulator (needed by `worker`, not by the planner).
    pub scene: Option<SceneSpec>,
    /// When a long-lived `coordinator serve` rebuilds the dataset.
    pub schedule: Option<ScheduleSpec>,
    /// Training and evaluation as steps of the build.
    pub train: Option<crate::training::TrainSpec>,
}

/// `[schedule]`: a cron expression (5 fields, or 6 with seconds first) read in
/// a time zone. `coordinator schedule add` checks both.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScheduleSpec {
    /// E.g. `0 2 * * *` (02:00 every day).
    pub cron: String,
    /// An IANA zone name, e.g. `UTC` or `Europe/Berlin`.
    #[serde(default = "utc")]
    pub timezone: String,
    /// How many done versions of the task a service keeps: when one more is
    /// done, older versions (done, failed or cancelled) are deleted. Unset:
    /// every version is kept.
    #[serde(default)]
    pub keep_last: Option<u32>,
}

fn utc() -> String {
    "UTC".into()
}

/// `[scene]`: how symbolic positions map to geometry.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Folder of the URDF assets, relative to the job file.
    #[serde(default = "default_assets")]
    pub assets: String,
    /// Success tolerance: position in metres (x and y), yaw in degrees.
    pub tolerance: ToleranceSpec,
    /// Where fixed objects may spawn: `x = [min, max]`, `y = [min, max]` in metres.
    #[serde(default)]
    pub spawn: SpawnSpec,
    /// Fixed objects (stands, lands, board), spawned at random collision-free poses.
    pub fixed: Vec<FixedSpec>,
    /// Entity name -> its asset.
    pub entities: BTreeMap<String, EntityAssetSpec>,
    /// Position name -> where on which fixed object it is.
    pub positions: BTreeMap<String, SlotSpec>,
    /// `package://NAME/...` in a URDF -> a folder inside the assets folder.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub packages: BTreeMap<String, String>,
    /// The most triangles one mesh file may have (default 200,000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_mesh_triangles: Option<u64>,
    /// The most triangles an object's meshes are drawn with (default 1,000):
    /// more are simplified for the cameras (meshoptimizer), collision untouched.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drawn_triangles: Option<u32>,
    /// What the scene check before a build does with what it finds: refuse
    /// the build (the default) or warn and go on.
    #[serde(default, skip_serializing_if = "SceneCheck::is_default")]
    pub check: SceneCheck,
}

/// `[scene] check`: what a scene's problems found before a build do.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SceneCheck {
    /// Refuse the build, naming the entity, the slot and the numbers.
    #[default]
    Refuse,
    /// Say the same as a warning, and build.
    Warn,
}

impl SceneCheck {
    fn is_default(&self) -> bool {
        *self == SceneCheck::Refuse
    }
}

/// The arm every scene loads, inside the assets folder.
pub const ARM_ASSET: &str = "ur5/ur5_suction.urdf";

fn default_assets() -> String {
    "../assets".into()
}

/// `[scene.tolerance]`
#[derive(Clone, Copy, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ToleranceSpec {
    /// Allowed x/y error of a placed entity, metres.
    pub position_m: f64,
    /// Allowed yaw error of a placed (non-symmetric) entity, degrees.
    pub yaw_deg: f64,
}

/// `[scene.spawn]`
#[derive(Clone, Copy, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SpawnSpec {
    /// x range, metres.
    pub x: [f64; 2],
    /// y range, metres.
    pub y: [f64; 2],
}

impl Default for SpawnSpec {
    fn default() -> Self {
        // The Ravens workspace (x 0.25..0.75, y -0.5..0.5) less a margin.
        SpawnSpec {
            x: [0.32, 0.68],
            y: [-0.4, 0.4],
        }
    }
}

/// `[[scene.fixed]]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FixedSpec {
    /// Name used by `[scene.positions]` and in pose dictionaries.
    pub name: String,
    /// URDF file inside the assets folder (or `object`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub asset: String,
    /// A primitive from the object library instead of a URDF.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<ObjectSpec>,
    /// Radius of the disc the object occupies on the table, for collision-free
    /// spawning (default: the farthest point of its geometry from its frame's axis).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub footprint_m: Option<f64>,
    /// Yaw range, radians (default: any yaw).
    pub yaw: Option<[f64; 2]>,
    /// How its meshes collide (default: the triangle mesh itself).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision: Option<CollisionSpec>,
    /// Draws its asset in one colour, as CLIPort recolours Ravens' bowls and
    /// blocks per task (default: the asset's own colours).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<Colour>,
}

/// A colour: a name of the object library's palette (`"green"`) or linear
/// RGB in 0..1 (`[0.35, 0.66, 0.31]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, JsonSchema)]
#[serde(untagged)]
pub enum Colour {
    /// A palette name.
    Named(String),
    /// Red, green and blue, each 0 to 1.
    Rgb([f64; 3]),
}

/// `[scene.entities.NAME]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EntityAssetSpec {
    /// URDF file inside the assets folder (or `object`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub asset: String,
    /// A primitive from the object library instead of a URDF.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object: Option<ObjectSpec>,
    /// Whether yaw is irrelevant (rings): then yaw is neither changed nor checked.
    #[serde(default)]
    pub symmetric: bool,
    /// Rotational order about the vertical axis, 1 to 360: the entity looks
    /// the same turned by 360/N degrees (a cube's 4, a rectangle's 2); it is
    /// placed at the equivalent yaw nearest its own and its yaw is checked up
    /// to the symmetry. Default 1 (yaw checked whole); not with `symmetric`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub symmetry: Option<u32>,
    /// How its meshes collide (default: convex hull where convex, else a decomposition).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision: Option<CollisionSpec>,
    /// Draws its asset in one colour (default: the asset's own colours).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour: Option<Colour>,
}

/// A primitive of the object library (`scene/src/assets/library.rs`):
/// `object = { kind = "bowl", size_m = [0.12, 0.12, 0.04], colour = "blue" }`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// What it is.
    pub kind: ObjectKind,
    /// Its extent x, y, z in metres (round kinds: the diameter twice, then the height).
    pub size_m: [f64; 3],
    /// A colour by name (`red`, `blue`, `green`, `yellow`, `gray`, ...).
    #[serde(default = "gray")]
    pub colour: String,
    /// Its mass (default 0.1 kg; a fixed object's is not simulated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// A board's squares, `[rows, columns]` (rows along x, columns along y),
    /// alternating `colour` (the one at +x, +y) and `second_colour`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub squares: Option<[u32; 2]>,
    /// A board's other square colour (default `charcoal`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub second_colour: Option<String>,
    /// A peg stand's peg radius in metres (default 0.006, Hanoi's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peg_radius_m: Option<f64>,
}

fn gray() -> String {
    "gray".into()
}

/// The object library's kinds.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ObjectKind {
    /// A box.
    Block,
    /// An upright cylinder.
    Cylinder,
    /// A box at most 1 cm thick, to lie on the table (a land, a spot).
    Mat,
    /// A floor with four walls.
    Tray,
    /// A round floor with a wall.
    Bowl,
    /// A mat of squares in two colours (`squares = [rows, columns]`).
    Board,
    /// A base plate 1 cm thick with an upright peg in its centre (a Hanoi
    /// stand); `size_m` gives the plate and the peg's top.
    #[serde(rename = "peg_stand")]
    PegStand,
}

/// How a mesh collides: `collision = { shape = "decomposition", resolution = 64 }`.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CollisionSpec {
    /// The collider of a mesh part.
    #[serde(default)]
    pub shape: ColliderKind,
    /// Decomposition: voxels along the mesh's longest side (VHACD's resolution, default 64).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resolution: Option<u32>,
    /// Decomposition: the concavity each convex piece may keep, as a fraction of
    /// the mesh's size (VHACD's concavity, default 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub concavity: Option<f64>,
    /// The most convex pieces of a decomposition, or of a given set of hulls
    /// (merged down to it, neighbours first), default 4.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_hulls: Option<u32>,
    /// A convex hull's most vertices (default 64), as MuJoCo's `maxhullvert`
    /// and Bullet's hull simplification cap them: a high-poly convex mesh
    /// collides as a hull of this many of its vertices, and so does each
    /// piece of a decomposition or of a given set of hulls (default 32).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_hull_vertices: Option<u32>,
}

/// What a mesh part collides as.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ColliderKind {
    /// A moving entity: its convex hull where the mesh is convex, its own
    /// hulls where it is a set of them (`hulls`), else a convex
    /// decomposition; a fixed object: the triangle mesh itself.
    #[default]
    Auto,
    /// The convex hull of the mesh's vertices.
    Hull,
    /// A set of convex hulls as given (a VHACD file: one closed surface per
    /// hull): each connected surface collides as its own convex hull, capped
    /// in vertices, with no decomposition computed.
    Hulls,
    /// A convex decomposition (VHACD), computed once per mesh and cached.
    Decomposition,
    /// The triangle mesh itself (fixed objects only: moving triangle meshes tunnel).
    Trimesh,
}

/// `[scene.positions.NAME]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SlotSpec {
    /// The fixed object the position belongs to.
    pub on: String,
    /// Slot points `[x, y, z]` in that object's frame (z = the surface entities rest
    /// on). A stack has one slot; a set one per entity it can hold.
    pub slots: Vec<[f64; 3]>,
    /// Per slot, its turn about the vertical in degrees in that object's
    /// frame (a kit's holes): what lands there is turned so, up to its
    /// symmetry. Default 0 for each.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_deg: Option<Vec<f64>>,
}

/// `[task]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Short name; names output folders.
    #[schemars(with = "String")]
    pub name: Spanned<String>,
    /// Free text.
    #[serde(default)]
    pub description: String,
}

/// `[[entities]]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EntitySpec {
    /// Identifier used in expressions and state names.
    #[schemars(with = "String")]
    pub name: Spanned<String>,
    /// Words used in language goals (default: the name with `_` as spaces).
    pub label: Option<String>,
    /// Attributes readable in expressions as functions: `radius(gray)`.
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, crate::schema::AttrValue>")]
    pub attrs: BTreeMap<String, Spanned<toml::Value>>,
    /// The kind of interchangeable pieces it belongs to (`kind = "cross"`):
    /// entities of one kind are told apart by nothing, so states count them
    /// as a multiset, operations move "a cross", and any member satisfies a goal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<String>")]
    pub kind: Option<Spanned<String>>,
}

/// How a position holds its entities.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum PositionKind {
    /// Unordered, like a river bank.
    Set,
    /// Ordered bottom to top, like a Hanoi rod or a chess block; only the top moves.
    Stack,
}

/// `[[positions]]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PositionSpec {
    /// Identifier used in expressions and state names.
    #[schemars(with = "String")]
    pub name: Spanned<String>,
    /// Words used in language goals (default: the name with `_` as spaces).
    pub label: Option<String>,
    /// `set` or `stack`.
    pub kind: PositionKind,
    /// Stacks only: the order is fixed by this entity attribute, largest at the
    /// bottom (Hanoi), so each assignment of entities gives one state instead of
    /// one per permutation.
    #[schemars(with = "Option<String>")]
    pub order_by: Option<Spanned<String>>,
    /// Attributes readable in expressions: `impassable(b0)`.
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, crate::schema::AttrValue>")]
    pub attrs: BTreeMap<String, Spanned<toml::Value>>,
    /// Which entities it takes: an expression over `entity` and `to` (this
    /// position) that reads no state, e.g. `colour(entity) == colour(to)`;
    /// no operation brings another entity here, and `[initial]` and `[goal]`
    /// may not put one here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<String>")]
    pub accepts: Option<Spanned<String>>,
    /// The most entities it holds at once ("a bowl holds one"): a state
    /// constraint `count(NAME) <= N` written for you, 1 or more.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "Option<u32>")]
    pub capacity: Option<Spanned<u32>>,
}

/// `[adjacency]`
#[derive(Clone, Debug, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AdjacencySpec {
    /// Pairs of position names.
    #[serde(default)]
    #[schemars(with = "Vec<(String, String)>")]
    pub pairs: Vec<Spanned<(String, String)>>,
    /// Whether `[a, b]` connects only a to b (default: both ways).
    #[serde(default)]
    pub directed: bool,
}

/// `[constraints]`: named boolean expressions (see `docs/job-format.md`).
#[derive(Clone, Debug, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ConstraintsSpec {
    /// Every state must satisfy all of these.
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, String>")]
    pub state: BTreeMap<String, Spanned<String>>,
    /// Every transition must satisfy all of these, read on its source state with
    /// `entity`, `from` and `to` bound.
    #[serde(default)]
    #[schemars(with = "BTreeMap<String, String>")]
    pub transition: BTreeMap<String, Spanned<String>>,
}

/// `[[operations]]`: a template expanded over its parameter lists.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OperationSpec {
    /// Name template, e.g. `move_{entity}_to_{to}`; names must come out unique.
    #[schemars(with = "String")]
    pub name: Spanned<String>,
    /// Entities the operation may move (default: all).
    #[schemars(with = "Option<Vec<String>>")]
    pub entity: Option<Vec<Spanned<String>>>,
    /// Source positions; when given, the operation also requires `at(entity) == from`.
    #[schemars(with = "Option<Vec<String>>")]
    pub from: Option<Vec<Spanned<String>>>,
    /// Destination positions (default: all).
    #[schemars(with = "Option<Vec<String>>")]
    pub to: Option<Vec<Spanned<String>>>,
    /// Static filter over the parameters, e.g. `adjacent(from, to)`; cannot read states.
    #[schemars(with = "Option<String>")]
    pub only: Option<Spanned<String>>,
    /// Precondition read on the source state.
    #[schemars(with = "Option<String>")]
    pub requires: Option<Spanned<String>>,
    /// Language goal template with `{entity}`, `{from}`, `{to}` (filled with labels).
    #[schemars(with = "String")]
    pub goal: Spanned<String>,
}

/// `[plan]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlanSpec {
    /// Edge expansions the single-path depth-first search may make before falling
    /// back to a covering walk.
    pub search_steps: u64,
    /// Candidate states the enumeration may visit; counted before enumerating,
    /// so a task beyond it is refused at once.
    pub max_candidates: u64,
    /// Valid states the plan may hold (each costs memory for its name and placement).
    pub max_states: u64,
    /// Valid transitions the plan may hold.
    pub max_transitions: u64,
    /// What becomes of valid states the initial state never reaches: `build`
    /// (the default, as the paper counts Chess) keeps them and their
    /// transitions, `skip` leaves them out of the machine.
    #[serde(skip_serializing_if = "Unreachable::is_build")]
    pub unreachable: Unreachable,
}

/// `[plan] unreachable`.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Unreachable {
    /// Kept: every valid state is a state of the machine.
    #[default]
    Build,
    /// Left out, with the transitions that start from them.
    Skip,
}

impl Unreachable {
    fn is_build(&self) -> bool {
        *self == Unreachable::Build
    }
}

impl Default for PlanSpec {
    fn default() -> Self {
        // Sized for a machine with a few GB to spare: enumerating 50 million
        // candidates takes seconds; 5 million states and 50 million transitions
        // take a few GB.
        PlanSpec {
            search_steps: 2_000_000,
            max_candidates: 50_000_000,
            max_states: 5_000_000,
            max_transitions: 50_000_000,
            unreachable: Unreachable::Build,
        }
    }
}

/// How scenes of a dataset are laid out.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetMode {
    /// The paper's method: demos start from stored configurations of SMSL states.
    Smsl,
    /// The control condition (GenSim/Ravens): every demo starts from all objects
    /// spawned at random on the table; same number of demos per operation.
    RandomPlacement,
    /// No simulation: each job a real build would run is a no-op that workers
    /// answer at once. Checks a cluster (connections, certificates, dispatch,
    /// the service under load) at a real build's job count, and writes a
    /// dataset with no shards. Needs no `[scene]`.
    DryRun,
}

/// `[dataset]`
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetSpec {
    /// Demonstrations recorded per transition (= seeds).
    pub demos_per_transition: u32,
    /// First seed; seed `k` of a build is `seed + k`.
    pub seed: u64,
    /// `smsl` or `random-placement`.
    pub mode: DatasetMode,
    /// Also record the three RGB-D camera views (the heightmap is always recorded).
    pub cameras: bool,
    /// Transitions per shard (one stage-2 job each).
    pub transitions_per_shard: u32,
    /// A build whose failed demos exceed this fraction exits non-zero (the
    /// dataset is still written, failures and all).
    pub max_failed_fraction: f64,
    /// What one demo records: `primitive` (the paper's one frame with a pick
    /// and a place pose) or `trajectory` (frames of robot state, joint actions
    /// and camera views at `fps`, for LeRobot's policies).
    #[serde(skip_serializing_if = "Record::is_primitive")]
    pub record: Record,
    /// Trajectory frames per second: a divisor of the physics rate (480 Hz)
    /// between 1 and 50, so every frame falls on a physics step.
    #[serde(skip_serializing_if = "is_default_fps")]
    pub fps: u32,
    /// Trajectory camera frames, `[width, height]` in pixels: the Ravens
    /// views scaled to this size (at most 640x480, their own).
    #[serde(skip_serializing_if = "is_default_resolution")]
    pub resolution: [u32; 2],
    /// Trajectory depth frames beside the colour ones (16-bit PNG, millimetres).
    #[serde(skip_serializing_if = "is_true")]
    pub depth: bool,
    /// Keep failed trajectory demos, flagged in `meta/episodes` (`success`,
    /// `failure`); `false` leaves them out of the dataset.
    #[serde(skip_serializing_if = "is_true")]
    pub keep_failed: bool,
    /// How trajectory colour frames are stored: `video` (H.264 MP4 files,
    /// LeRobot video features) or `images` (PNG in the data Parquet files).
    /// Depth frames are PNG images either way.
    #[serde(skip_serializing_if = "Frames::is_video")]
    pub frames: Frames,
}

/// `[dataset] record`: what one demo records.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Record {
    /// One frame: the observation before the action, and the pick and place poses.
    #[default]
    Primitive,
    /// Frames at `fps`: robot state, the expert's joint targets, camera views.
    Trajectory,
}

impl Record {
    fn is_primitive(&self) -> bool {
        *self == Record::Primitive
    }
}

/// `[dataset] frames`: where trajectory colour frames are stored.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Frames {
    /// LeRobot v3.0 videos (`videos/KEY/chunk-*/file-*.mp4`, H.264), one per
    /// camera and data file.
    #[default]
    Video,
    /// PNG images inside the data Parquet files (LeRobot `image` features):
    /// larger, but no video to decode while training.
    Images,
}

impl Frames {
    fn is_video(&self) -> bool {
        *self == Frames::Video
    }
}

/// The simulator's physics rate, steps per second: trajectory frames fall on
/// its steps.
pub const PHYSICS_HZ: u32 = 480;

impl DatasetSpec {
    /// Whether `failed` of `demos` is more than `max_failed_fraction` allows:
    /// such a build keeps its demos but is not a dataset to train on.
    pub fn too_many_failed(&self, failed: u64, demos: u64) -> bool {
        failed as f64 > self.max_failed_fraction * demos as f64
    }

    /// Whether demos are recorded as trajectories.
    pub fn trajectory(&self) -> bool {
        self.record == Record::Trajectory
    }

    /// Whether workers render the three camera views (trajectories always do).
    pub fn renders_cameras(&self) -> bool {
        self.cameras || self.trajectory()
    }

    /// Physics steps between two trajectory frames.
    pub fn steps_per_frame(&self) -> u64 {
        u64::from(PHYSICS_HZ / self.fps.max(1))
    }
}

/// Default trajectory frame rate.
pub const DEFAULT_FPS: u32 = 10;
/// Default trajectory camera resolution, `[width, height]`: the Ravens views
/// at 0.4 of their size, within the 224-256 px a side policies take.
pub const DEFAULT_RESOLUTION: [u32; 2] = [256, 192];

fn is_default_fps(v: &u32) -> bool {
    *v == DEFAULT_FPS
}

fn is_default_resolution(v: &[u32; 2]) -> bool {
    *v == DEFAULT_RESOLUTION
}

fn is_true(v: &bool) -> bool {
    *v
}

impl Default for DatasetSpec {
    fn default() -> Self {
        DatasetSpec {
            demos_per_transition: 10,
            seed: 0,
            mode: DatasetMode::Smsl,
            cameras: false,
            transitions_per_shard: 64,
            max_failed_fraction: 0.25,
            record: Record::Primitive,
            fps: DEFAULT_FPS,
            resolution: DEFAULT_RESOLUTION,
            depth: true,
            keep_failed: true,
            frames: Frames::Video,
        }
    }
}

/// A loaded job file: its effective text (after overrides) and its model.
#[derive(Clone, Debug)]
pub struct JobFile {
    /// Where it came from, as given (used in messages).
    pub path: PathBuf,
    /// The effective text, after `--set` overrides.
    pub text: String,
    /// The deserialized model.
    pub spec: JobSpec,
    /// The `--set` overrides applied, in order.
    pub overrides: Vec<String>,
    /// For each line of `text`, the line of the file it came from (`None`: an override made it).
    origin: Vec<Option<usize>>,
}

impl JobFile {
    /// Reads `path` and applies `overrides` (`key.path=value`, TOML values; bare
    /// words are taken as strings).
    pub fn load(path: &Path, overrides: &[String]) -> Result<JobFile, JobError> {
        let text = std::fs::read_to_string(path).map_err(|reason| JobError::Io {
            path: path.display().to_string(),
            reason,
        })?;
        JobFile::parse(path, &text, overrides)
    }

    /// Like [`JobFile::load`], for text already in memory; `path` names it in messages.
    pub fn parse(path: &Path, text: &str, overrides: &[String]) -> Result<JobFile, JobError> {
        let (effective, origin) = if overrides.is_empty() {
            let lines = text.split('\n').count();
            (text.to_string(), (1..=lines).map(Some).collect())
        } else {
            let effective = apply_overrides(path, text, overrides)?;
            let origin = line_origins(text, &effective);
            (effective, origin)
        };
        let spec = match toml::from_str::<JobSpec>(&effective) {
            Ok(spec) => spec,
            Err(e) => {
                let offset = e.span().map_or(0, |s| s.start);
                let message = e.message().trim_end().to_string();
                return Err(locate(
                    path, &effective, &origin, overrides, offset, message,
                ));
            }
        };
        let job = JobFile {
            path: path.to_path_buf(),
            text: effective,
            spec,
            overrides: overrides.to_vec(),
            origin,
        };
        crate::validate::job(&job)?;
        Ok(job)
    }

    /// Resolves names, checks types and the initial state, and compiles the task.
    pub fn compile(&self) -> Result<Task, JobError> {
        Task::compile(self)
    }

    /// An error at byte `offset` of the effective text: located in the file, or
    /// blamed on the `--set` flag that wrote that line.
    pub fn error_at(&self, offset: usize, message: impl Into<String>) -> JobError {
        locate(
            &self.path,
            &self.text,
            &self.origin,
            &self.overrides,
            offset,
            message.into(),
        )
    }

    /// An error at the value of `key` (a dotted path; numbers index arrays), or at
    /// the nearest enclosing table that is written out.
    pub fn error_at_key(&self, key: &str, message: impl Into<String>) -> JobError {
        self.error_at(self.offset_of(key), message)
    }

    /// Byte offset of the value of `key` in the effective text (0 if not written).
    pub fn offset_of(&self, key: &str) -> usize {
        let Ok(doc) = toml_edit::Document::parse(self.text.as_str()) else {
            return 0;
        };
        let parts: Vec<&str> = key.split('.').collect();
        table_span(doc.as_table(), &parts).unwrap_or(0)
    }
}

/// An error at byte `offset` of the effective text `text`, whose lines came from
/// the file (`origin[i]` = its line) or from an override (`None`).
fn locate(
    path: &Path,
    text: &str,
    origin: &[Option<usize>],
    overrides: &[String],
    offset: usize,
    message: String,
) -> JobError {
    let (line, column) = line_column(text, offset);
    match origin.get(line - 1).copied().flatten() {
        Some(file_line) => JobError::Invalid {
            path: path.display().to_string(),
            line: file_line,
            column,
            message,
        },
        None => JobError::Override {
            setting: override_behind(overrides, text, offset),
            message,
        },
    }
}

/// Which `--set` flag wrote byte `offset` of the effective text `text`.
///
/// Each flag's key path is looked up in `text` itself, so the answer does not
/// depend on what the lines look like: the flag whose key and value hold
/// `offset` (the last such, as later flags overwrite earlier ones), else the one
/// whose key and value are on its line, else the first whose key path passes
/// through `offset` or its line (the flag that created a table such as `[a.b]`
/// for `a.b.c=1`). Only when none does is the flag guessed from the line's text.
fn override_behind(overrides: &[String], text: &str, offset: usize) -> String {
    let offset = offset.min(text.len());
    let line_start = text
        .get(..offset)
        .and_then(|t| t.rfind('\n'))
        .map_or(0, |i| i + 1);
    let line_end = text
        .get(offset..)
        .and_then(|t| t.find('\n'))
        .map_or(text.len(), |i| offset + i);
    let holds = |r: &Range<usize>| r.start <= offset && offset < r.end.max(r.start + 1);
    let on_line = |r: &Range<usize>| r.start <= line_end && r.end > line_start;
    if let Ok(doc) = toml_edit::Document::parse(text) {
        let written: Vec<Written> = overrides
            .iter()
            .map(|setting| Written::by(doc.as_table(), setting))
            .collect();
        let leaf = |test: &dyn Fn(&Range<usize>) -> bool| {
            written
                .iter()
                .rposition(|w| w.leaf.as_ref().is_some_and(test))
        };
        let path = |test: &dyn Fn(&Range<usize>) -> bool| {
            written.iter().position(|w| w.path.iter().any(test))
        };
        let found = leaf(&holds)
            .or_else(|| leaf(&on_line))
            .or_else(|| path(&holds))
            .or_else(|| path(&on_line));
        if let Some(i) = found {
            return overrides[i].clone();
        }
    }
    // Not found in the text (it did not parse, or the key is not there): the
    // last flag whose key's final part appears on the line.
    let line = text.get(line_start..line_end).unwrap_or("");
    overrides
        .iter()
        .rev()
        .find(|s| line.contains(key_of(s).rsplit('.').next().unwrap_or_default()))
        .or(overrides.last())
        .cloned()
        .unwrap_or_default()
}

/// The key of a `key=value` setting.
fn key_of(setting: &str) -> &str {
    setting.split_once('=').map_or(setting, |(k, _)| k).trim()
}

/// Where one `--set` flag's writing is in the effective text, as byte ranges.
struct Written {
    /// Its last key and the value it set.
    leaf: Option<Range<usize>>,
    /// The keys and table headers along its key path before that.
    path: Vec<Range<usize>>,
}

impl Written {
    fn by(root: &toml_edit::Table, setting: &str) -> Written {
        let parts: Vec<&str> = key_of(setting).split('.').collect();
        let mut written = Written {
            leaf: None,
            path: Vec::new(),
        };
        written.walk(root, &parts);
        written
    }

    /// Follows `parts` the way `set_in_table` does.
    fn walk(&mut self, table: &dyn toml_edit::TableLike, parts: &[&str]) {
        let Some((first, rest)) = parts.split_first() else {
            return;
        };
        let Some((key, item)) = table.get_key_value(first) else {
            return;
        };
        if rest.is_empty() {
            let start = key.span().or_else(|| item.span()).map(|s| s.start);
            let end = item.span().or_else(|| key.span()).map(|s| s.end);
            self.leaf = start.zip(end).map(|(s, e)| s..e.max(s));
            return;
        }
        self.path.extend(key.span());
        if let toml_edit::Item::ArrayOfTables(array) = item {
            // Not the array's span: that covers every one of its tables.
            let entry = rest.split_first().and_then(|(index, rest)| {
                let entry = array.get(index.parse::<usize>().ok()?)?;
                Some((entry, rest))
            });
            if let Some((entry, rest)) = entry {
                self.path.extend(entry.span());
                self.walk(entry, rest);
            }
        } else if let Some(child) = item.as_table_like() {
            if let toml_edit::Item::Table(t) = item {
                self.path.extend(t.span()); // its `[header]`
            }
            self.walk(child, rest);
        }
    }
}

fn invalid(path: &Path, text: &str, offset: usize, message: String) -> JobError {
    let (line, column) = line_column(text, offset);
    JobError::Invalid {
        path: path.display().to_string(),
        line,
        column,
        message,
    }
}

/// Start of the deepest written item along `parts` inside `table`.
fn table_span(table: &toml_edit::Table, parts: &[&str]) -> Option<usize> {
    let here = table.span().map(|s| s.start);
    let Some((first, rest)) = parts.split_first() else {
        return here;
    };
    let deeper = table.get(first).and_then(|item| item_span(item, rest));
    deeper.or(here)
}

fn item_span(item: &toml_edit::Item, parts: &[&str]) -> Option<usize> {
    match item {
        toml_edit::Item::Table(t) => table_span(t, parts),
        toml_edit::Item::Value(v) => value_span(v, parts),
        toml_edit::Item::ArrayOfTables(a) => {
            let here = a.span().map(|s| s.start);
            let Some((first, rest)) = parts.split_first() else {
                return here;
            };
            let deeper = first
                .parse::<usize>()
                .ok()
                .and_then(|i| a.get(i))
                .and_then(|t| table_span(t, rest));
            deeper.or(here)
        }
        toml_edit::Item::None => None,
    }
}

fn value_span(value: &toml_edit::Value, parts: &[&str]) -> Option<usize> {
    let here = value.span().map(|s| s.start);
    let Some((first, rest)) = parts.split_first() else {
        return here;
    };
    let deeper = match value {
        toml_edit::Value::Array(a) => first
            .parse::<usize>()
            .ok()
            .and_then(|i| a.get(i))
            .and_then(|v| value_span(v, rest)),
        toml_edit::Value::InlineTable(t) => t.get(first).and_then(|v| value_span(v, rest)),
        _ => None,
    };
    deeper.or(here)
}

/// For each line of `effective`, the 1-based line of `original` it is a copy of,
/// by a longest-common-subsequence alignment of lines; `None` for lines an
/// override wrote. toml_edit keeps untouched lines verbatim, so this is exact
/// for them.
fn line_origins(original: &str, effective: &str) -> Vec<Option<usize>> {
    let a: Vec<&str> = original.split('\n').collect();
    let b: Vec<&str> = effective.split('\n').collect();
    let (n, m) = (a.len(), b.len());
    // lcs[i][j]: LCS length of a[i..] and b[j..]; job files are small.
    let mut lcs = vec![0u32; (n + 1) * (m + 1)];
    let at = |i: usize, j: usize| i * (m + 1) + j;
    for i in (0..n).rev() {
        for j in (0..m).rev() {
            lcs[at(i, j)] = if a[i] == b[j] {
                lcs[at(i + 1, j + 1)] + 1
            } else {
                lcs[at(i + 1, j)].max(lcs[at(i, j + 1)])
            };
        }
    }
    let mut origin = vec![None; m];
    let (mut i, mut j) = (0, 0);
    while i < n && j < m {
        if a[i] == b[j] {
            origin[j] = Some(i + 1);
            i += 1;
            j += 1;
        } else if lcs[at(i + 1, j)] >= lcs[at(i, j + 1)] {
            i += 1;
        } else {
            j += 1;
        }
    }
    origin
}

/// 1-based line and column (in characters) of byte `offset`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// Applies `key.path=value` edits with toml_edit, which keeps the layout of the
/// rest of the file, so locations in later messages still match the file.
fn apply_overrides(path: &Path, text: &str, overrides: &[String]) -> Result<String, JobError> {
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| {
        let offset = e.span().map_or(0, |s| s.start);
        invalid(path, text, offset, e.message().to_string())
    })?;
    for setting in overrides {
        let fail = |message: String| JobError::Override {
            setting: setting.clone(),
            message,
        };
        let (key, raw) = setting.split_once('=').ok_or_else(|| {
            fail("expected key=value, e.g. dataset.demos_per_transition=2".into())
        })?;
        let parts: Vec<&str> = key.trim().split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(fail(
                "the key has an empty part; write it as dotted names, e.g. dataset.seed=3".into(),
            ));
        }
        // A TOML value (`2`, `true`, `"text"`, `[1, 2]`); a bare word is a string.
        // Text that starts like a number, a string, an array or a table must parse
        // as one: `01` is a mistake, not the string "01".
        let raw = raw.trim();
        let value: toml_edit::Value = match raw.parse() {
            Ok(v) => v,
            Err(e) if raw.starts_with(|c: char| c.is_ascii_digit() || "+-.\"'[{".contains(c)) => {
                let why = e.to_string();
                let why = why
                    .lines()
                    .rev()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("");
                return Err(fail(format!(
                    "`{raw}` is not a TOML value ({}); quote text, e.g. {key}='\"{raw}\"'",
                    why.trim().trim_start_matches("^").trim()
                )));
            }
            Err(_) => toml_edit::Value::from(raw),
        };
        set_in_table(doc.as_table_mut(), &parts, value).map_err(fail)?;
    }
    Ok(doc.to_string())
}

/// Sets `parts` (a dotted path) inside `table`, creating missing tables;
/// a number after an array of tables selects one of its tables.
fn set_in_table(
    table: &mut dyn toml_edit::TableLike,
    parts: &[&str],
    value: toml_edit::Value,
) -> Result<(), String> {
    let Some((first, rest)) = parts.split_first() else {
        return Err("empty key".into());
    };
    if rest.is_empty() {
        if matches!(table.get(first), Some(i) if i.is_table_like() || i.is_array_of_tables()) {
            return Err(format!("`{first}` is a table; set one of its keys instead"));
        }
        table.insert(first, toml_edit::Item::Value(value));
        return Ok(());
    }
    if table.get(first).is_none() {
        table.insert(first, toml_edit::Item::Table(toml_edit::Table::new()));
    }
    match table.get_mut(first) {
        Some(toml_edit::Item::ArrayOfTables(array)) => {
            let (index, rest) = rest.split_first().unwrap_or((&"", &[]));
            let index: usize = index
                .parse()
                .map_err(|_| format!("`{first}` is an array of tables: follow it with an index"))?;
            if rest.is_empty() {
                return Err(format!(
                    "`{first}.{index}` is a table; set one of its keys, e.g. {first}.{index}.name=..."
                ));
            }
            let len = array.len();
            let entry = array.get_mut(index).ok_or_else(|| {
                format!("`{first}.{index}` is out of range (the array has {len})")
            })?;
            set_in_table(entry, rest, value)
        }
        Some(item) => match item.as_table_like_mut() {
            Some(child) => set_in_table(child, rest, value),
            None => Err(format!("`{first}` is not a table")),
        },
        None => Err(format!("cannot create `{first}`")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = r#"
[task]
name = "mini"

[[entities]]
name = "a"

[[positions]]
name = "p"
kind = "set"

[[positions]]
name = "q"
kind = "set"

[initial]
p = ["a"]

[[operations]]
name = "move_{entity}_to_{to}"
goal = "move the {entity} to {to}"
"#;

    fn parse(text: &str, overrides: &[&str]) -> Result<JobFile, JobError> {
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        JobFile::parse(Path::new("mini.toml"), text, &overrides)
    }

    #[test]
    fn overrides_set_values_and_create_tables() {
        let job = parse(
            MINI,
            &["dataset.demos_per_transition=2", "task.description=hello"],
        )
        .expect("parses");
        assert_eq!(job.spec.dataset.demos_per_transition, 2);
        assert_eq!(job.spec.task.description, "hello");
        let job = parse(
            MINI,
            &["operations.0.goal=\"go {to}\"", "plan.search_steps=5"],
        )
        .expect("parses");
        assert_eq!(job.spec.operations[0].goal.get_ref(), "go {to}");
        assert_eq!(job.spec.plan.search_steps, 5);
    }

    #[test]
    fn bad_overrides_are_named() {
        let e = parse(MINI, &["dataset.demos_per_transition"]).expect_err("no =");
        assert!(
            e.to_string()
                .starts_with("--set dataset.demos_per_transition:"),
            "{e}"
        );
        let e = parse(MINI, &["task.name.x=1"]).expect_err("not a table");
        assert!(e.to_string().contains("not a table"), "{e}");
        let e = parse(MINI, &["operations.7.goal=x"]).expect_err("out of range");
        assert!(e.to_string().contains("out of range"), "{e}");
        let e = parse(MINI, &["dataset.demos_per_transition=many"]).expect_err("type");
        assert!(e.to_string().contains("invalid type"), "{e}");
    }

    #[test]
    fn malformed_toml_and_unknown_keys_have_locations() {
        let e = parse("[task]\nname = = \"x\"\n", &[]).expect_err("malformed");
        let JobError::Invalid { line, column, .. } = e else {
            panic!("{e}")
        };
        assert_eq!((line, column), (2, 8));
        let text = MINI.replace(
            "kind = \"set\"\n\n[initial]",
            "kind = \"set\"\ncolour = 1\n\n[initial]",
        );
        let e = parse(&text, &[]).expect_err("unknown key");
        let msg = e.to_string();
        assert!(
            msg.starts_with("mini.toml:15:1:") && msg.contains("unknown field `colour`"),
            "{msg}"
        );
    }

    #[test]
    fn line_column_counts_characters() {
        assert_eq!(line_column("ab\ncdé f", 0), (1, 1));
        assert_eq!(line_column("ab\ncdé f", 3), (2, 1));
        assert_eq!(line_column("ab\ncdé f", "ab\ncdé ".len()), (2, 5));
    }
}
