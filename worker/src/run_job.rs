//! Runs one build job through the simulator into its output bytes: a state
//! configuration file (stage 1) or a Parquet shard (stage 2). Nothing is written
//! here: the worker sends the [`JobOutput`] (bytes and report) to the
//! coordinator, which checks and commits it. Inputs (a seed's stage-1 file) come
//! from the caller, fetched from the coordinator.

use std::collections::BTreeMap;
use std::sync::mpsc;

use anyhow::{Context, bail};
use leap_common::ids::{StateId, TransitionId};
use leap_common::job_file::{DatasetMode, DatasetSpec};
pub use leap_common::jobs::state_config_path;
use leap_common::jobs::{Job, JobKind};
use leap_dataset::manifest::{Artifact, Failure};
use leap_dataset::schema::{ACTION_LEN, DemoRow, Provenance, colour_key, depth_key};
use leap_dataset::shard::{ShardInfo, ShardWriter, sha256_hex};
use leap_dataset::stats::Moments;
pub use leap_protocol::messages::{JobOutput, JobReport};
use leap_sim::encode;

use crate::camera_encoding;
use leap_sim::pose::PoseDict;
use leap_sim::profile::{self, Stage};
use leap_sim::render;
use leap_sim::runner::Simulator;
use serde::{Deserialize, Serialize};

/// How a state's configuration came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConfigSource {
    /// Reached by the expert walking a coverage path.
    Walk,
    /// Placed directly in the seed's layout: the state is unreachable, or the walk's
    /// step into it failed verification.
    Placed,
}

/// One state's stored configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateConfig {
    /// The state.
    pub state: StateId,
    /// How it was obtained.
    pub source: ConfigSource,
    /// Its pose dictionary.
    pub poses: PoseDict,
}

/// The state dictionary of one seed (`states/seed-NNNNNN.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StateConfigs {
    /// The seed.
    pub seed: u64,
    /// One entry per state, by state id.
    pub states: Vec<StateConfig>,
}

/// Everything a job reads besides itself.
pub struct JobContext<'a> {
    /// The task's simulator.
    pub sim: &'a Simulator,
    /// The `[dataset]` table.
    pub spec: &'a DatasetSpec,
    /// Goal strings in task-index order.
    pub tasks: &'a [String],
    /// Called after each demo (progress).
    pub on_demo: &'a (dyn Fn() + Sync),
    /// Whether the job is no longer wanted (its build cancelled or over, its
    /// lease lost): asked before each demo and each coverage walk, and the job
    /// stops with [`Abandoned`].
    pub abandoned: &'a (dyn Fn() -> bool + Sync),
}

/// A job stopped because nobody wants its output any more.
#[derive(Debug)]
pub struct Abandoned {
    /// How far it got: `3 of 92 demos`, `12.5 s of training`.
    pub after: String,
}

impl Abandoned {
    /// Stopped after `done` of `of` `unit`.
    pub fn after(done: u64, of: u64, unit: &str) -> Abandoned {
        Abandoned {
            after: format!("{done} of {of} {unit}"),
        }
    }
}

impl std::fmt::Display for Abandoned {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "abandoned after {}: nobody wants its output any more",
            self.after
        )
    }
}

impl std::error::Error for Abandoned {}

/// A job's input files by path (inside the dataset folder).
pub type Inputs<'a> = &'a dyn Fn(&str) -> anyhow::Result<std::sync::Arc<Vec<u8>>>;

/// Runs a job into its output bytes and report.
pub fn run_job(ctx: &JobContext<'_>, job: &Job, inputs: Inputs<'_>) -> anyhow::Result<JobOutput> {
    match job.kind {
        JobKind::StateConfigs { seed } => state_configs(ctx, job, seed),
        JobKind::Demos {
            seed,
            first,
            count,
            first_episode,
            ..
        } => demos(ctx, job, inputs, seed, first, count, first_episode),
        // The protocol's own test job: no work, no output.
        JobKind::Noop { .. } => Ok(JobOutput::new(empty_report(job), Vec::new())),
        JobKind::Train { .. } | JobKind::Eval { .. } => {
            bail!("a training job reached a simulation worker; start one with `worker --train`")
        }
    }
}

fn empty_report(job: &Job) -> JobReport {
    JobReport::empty(&job.id)
}

/// Stage 1: walk every coverage path from one random initial scene.
fn state_configs(ctx: &JobContext<'_>, job: &Job, seed: u64) -> anyhow::Result<JobOutput> {
    let sim = ctx.sim;
    let machine = &sim.machine;
    let layout = sim.model.random_layout(seed)?;
    let settled = |stacks: &[Vec<u8>]| -> anyhow::Result<PoseDict> {
        let dict = sim.model.place(&layout, stacks)?;
        Ok(sim.world(&dict).poses(&sim.model))
    };
    let mut configs: BTreeMap<u32, (ConfigSource, PoseDict)> = BTreeMap::new();
    let initial = machine.initial_state;
    configs.insert(
        initial.0,
        (ConfigSource::Walk, settled(sim.stacks(initial))?),
    );
    let walks = machine.coverage.paths.len() as u64;
    for (k, path) in machine.coverage.paths.iter().enumerate() {
        if (ctx.abandoned)() {
            return Err(Abandoned::after(k as u64, walks, "coverage walks").into());
        }
        let mut at = initial.0;
        for t in &path.transitions {
            let to = machine.transitions[t.0 as usize].to.0;
            if !configs.contains_key(&to) {
                let from_poses = &configs[&at].1;
                let outcome = sim.run_transition(*t, from_poses)?;
                let entry = if outcome.success {
                    (ConfigSource::Walk, outcome.poses)
                } else {
                    tracing::warn!(
                        seed,
                        transition = t.0,
                        "walk step failed ({:?}); placing state {to} directly",
                        outcome.failure
                    );
                    (ConfigSource::Placed, settled(sim.stacks(StateId(to)))?)
                };
                configs.insert(to, entry);
            }
            at = to;
        }
    }
    for s in &machine.states {
        if let std::collections::btree_map::Entry::Vacant(slot) = configs.entry(s.id.0) {
            slot.insert((ConfigSource::Placed, settled(sim.stacks(s.id))?));
        }
    }
    let file = StateConfigs {
        seed,
        states: configs
            .into_iter()
            .map(|(id, (source, poses))| StateConfig {
                state: StateId(id),
                source,
                poses,
            })
            .collect(),
    };
    let bytes = profile::time(Stage::Write, || serde_json::to_vec(&file))?;
    let mut report = empty_report(job);
    report.state_config = Some(Artifact {
        path: job.output.clone(),
        sha256: sha256_hex(&bytes),
    });
    Ok(JobOutput::new(report, bytes))
}

fn pose7(p: &leap_sim::pose::Pose) -> [f32; 7] {
    let [x, y, z] = p.position;
    let [qx, qy, qz, qw] = p.quaternion;
    [x, y, z, qx, qy, qz, qw].map(|v| v as f32)
}

/// A seed's stored state configurations (none in random-placement mode,
/// whose scenes are spawned per demo).
fn stage1(
    ctx: &JobContext<'_>,
    inputs: Inputs<'_>,
    seed: u64,
) -> anyhow::Result<Option<StateConfigs>> {
    if ctx.spec.mode == DatasetMode::RandomPlacement {
        return Ok(None);
    }
    let path = state_config_path(seed);
    let bytes = inputs(&path).with_context(|| format!("cannot read the stage-1 output {path}"))?;
    Ok(Some(
        serde_json::from_slice(&bytes).with_context(|| format!("{path} is corrupt"))?,
    ))
}

/// The scene a demo of transition `t` starts from: the source state's stored
/// configuration, or in random-placement mode a fresh random scene per
/// (seed, transition), as GenSim resets per demo.
pub(crate) fn start_scene(
    sim: &Simulator,
    configs: Option<&StateConfigs>,
    seed: u64,
    t: u32,
) -> anyhow::Result<PoseDict> {
    let transition = &sim.machine.transitions[t as usize];
    Ok(match configs {
        Some(c) => c.states[transition.from.0 as usize].poses.clone(),
        None => sim
            .model
            .spawn_random_placement(seed.wrapping_mul(1_000_003).wrapping_add(u64::from(t)))?,
    })
}

/// A demo's outcome in the shard's report: its failure if it failed, its
/// operation's count, its episode and goal. Returns the goal's task index.
pub(crate) fn book_demo(
    ctx: &JobContext<'_>,
    report: &mut JobReport,
    random: bool,
    seed: u64,
    t: u32,
    episode: i64,
    outcome: &leap_sim::expert::Outcome,
) -> i64 {
    let sim = ctx.sim;
    let transition = &sim.machine.transitions[t as usize];
    let op = &sim.machine.operations[transition.operation.0 as usize];
    let goal = transition.goal.clone();
    let task_index = ctx.tasks.iter().position(|g| *g == goal).unwrap_or(0) as i64;
    if !outcome.success {
        report.failures.push(Failure {
            episode_index: episode,
            transition: if random { -1 } else { i64::from(t) },
            operation: op.name.clone(),
            seed: seed as i64,
            reason: outcome.failure.clone().unwrap_or_default(),
        });
    }
    *report
        .demos_per_operation
        .entry(op.name.clone())
        .or_default() += 1;
    report.episodes.push((episode, goal));
    task_index
}

/// Stage 2: one shard of demos.
///
/// Simulation and encoding run as a pipeline of two threads: demo k's PNGs and
/// statistics are made while demo k+1 simulates, with two observation buffers
/// passed back and forth (fresh 6 MB images per demo cost about a third of the
/// rendering). Rows and statistics come in the demos' order, so the bytes are
/// those of one thread.
fn demos(
    ctx: &JobContext<'_>,
    job: &Job,
    inputs: Inputs<'_>,
    seed: u64,
    first: u32,
    count: u32,
    first_episode: u64,
) -> anyhow::Result<JobOutput> {
    let configs = stage1(ctx, inputs, seed)?;
    if ctx.spec.trajectory() {
        return crate::trajectory_job::demos(
            ctx,
            job,
            configs.as_ref(),
            seed,
            first,
            count,
            first_episode,
        );
    }
    let mut report = empty_report(job);
    let (to_encode, encode_queue) = mpsc::channel::<(render::Observation, DemoRow)>();
    let (give_back, free) = mpsc::channel::<render::Observation>();
    for _ in 0..2 {
        give_back
            .send(render::Observation::default())
            .expect("the receiver is held here");
    }
    let profiled = profile::enabled();
    let rows = std::thread::scope(|scope| -> anyhow::Result<Vec<DemoRow>> {
        let encoder = std::thread::Builder::new()
            .name("encode".into())
            .spawn_scoped(scope, move || {
                profile::enable(profiled);
                let mut rows = Vec::with_capacity(count as usize);
                let mut stats = BTreeMap::new();
                for (observation, mut row) in encode_queue {
                    profile::time(Stage::Encode, || {
                        encode_demo(&observation, &mut row, &mut stats)
                    });
                    rows.push(row);
                    // Refused only once the simulation has stopped: nothing to reuse.
                    let _ = give_back.send(observation);
                }
                (rows, stats, profile::take())
            })?;
        let simulated = (|| -> anyhow::Result<()> {
            for (k, t) in (first..first + count).enumerate() {
                if (ctx.abandoned)() {
                    return Err(Abandoned::after(k as u64, u64::from(count), "demos").into());
                }
                let mut observation = free.recv().context("the encoding thread stopped")?;
                let row = simulate_demo(
                    ctx,
                    configs.as_ref(),
                    seed,
                    t,
                    first_episode + k as u64,
                    &mut observation,
                    &mut report,
                )?;
                to_encode
                    .send((observation, row))
                    .context("the encoding thread stopped")?;
                (ctx.on_demo)();
            }
            Ok(())
        })();
        drop(to_encode);
        let (rows, stats, times) = encoder
            .join()
            .map_err(|_| anyhow::anyhow!("the encoding thread panicked"))?;
        profile::add(times);
        simulated?;
        report.stats = stats;
        Ok(rows)
    })?;
    let bytes = profile::time(Stage::Write, || {
        ShardWriter::new(ctx.spec.cameras).encode(&rows)
    })?;
    report.shard = Some(ShardInfo {
        path: job.output.clone(),
        rows: rows.len() as u64,
        bytes: bytes.len() as u64,
        sha256: sha256_hex(&bytes),
    });
    Ok(JobOutput::new(report, bytes))
}

/// One demo of transition `t`: the scene rebuilt and observed into
/// `observation`, the operation executed, its bookkeeping in `report`; the row
/// it returns has no images yet ([`encode_demo`] adds them).
fn simulate_demo(
    ctx: &JobContext<'_>,
    configs: Option<&StateConfigs>,
    seed: u64,
    t: u32,
    episode: u64,
    observation: &mut render::Observation,
    report: &mut JobReport,
) -> anyhow::Result<DemoRow> {
    let sim = ctx.sim;
    let random = configs.is_none();
    let transition = &sim.machine.transitions[t as usize];
    let op = &sim.machine.operations[transition.operation.0 as usize];
    let dict = start_scene(sim, configs, seed, t)?;
    let world = sim.world(&dict);
    profile::time(Stage::Render, || {
        render::observe_into(
            &sim.model,
            &world.poses(&sim.model),
            &world.joints,
            ctx.spec.cameras,
            observation,
        )
    });
    let outcome = if random {
        sim.execute_operation(TransitionId(t), world)?
    } else {
        sim.execute(TransitionId(t), world)?
    };
    let episode = episode as i64;
    let goal = transition.goal.clone();
    let task_index = book_demo(ctx, report, random, seed, t, episode, &outcome);
    let mut action = [0f32; ACTION_LEN];
    action[..7].copy_from_slice(&pose7(&outcome.pick));
    action[7..].copy_from_slice(&pose7(&outcome.place));
    let Provenance {
        transition: transition_id,
        from_state,
        to_state,
        from_name,
        to_name,
    } = Provenance::of(&sim.machine, transition, random);
    Ok(DemoRow {
        episode_index: episode,
        task_index,
        goal,
        colormap_png: Vec::new(),
        heightmap_png: Vec::new(),
        cameras: Vec::new(),
        action,
        transition: transition_id,
        operation_id: i64::from(op.id.0),
        operation: op.name.clone(),
        from_state,
        to_state,
        from_name,
        to_name,
        seed: seed as i64,
        success: outcome.success,
        failure: outcome.failure.unwrap_or_default(),
        sim_steps: outcome.sim_steps as i64,
    })
}

/// A demo's PNGs into its row, and the feature statistics LeRobot's
/// meta/stats.json needs, both of the samples the PNGs store (depths and
/// heights in whole millimetres).
fn encode_demo(
    observation: &render::Observation,
    row: &mut DemoRow,
    stats: &mut BTreeMap<String, Moments>,
) {
    let h = &observation.heightmap;
    let heights = encode::units(&h.height, 1e-3);
    stats
        .entry("observation.image".into())
        .or_default()
        .add_image(&h.rgb, 3, 1.0 / 255.0);
    stats
        .entry("observation.heightmap".into())
        .or_default()
        .add_image(&heights, 1, 1.0);
    stats
        .entry("action".into())
        .or_default()
        .add_vector(&row.action.map(f64::from));
    for (name, image) in &observation.cameras {
        let mut rgb_stats = stats.remove(&colour_key(name)).unwrap_or_default();
        let mut depth_stats = stats.remove(&depth_key(name)).unwrap_or_default();
        row.cameras.push(camera_encoding::encode_camera(
            name,
            image,
            &mut rgb_stats,
            &mut depth_stats,
        ));
        stats.insert(colour_key(name), rgb_stats);
        stats.insert(depth_key(name), depth_stats);
    }
    row.colormap_png = encode::png_rgb(h.cols, h.rows, &h.rgb);
    row.heightmap_png = encode::png_units(h.cols, h.rows, &heights);
}
