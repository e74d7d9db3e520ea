//! `trainer eval`: closed-loop evaluation in the simulator, as the paper scores.
//!
//! For each operation, `episodes` times: a reachable source state of one of its
//! transitions is rebuilt from a seed never used in training, the policy sees
//! the top-down observation and the goal, its pick and place run through the
//! simulator's primitive (the expert's motions and tolerances), and the episode
//! succeeds if the transition's next state is reached within tolerance. The
//! score is the mean over operations of their success rates.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use leap_common::ids::TransitionId;
use leap_common::job_file::JobFile;
use leap_sim::primitive::Action;
use leap_sim::render;
use leap_sim::runner::Simulator;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde_json::json;
use tch::{Device, Tensor, nn};

use crate::config::Saved;
use crate::data::{self, COLS, Decoded, ROWS};
use crate::model::Transporter;
use crate::train::ModelFiles;
use crate::vocab::Vocabulary;

/// Who acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyKind {
    /// The trained model (`--model`).
    Model,
    /// The scripted expert's own pick and place (checks the scoring).
    Expert,
    /// Uniformly random picks and places (the floor).
    Random,
}

/// What `eval` needs.
pub struct EvalArgs {
    /// The model folder (for `--policy model`).
    pub model: Option<PathBuf>,
    /// The job file.
    pub job: PathBuf,
    /// Overrides of the job file.
    pub overrides: Vec<String>,
    /// Episodes per operation.
    pub episodes: u32,
    /// First evaluation seed (default: far from every training seed).
    pub seed: Option<u64>,
    /// Who acts.
    pub policy: PolicyKind,
    /// Print one JSON object.
    pub json: bool,
    /// Write the per-operation bar chart.
    pub plot: Option<PathBuf>,
    /// Whole puzzles to roll out after the per-operation episodes.
    pub rollouts: u32,
    /// Where the model runs.
    pub device: Device,
}

struct Learned {
    net: Transporter,
    vocab: Vocabulary,
    saved: Saved,
    _vs: nn::VarStore,
}

enum Policy {
    Model(Box<Learned>),
    Expert,
    Random(Box<ChaCha8Rng>),
}

impl Policy {
    fn act(
        &mut self,
        sim: &Simulator,
        t: TransitionId,
        world: &leap_sim::world::World,
        device: Device,
    ) -> anyhow::Result<Action> {
        let obs = render::observe(&sim.model, &world.poses(&sim.model), &world.joints, false);
        let h = &obs.heightmap;
        let decoded = Decoded {
            rgb: h.rgb.clone(),
            height_mm: data::to_mm(&h.height),
        };
        // The surface height under a model pixel: the highest point of its block.
        let surface = |row: i64, col: i64, scale: usize| -> f64 {
            let mut top = 0f32;
            for dr in 0..scale {
                for dc in 0..scale {
                    let (r, c) = (row as usize * scale + dr, col as usize * scale + dc);
                    if r < ROWS && c < COLS {
                        top = top.max(h.height[r * COLS + c]);
                    }
                }
            }
            f64::from(top)
        };
        let to_action = |pick: (i64, i64), place: (i64, i64, i64), rotations: i64, scale: usize| {
            let (px, py) = data::point_of(pick.0, pick.1, scale);
            let (qx, qy) = data::point_of(place.1, place.2, scale);
            Action {
                pick: [px, py, surface(pick.0, pick.1, scale)],
                pick_yaw: 0.0,
                place: [qx, qy, surface(place.1, place.2, scale)],
                place_yaw: place.0 as f64 * std::f64::consts::TAU / rotations as f64,
            }
        };
        match self {
            Policy::Expert => Ok(sim.expert_action(t, world)?),
            Policy::Random(rng) => {
                let mut pixel = |n: usize| (rng.next_u64() % n as u64) as i64;
                let pick = (pixel(ROWS), pixel(COLS));
                let place = (pixel(8), pixel(ROWS), pixel(COLS));
                Ok(to_action(pick, place, 8, 1))
            }
            Policy::Model(m) => {
                let c = &m.saved.model;
                let (rows, cols) = c.image_size();
                let input = Tensor::from_slice(&data::input(&decoded, c.scale))
                    .reshape([1, data::CHANNELS, rows, cols])
                    .to_device(device);
                let goal = &sim.machine.transitions[t.0 as usize].goal;
                let tokens = Tensor::from_slice(&m.vocab.encode(goal, c.max_words as usize))
                    .reshape([1, c.max_words])
                    .to_device(device);
                let (pick, place) = tch::no_grad(|| m.net.act(&input, &tokens));
                Ok(to_action(pick, place, c.rotations, c.scale))
            }
        }
    }
}

fn load_model(
    dir: &Path,
    sim: &Simulator,
    job: &JobFile,
    device: Device,
) -> anyhow::Result<Learned> {
    let files = ModelFiles::new(dir);
    let saved = files.read_config()?;
    let ops: Vec<String> = sim
        .machine
        .operations
        .iter()
        .map(|o| o.name.clone())
        .collect();
    if saved.task != sim.machine.task || saved.operations != ops {
        bail!(
            "the model in {} was trained on task `{}` ({} operations); {} describes `{}` ({} operations){}: evaluate a model on the task it learned",
            dir.display(),
            saved.task,
            saved.operations.len(),
            job.path.display(),
            sim.machine.task,
            ops.len(),
            if saved.task == sim.machine.task {
                ", whose operations differ"
            } else {
                ""
            }
        );
    }
    let vocab = Vocabulary::from_words(saved.vocabulary.clone());
    let mut vs = nn::VarStore::new(device);
    let net = Transporter::new(&vs.root(), &saved.model, vocab.size());
    vs.load(files.weights())
        .with_context(|| format!("cannot load {}", files.weights().display()))?;
    Ok(Learned {
        net,
        vocab,
        saved,
        _vs: vs,
    })
}

/// One operation's score.
struct Score {
    successes: u32,
    episodes: u32,
    failures: BTreeMap<String, u32>,
}

/// How the whole-puzzle rollouts went.
struct Rollouts {
    puzzles: u32,
    solved: u32,
    steps: usize,
    done_steps: u64,
    target: String,
    /// Whether `target` is the job's `[goal]` (else the farthest state).
    to_goal: bool,
}

/// Rolls the policy out over whole puzzles: each step from the scene the
/// previous one left; a puzzle counts as solved only if every step succeeds.
fn roll_out(
    sim: &Simulator,
    policy: &mut Policy,
    count: u32,
    first_seed: u64,
    device: Device,
) -> anyhow::Result<Rollouts> {
    // Initial -> [goal] (without one, the farthest state).
    let path = sim.machine.whole_puzzle();
    let target = path
        .last()
        .map(|t| sim.machine.transitions[t.0 as usize].to)
        .unwrap_or(sim.machine.initial_state);
    let mut out = Rollouts {
        puzzles: count,
        solved: 0,
        steps: path.len(),
        done_steps: 0,
        target: sim.machine.states[target.0 as usize].name.clone(),
        to_goal: sim.machine.goal_state.is_some(),
    };
    for r in 0..u64::from(count) {
        let mut dict = sim.spawn(sim.machine.initial_state, first_seed + r)?;
        let mut all = true;
        for &t in &path {
            let world = sim.world(&dict);
            let action = policy.act(sim, t, &world, device)?;
            let outcome = sim.execute_action(t, world, &action)?;
            if !outcome.success {
                all = false;
                break;
            }
            out.done_steps += 1;
            dict = outcome.poses;
        }
        out.solved += u32::from(all);
    }
    Ok(out)
}

/// Evaluates and prints the scores.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    let job = JobFile::load(&args.job, &args.overrides)?;
    let sim = Simulator::new(&job)?;
    let mut policy = match args.policy {
        PolicyKind::Model => {
            let dir = args
                .model
                .as_ref()
                .context("--policy model needs --model MODEL_DIR")?;
            Policy::Model(Box::new(load_model(dir, &sim, &job, args.device)?))
        }
        PolicyKind::Expert => Policy::Expert,
        PolicyKind::Random => {
            Policy::Random(Box::new(ChaCha8Rng::seed_from_u64(args.seed.unwrap_or(7))))
        }
    };
    let seen: Vec<i64> = match &policy {
        Policy::Model(m) => m
            .saved
            .train_seeds
            .iter()
            .chain(&m.saved.validation_seeds)
            .copied()
            .collect(),
        _ => Vec::new(),
    };
    let first = args
        .seed
        .unwrap_or_else(|| 1_000_000 + seen.iter().copied().max().unwrap_or(0).max(0) as u64);
    let ops = sim.machine.operations.len() as u64;
    let last = first + ops * u64::from(args.episodes) + u64::from(args.rollouts);
    if let Some(s) = seen
        .iter()
        .find(|&&s| s >= 0 && (first..last).contains(&(s as u64)))
    {
        bail!(
            "--seed {first} would evaluate on seed {s}, which the model was trained on; pick seeds outside its training seeds"
        );
    }
    let unreachable: std::collections::BTreeSet<u32> = sim
        .machine
        .coverage
        .unreachable_states
        .iter()
        .map(|s| s.0)
        .collect();
    let mut scores: Vec<(String, Score)> = Vec::new();
    for op in &sim.machine.operations {
        let candidates: Vec<&leap_common::smsl::SmslTransition> = sim
            .machine
            .transitions
            .iter()
            .filter(|t| t.operation == op.id && !unreachable.contains(&t.from.0))
            .collect();
        let mut score = Score {
            successes: 0,
            episodes: 0,
            failures: BTreeMap::new(),
        };
        for e in 0..u64::from(args.episodes) {
            if candidates.is_empty() {
                break;
            }
            let seed = first + u64::from(op.id.0) * u64::from(args.episodes) + e;
            let t = candidates[(seed % candidates.len() as u64) as usize];
            let dict = sim.spawn(t.from, seed)?;
            let world = sim.world(&dict);
            let action = policy.act(&sim, t.id, &world, args.device)?;
            let outcome = sim.execute_action(t.id, world, &action)?;
            score.episodes += 1;
            if outcome.success {
                score.successes += 1;
            } else {
                *score
                    .failures
                    .entry(outcome.failure.unwrap_or_default())
                    .or_default() += 1;
            }
        }
        scores.push((op.name.clone(), score));
    }
    let rollouts = if args.rollouts > 0 {
        let first_rollout = first + ops * u64::from(args.episodes);
        Some(roll_out(
            &sim,
            &mut policy,
            args.rollouts,
            first_rollout,
            args.device,
        )?)
    } else {
        None
    };
    let rated: Vec<(String, f64)> = scores
        .iter()
        .filter(|(_, s)| s.episodes > 0)
        .map(|(n, s)| (n.clone(), f64::from(s.successes) / f64::from(s.episodes)))
        .collect();
    let mean = rated.iter().map(|r| r.1).sum::<f64>() / rated.len().max(1) as f64;
    let policy_name = format!("{:?}", args.policy).to_lowercase();
    if let Some(path) = &args.plot {
        let title = format!(
            "{} - {policy_name}: mean success {:.3}",
            sim.machine.task, mean
        );
        let png = crate::plot::bars(&title, &rated)?;
        leap_dataset::atomic::write(path, &png)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        let per: serde_json::Map<String, serde_json::Value> = scores
            .iter()
            .map(|(n, s)| {
                let rate = if s.episodes > 0 { f64::from(s.successes) / f64::from(s.episodes) } else { 0.0 };
                (n.clone(), json!({"success_rate": rate, "episodes": s.episodes, "successes": s.successes, "failures": s.failures}))
            })
            .collect();
        let rolled = rollouts.as_ref().map(|r| {
            json!({"puzzles": r.puzzles, "solved": r.solved,
                   "solved_fraction": f64::from(r.solved) / f64::from(r.puzzles.max(1)),
                   "steps_per_puzzle": r.steps, "steps_done": r.done_steps, "target": r.target,
                   "to_goal": r.to_goal})
        });
        println!(
            "{}",
            json!({"task": sim.machine.task, "policy": policy_name, "episodes_per_operation": args.episodes,
                   "first_seed": first, "mean_success": mean, "per_operation": per, "rollouts": rolled})
        );
    } else {
        println!(
            "{} ({policy_name}): mean success {mean:.3} over {} operations, {} episodes each",
            sim.machine.task,
            rated.len(),
            args.episodes
        );
        // Operations no transition uses (states left out as unreachable)
        // have nothing to score: counted, not listed.
        for (n, s) in scores.iter().filter(|(_, s)| s.episodes > 0) {
            println!("  {n:<40} {:>3}/{:<3}", s.successes, s.episodes);
        }
        let unused = scores.iter().filter(|(_, s)| s.episodes == 0).count();
        if unused > 0 {
            println!("  ({unused} operations that no transition uses are not listed)");
        }
        if let Some(r) = &rollouts {
            println!(
                "whole puzzles ({} steps to {}): {}/{} solved, {} of {} steps done",
                r.steps,
                r.target,
                r.solved,
                r.puzzles,
                r.done_steps,
                u64::from(r.puzzles) * r.steps as u64
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hanoi_puzzle_is_the_shortest_solution_to_its_goal() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml");
        let job = JobFile::load(&path, &[]).expect("hanoi");
        let machine = leap_common::smsl::plan(&job.compile().expect("compiles")).expect("plans");
        let steps = machine.whole_puzzle();
        // Three rings: 2^3 - 1 moves, one transition after another.
        assert_eq!(steps.len(), 7);
        let mut at = machine.initial_state;
        for t in &steps {
            let t = &machine.transitions[t.0 as usize];
            assert_eq!(t.from, at);
            at = t.to;
        }
        assert_eq!(Some(at), machine.goal_state);
    }
}
