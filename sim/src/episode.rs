//! Closed-loop episodes for policies that act frame by frame, as trajectory
//! datasets record them (what the Gymnasium environment `leap_env` steps).
//!
//! An episode starts from a scene of a transition's source state (or, for a
//! whole puzzle, of the initial state), drawn from a seed as the demos' are.
//! Each step applies one trajectory action (six joint targets and suction,
//! [`trajectory::apply_action`]) over one frame's physics steps. It is judged
//! as a demo is, whenever nothing is held: the classifier must see the
//! transition's next state with the entity within the task's tolerance (or
//! the puzzle's goal state); an entity at no position, or a transition's
//! scene in a third state, ends it as a failure.

use std::sync::Arc;

use leap_common::ids::{StateId, TransitionId};
use leap_scene::classify;
use leap_scene::kinematics::Joints;
use leap_scene::pose::PoseDict;
use thiserror::Error;

use crate::render::{self, Camera, Image};
use crate::runner::{SimError, Simulator};
use crate::trajectory::{self, ACTION_LEN, Action, Frame, STATE_LEN};
use crate::world::World;

/// What an episode must reach.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Goal {
    /// The next state of one transition, from a scene of its source state.
    Transition(TransitionId),
    /// A state, from a scene of the initial state (the job file's `[goal]`).
    Puzzle(StateId),
}

/// How episodes are observed and how long they may run.
#[derive(Clone, Debug)]
pub struct Settings {
    /// The cameras drawn each step, in order.
    pub cameras: Vec<Camera>,
    /// Physics steps per frame (the job's `dataset.fps`).
    pub steps_per_frame: u64,
    /// Steps after which an episode is truncated.
    pub max_steps: u32,
}

/// What one step did.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The episode ended: its goal reached, or failed for good.
    pub terminated: bool,
    /// The step budget ran out first.
    pub truncated: bool,
    /// The goal was reached.
    pub success: bool,
    /// Why it failed, where it ended in a failure.
    pub failure: Option<String>,
}

/// Why a step was refused.
#[derive(Debug, Error, PartialEq)]
pub enum StepError {
    /// An action not of the trajectory's shape, or not finite.
    #[error("{0}")]
    Action(String),
    /// A step after the episode ended.
    #[error("the episode has ended (terminated or truncated); call reset() before stepping again")]
    Ended,
}

/// A transition's source state and language goal, or why there is none.
fn transition_of(sim: &Simulator, t: TransitionId) -> Result<(StateId, String), SimError> {
    let transitions = &sim.machine.transitions;
    let transition = transitions.get(t.0 as usize).ok_or_else(|| {
        SimError::NoSuch(format!(
            "transition {t} does not exist (the task has {}: 0 to {})",
            transitions.len(),
            transitions.len().saturating_sub(1)
        ))
    })?;
    Ok((transition.from, transition.goal.clone()))
}

/// Joint targets are kept within the UR5's range.
const JOINT_LIMIT: f64 = 2.0 * std::f64::consts::PI;

/// One episode in progress.
pub struct Episode {
    sim: Arc<Simulator>,
    world: World,
    goal: Goal,
    text: String,
    steps: u32,
    ended: bool,
    settings: Settings,
}

impl Episode {
    /// An episode of transition `t` from the scene of its source state that
    /// `seed` draws.
    pub fn of_transition(
        sim: Arc<Simulator>,
        t: TransitionId,
        seed: u64,
        settings: Settings,
    ) -> Result<Episode, SimError> {
        let (from, text) = transition_of(&sim, t)?;
        let world = sim.world(&sim.spawn(from, seed)?);
        Ok(Episode::new(
            sim,
            world,
            Goal::Transition(t),
            text,
            settings,
        ))
    }

    /// An episode of transition `t` from a stored scene of its source state
    /// (a dataset's `states/seed-N.json` entry), checked to be that state.
    pub fn of_transition_from(
        sim: Arc<Simulator>,
        t: TransitionId,
        dict: &PoseDict,
        settings: Settings,
    ) -> Result<Episode, SimError> {
        let (from, text) = transition_of(&sim, t)?;
        let model = &sim.model;
        if let Some(missing) = model
            .entities
            .iter()
            .map(|e| &e.name)
            .chain(model.fixed.iter().map(|f| &f.name))
            .find(|name| !dict.contains_key(*name))
        {
            return Err(SimError::NoSuch(format!(
                "the stored scene has no pose for `{missing}`; it is not one of this task's"
            )));
        }
        let world = sim.world(dict);
        let seen =
            classify::observe(model, &world.poses(model)).map(|s| classify::normalize(model, &s));
        if seen != Some(classify::normalize(model, sim.stacks(from))) {
            return Err(SimError::NoSuch(format!(
                "the stored scene is not of transition {t}'s source state ({})",
                sim.machine.states[from.0 as usize].name
            )));
        }
        Ok(Episode::new(
            sim,
            world,
            Goal::Transition(t),
            text,
            settings,
        ))
    }

    /// An episode of the whole puzzle, from the scene of the initial state
    /// that `seed` draws to the job file's `[goal]` (without one, the
    /// reachable state farthest away).
    pub fn of_puzzle(
        sim: Arc<Simulator>,
        seed: u64,
        settings: Settings,
    ) -> Result<Episode, SimError> {
        let machine = &sim.machine;
        let path = machine.whole_puzzle();
        let target = path.last().map_or(machine.initial_state, |t| {
            machine.transitions[t.0 as usize].to
        });
        // The job file's description says the puzzle in words.
        let text = if machine.description.trim().is_empty() {
            format!(
                "solve {}: reach {}",
                machine.task, machine.states[target.0 as usize].name
            )
        } else {
            machine.description.trim().to_string()
        };
        let world = sim.world(&sim.spawn(machine.initial_state, seed)?);
        Ok(Episode::new(
            sim,
            world,
            Goal::Puzzle(target),
            text,
            settings,
        ))
    }

    fn new(
        sim: Arc<Simulator>,
        world: World,
        goal: Goal,
        text: String,
        settings: Settings,
    ) -> Episode {
        Episode {
            sim,
            world,
            goal,
            text,
            steps: 0,
            ended: false,
            settings,
        }
    }

    /// The simulator it runs in.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// What the episode must reach.
    pub fn goal(&self) -> Goal {
        self.goal
    }

    /// Its language goal: the transition's, or the job file's description
    /// of the puzzle.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Steps taken.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The robot's state now, as trajectory datasets record
    /// `observation.state`.
    pub fn state(&self) -> [f32; STATE_LEN] {
        trajectory::state(&Frame::of(&self.world))
    }

    /// The cameras' views now, one per camera of the settings, in order.
    pub fn views(&self, views: &mut Vec<(&'static str, Image)>) {
        let poses = self.world.poses(&self.sim.model);
        render::views_into(
            &self.sim.model,
            &poses,
            &self.world.joints,
            &self.settings.cameras,
            views,
        );
    }

    /// The state the classifier sees now, if it is one of the machine's.
    pub fn seen_state(&self) -> Option<StateId> {
        let model = &self.sim.model;
        let seen = classify::observe(model, &self.world.poses(model))?;
        let seen = classify::normalize(model, &seen);
        (0..self.sim.machine.states.len())
            .map(|s| StateId(s as u32))
            .find(|&s| classify::normalize(model, self.sim.stacks(s)) == seen)
    }

    /// Applies `action` (six joint targets in radians, then suction: on
    /// above 0.5) over one frame and judges the scene.
    pub fn step(&mut self, action: &[f32]) -> Result<Step, StepError> {
        if self.ended {
            return Err(StepError::Ended);
        }
        let action = parse_action(action)?;
        trajectory::apply_action(&mut self.world, &action, self.settings.steps_per_frame);
        self.steps += 1;
        let (success, failure) = match self.judge() {
            Verdict::Pending => (false, None),
            Verdict::Reached => (true, None),
            Verdict::Failed(why) => (false, Some(why)),
        };
        let terminated = success || failure.is_some();
        let truncated = !terminated && self.steps >= self.settings.max_steps;
        self.ended = terminated || truncated;
        Ok(Step {
            terminated,
            truncated,
            success,
            failure,
        })
    }

    /// The scene judged as a demo's landing is, while nothing is held.
    fn judge(&self) -> Verdict {
        if self.world.held.is_some() {
            return Verdict::Pending;
        }
        let model = &self.sim.model;
        let Some(seen) = classify::observe(model, &self.world.poses(model)) else {
            return Verdict::Failed(
                "an entity is at no position (it fell off or lies between slots)".into(),
            );
        };
        let seen = classify::normalize(model, &seen);
        let same = |s: StateId| classify::normalize(model, self.sim.stacks(s)) == seen;
        match self.goal {
            Goal::Puzzle(target) if same(target) => Verdict::Reached,
            Goal::Puzzle(_) => Verdict::Pending,
            Goal::Transition(t) => {
                let transition = &self.sim.machine.transitions[t.0 as usize];
                if same(transition.from) {
                    return Verdict::Pending;
                }
                if !same(transition.to) {
                    return Verdict::Failed(format!(
                        "the scene is in another state than the transition's next one{}",
                        self.seen_state()
                            .map(|s| format!(": {}", self.sim.machine.states[s.0 as usize].name))
                            .unwrap_or_default()
                    ));
                }
                // In the next state: the piece that landed must be within
                // the tolerance (it may still be settled by the policy).
                let op = &model.task.operations[transition.operation.0 as usize];
                let to = usize::from(op.to);
                let landed = (0..model.entities.len())
                    .filter(|&e| model.task.interchangeable(e as u8, op.entity))
                    .map(|e| crate::primitive::slot_error(model, &self.world, e, to))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                match landed {
                    Some((distance, dyaw, _))
                        if crate::expert::landing_failure(model, true, distance, dyaw)
                            .is_none() =>
                    {
                        Verdict::Reached
                    }
                    _ => Verdict::Pending,
                }
            }
        }
    }
}

enum Verdict {
    Pending,
    Reached,
    Failed(String),
}

/// An action of the trajectory's shape: joints kept within the arm's range.
fn parse_action(action: &[f32]) -> Result<Action, StepError> {
    if action.len() != ACTION_LEN {
        return Err(StepError::Action(format!(
            "an action is {ACTION_LEN} numbers (six joint targets in radians, then suction 0 or 1), not {}",
            action.len()
        )));
    }
    if let Some(i) = action.iter().position(|v| !v.is_finite()) {
        return Err(StepError::Action(format!(
            "action[{i}] is {}, not a finite number",
            action[i]
        )));
    }
    let joints: Joints =
        std::array::from_fn(|j| f64::from(action[j]).clamp(-JOINT_LIMIT, JOINT_LIMIT));
    Ok(Action {
        joints,
        suction: action[ACTION_LEN - 1] > 0.5,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_of_another_shape_or_not_finite_are_refused() {
        assert!(
            matches!(parse_action(&[0.0; 6]), Err(StepError::Action(m)) if m.contains("not 6"))
        );
        let mut a = [0.0f32; ACTION_LEN];
        a[2] = f32::NAN;
        assert!(
            matches!(parse_action(&a), Err(StepError::Action(m)) if m.contains("action[2] is NaN"))
        );
        a[2] = 100.0;
        a[6] = 0.7;
        let parsed = parse_action(&a).expect("finite");
        assert_eq!(parsed.joints[2], JOINT_LIMIT);
        assert!(parsed.suction);
    }
}
