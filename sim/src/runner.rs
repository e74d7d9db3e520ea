//! One task's simulator: the planned machine plus its scene, ready to spawn states
//! and execute transitions. What workers and the evaluation hold per job file.

use leap_common::ids::{StateId, TransitionId};
use leap_common::job_file::JobFile;
use leap_common::smsl::{self, Smsl};
use thiserror::Error;

use leap_scene::assets::AssetSource;
use leap_scene::model::{SceneError, SceneModel, check_capacity};
use leap_scene::pose::PoseDict;

use crate::classify;
use crate::expert::{self, Outcome};
use crate::primitive::{self, Action};
use crate::profile::{self, Stage};
use crate::trajectory::{self, Frame, Recorder};
use crate::world::World;

/// Why a simulator could not be set up.
#[derive(Debug, Error)]
pub enum SimError {
    /// The job file was rejected.
    #[error(transparent)]
    Job(#[from] leap_common::job_file::JobError),
    /// Planning failed.
    #[error(transparent)]
    Plan(#[from] smsl::PlanError),
    /// The scene was rejected.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// An id out of range.
    #[error("{0}")]
    NoSuch(String),
}

/// A task's machine and scene.
pub struct Simulator {
    /// The scene model.
    pub model: SceneModel,
    /// The planned SMSL machine.
    pub machine: Smsl,
    stacks: Vec<Vec<Vec<u8>>>,
}

impl Simulator {
    /// Compiles, plans and resolves the scene of a job file, assets read
    /// relative to it.
    pub fn new(job: &JobFile) -> Result<Simulator, SimError> {
        Simulator::with_assets(job, &AssetSource::of_job(job))
    }

    /// Like [`Simulator::new`], with the assets from `assets`.
    pub fn with_assets(job: &JobFile, assets: &AssetSource) -> Result<Simulator, SimError> {
        let task = job.compile()?;
        let machine = smsl::plan(&task)?;
        let model = SceneModel::with_assets(job, &task, assets)?;
        check_capacity(job, &model, &machine)?;
        let index = |name: &str| {
            task.entities
                .iter()
                .position(|e| e.name == name)
                .unwrap_or(0) as u8
        };
        let stacks = machine
            .states
            .iter()
            .map(|s| {
                s.placement
                    .iter()
                    .map(|p| p.iter().map(|n| index(n)).collect())
                    .collect()
            })
            .collect();
        Ok(Simulator {
            model,
            machine,
            stacks,
        })
    }

    /// Per position, the entities of a state, bottom to top.
    pub fn stacks(&self, state: StateId) -> &[Vec<u8>] {
        &self.stacks[state.0 as usize]
    }

    /// A random scene of `state` from `seed`.
    pub fn spawn(&self, state: StateId, seed: u64) -> Result<PoseDict, SimError> {
        if state.0 as usize >= self.stacks.len() {
            return Err(SimError::NoSuch(format!(
                "state {state} does not exist (the task has {})",
                self.stacks.len()
            )));
        }
        Ok(self.model.spawn(self.stacks(state), seed)?)
    }

    /// Rebuilds the scene from `dict`, settles it, and executes transition `t`.
    pub fn run_transition(&self, t: TransitionId, dict: &PoseDict) -> Result<Outcome, SimError> {
        let world = self.world(dict);
        self.execute(t, world)
    }

    /// The settled world of a pose dictionary, arm at home.
    pub fn world(&self, dict: &PoseDict) -> World {
        let mut world = profile::time(Stage::Rebuild, || {
            World::build(&self.model, dict, self.model.home_joints())
        });
        profile::time(Stage::Settle, || world.settle(5, 300));
        if world.at_rest() {
            world.sleep_entities();
        }
        world
    }

    /// Executes transition `t` in an already built world; success means reaching
    /// its target state.
    pub fn execute(&self, t: TransitionId, mut world: World) -> Result<Outcome, SimError> {
        self.run_operation(t, &mut world, true)
    }

    /// Executes transition `t`'s operation in a random-placement scene (no state
    /// to reach: success is the entity landing on its destination).
    pub fn execute_operation(
        &self,
        t: TransitionId,
        mut world: World,
    ) -> Result<Outcome, SimError> {
        self.run_operation(t, &mut world, false)
    }

    /// The scripted expert's pick and place for transition `t` in `world`, as a
    /// policy action (what `--policy expert` replays).
    pub fn expert_action(&self, t: TransitionId, world: &World) -> Result<Action, SimError> {
        let (op, transition) = self.operation_of(t)?;
        let (entity, next) = self.landing(transition, world);
        Ok(primitive::expert_action(
            &self.model,
            world,
            entity,
            usize::from(op.to),
            Some(&next),
        ))
    }

    /// The entity transition `transition` moves in `world` and the next
    /// state as it lands. For an operation over a kind that is the member
    /// the scene holds at the source (the top of a stack, the first in a
    /// set): a scene reached by earlier moves may hold another member there
    /// than the planned placement names, as any member may have moved
    /// before. The next state is the source state with that member moved;
    /// comparisons treat members alike.
    fn landing(
        &self,
        transition: &leap_common::smsl::SmslTransition,
        world: &World,
    ) -> (usize, std::borrow::Cow<'_, [Vec<u8>]>) {
        let task = &self.model.task;
        let op = &task.operations[transition.operation.0 as usize];
        let planned = transition
            .moves
            .as_ref()
            .and_then(|name| task.entities.iter().position(|e| &e.name == name));
        let (Some(planned), Some(from)) = (planned, op.from) else {
            return (
                usize::from(op.entity),
                std::borrow::Cow::Borrowed(self.stacks(transition.to)),
            );
        };
        let from = usize::from(from);
        let of_kind = |e: u8| task.interchangeable(e, planned as u8);
        let seen = classify::observe(&self.model, &world.poses(&self.model));
        let moved = seen
            .as_ref()
            .and_then(|stacks| {
                let there = &stacks[from];
                if self.model.positions[from].stacked {
                    there.last().copied().filter(|&e| of_kind(e))
                } else {
                    there.iter().copied().find(|&e| of_kind(e))
                }
            })
            .map_or(planned, usize::from);
        // The planned source with the two members' names swapped: the same
        // multiset, with `moved` at the source.
        let swap = |e: u8| match usize::from(e) {
            x if x == moved => planned as u8,
            x if x == planned => moved as u8,
            _ => e,
        };
        let mut next: Vec<Vec<u8>> = self
            .stacks(transition.from)
            .iter()
            .map(|stack| stack.iter().map(|&e| swap(e)).collect())
            .collect();
        for stack in &mut next {
            stack.retain(|&e| usize::from(e) != moved);
        }
        for stack in next
            .iter_mut()
            .zip(&self.model.positions)
            .filter(|(_, p)| !p.stacked)
        {
            stack.0.sort_unstable();
        }
        let to = &mut next[usize::from(op.to)];
        to.push(moved as u8);
        if !self.model.positions[usize::from(op.to)].stacked {
            to.sort_unstable();
        }
        (moved, std::borrow::Cow::Owned(next))
    }

    /// Executes a policy's `action` for transition `t` and scores it: success
    /// means reaching the transition's next state within tolerance.
    pub fn execute_action(
        &self,
        t: TransitionId,
        mut world: World,
        action: &Action,
    ) -> Result<Outcome, SimError> {
        let (op, transition) = self.operation_of(t)?;
        let settle_steps = world.steps;
        let (entity, next) = self.landing(transition, &world);
        let mut outcome = primitive::execute_action(
            &self.model,
            &mut world,
            action,
            entity,
            usize::from(op.to),
            &next,
        );
        outcome.sim_steps += settle_steps;
        Ok(outcome)
    }

    fn operation_of(
        &self,
        t: TransitionId,
    ) -> Result<
        (
            &leap_common::task::Operation,
            &leap_common::smsl::SmslTransition,
        ),
        SimError,
    > {
        let transition = self.transition(t)?;
        Ok((
            &self.model.task.operations[transition.operation.0 as usize],
            transition,
        ))
    }

    /// Like [`Simulator::execute`] (or, with `to_state` false,
    /// [`Simulator::execute_operation`]), recording a frame every
    /// `steps_per_frame` physics steps from the start: the demo as a trajectory.
    pub fn execute_recorded(
        &self,
        t: TransitionId,
        mut world: World,
        steps_per_frame: u64,
        to_state: bool,
    ) -> Result<(Outcome, Vec<Frame>), SimError> {
        Recorder::install(&mut world, steps_per_frame);
        let outcome = self.run_operation(t, &mut world, to_state)?;
        Ok((outcome, world.take_frames()))
    }

    /// Replays a trajectory's actions in the settled world of `dict`, one
    /// frame of `steps_per_frame` steps each, then lets the scene settle;
    /// returns the world (its poses and what the classifier sees of them are
    /// the replay's end state).
    pub fn replay(
        &self,
        dict: &PoseDict,
        actions: &[trajectory::Action],
        steps_per_frame: u64,
    ) -> World {
        let mut world = self.world(dict);
        for a in actions {
            trajectory::apply_action(&mut world, a, steps_per_frame);
        }
        world.settle(5, 600);
        world
    }

    fn transition(&self, t: TransitionId) -> Result<&leap_common::smsl::SmslTransition, SimError> {
        self.machine.transitions.get(t.0 as usize).ok_or_else(|| {
            SimError::NoSuch(format!(
                "transition {t} does not exist (the task has {})",
                self.machine.transitions.len()
            ))
        })
    }

    fn run_operation(
        &self,
        t: TransitionId,
        world: &mut World,
        to_state: bool,
    ) -> Result<Outcome, SimError> {
        let transition = self.transition(t)?;
        let op = &self.model.task.operations[transition.operation.0 as usize];
        let settle_steps = world.steps;
        let (entity, next) = self.landing(transition, world);
        let expected = to_state.then_some(&*next);
        let mut outcome = profile::time(Stage::Execute, || {
            expert::execute(&self.model, world, entity, usize::from(op.to), expected)
        });
        outcome.sim_steps += settle_steps;
        Ok(outcome)
    }
}
