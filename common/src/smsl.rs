//! The SMSL planner: the paper's indirect generation, as code.
//!
//! 1. Enumerate candidate states as the Cartesian product of entity positions (and,
//!    for free stacks, their orders), streaming: only states that pass the state
//!    constraints are kept.
//! 2. For every state and operation, check the operation's precondition and the
//!    transition constraints, apply it, and keep the transition if the resulting
//!    state is valid.
//! 3. Plan coverage paths from the initial state ([`crate::coverage`]).
//!
//! [`Smsl`] is the serialisable result (`coordinator plan --out smsl.json`).

use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::coverage::{self, Coverage};
use crate::expr::{Bindings, EvalError};
use crate::ids::{OperationId, StateId, TransitionId};
use crate::job_file::Unreachable;
use crate::task::{Layout, Occupancy, Task, sort_stack};

/// Why planning failed.
#[derive(Debug, Error)]
pub enum PlanError {
    /// A constraint could not be evaluated on some state.
    // `why` is said in the message, so it is not also the error's source
    // (a report of the chain would say it twice).
    #[error("{constraint} ({location}) fails on state {state}: {why}")]
    Eval {
        /// Which constraint.
        constraint: String,
        /// Where it is written.
        location: String,
        /// The readable state name.
        state: String,
        /// Why.
        why: EvalError,
    },
    /// The candidate space is larger than `[plan] max_candidates` (counted before
    /// enumerating anything).
    #[error(
        "{entities} entities on {positions} positions give {count} candidate states to enumerate, more than plan.max_candidates = {limit}; fix the order of stacks with `order_by`, use fewer entities or positions, or raise the limit with --set plan.max_candidates=N"
    )]
    TooManyCandidates {
        /// Entities of the task.
        entities: usize,
        /// Positions of the task.
        positions: usize,
        /// The candidate count, formatted.
        count: String,
        /// The limit.
        limit: u64,
    },
    /// More valid states or transitions than the plan may hold in memory.
    #[error(
        "more than {limit} valid {what} (plan.max_{what}); holding them takes about {bytes} or more; add constraints, shrink the task, or raise the limit with --set plan.max_{what}=N"
    )]
    TooLarge {
        /// `states` or `transitions`.
        what: &'static str,
        /// The limit.
        limit: u64,
        /// Estimated memory at the limit, formatted.
        bytes: String,
    },
    /// No state passed the constraints (cannot happen for a compiled task, whose
    /// initial state is checked; kept for tasks built in code).
    #[error("the task has no states: every candidate violates a state constraint")]
    NoStates,
    /// The initial state is not among the enumerated states (a compiled task
    /// rules this out; it would be a bug in the enumeration).
    #[error(
        "internal error: the initial state was not enumerated; please report it with the job file"
    )]
    InitialMissing,
    /// `[goal]` is a valid state that no sequence of operations reaches.
    #[error(
        "{location}: the goal state {goal} cannot be reached from the initial state; fix [goal], [initial] or the constraints ({reachable} of {states} states are reachable)"
    )]
    GoalUnreachable {
        /// Where `[goal]` is written.
        location: String,
        /// Its readable name.
        goal: String,
        /// States reachable from the initial one.
        reachable: usize,
        /// Valid states.
        states: usize,
    },
}

/// A state of the machine.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct SmslState {
    /// Dense id, in enumeration order.
    pub id: StateId,
    /// Readable name, e.g. `blue[] red[] brown[green,yellow,gray]`.
    pub name: String,
    /// Per position (in the order of [`Smsl::positions`]), entities bottom to top.
    pub placement: Vec<Vec<String>>,
}

/// An operation of the machine.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct SmslOperation {
    /// Dense id, in template order.
    pub id: OperationId,
    /// Unique name.
    pub name: String,
    /// The moved entity (for an operation over a kind, its first member; the
    /// transition says which member moves).
    pub entity: String,
    /// The kind of interchangeable pieces it moves, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// The required source position, if fixed.
    pub from: Option<String>,
    /// The destination.
    pub to: String,
}

/// A valid transition `from --operation--> to` with its language goal.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct SmslTransition {
    /// Dense id, ordered by source state then operation.
    pub id: TransitionId,
    /// Source state.
    pub from: StateId,
    /// The operation.
    pub operation: OperationId,
    /// Resulting state.
    pub to: StateId,
    /// The language goal, e.g. "move the gray ring to the blue stand".
    pub goal: String,
    /// The entity that moves, where the operation moves a piece of a kind
    /// (whichever member lies at its source in this state); absent otherwise:
    /// the operation's entity moves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moves: Option<String>,
}

/// The serialised state machine (SMSL as JSON).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Smsl {
    /// Format version of this JSON.
    pub smsl_version: u32,
    /// Task name.
    pub task: String,
    /// Task description.
    pub description: String,
    /// Entity names, in the order of a state tuple.
    pub entities: Vec<String>,
    /// Position names.
    pub positions: Vec<String>,
    /// The initial state.
    pub initial_state: StateId,
    /// The state a whole puzzle must reach (`[goal]`), if named.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_state: Option<StateId>,
    /// All valid states.
    pub states: Vec<SmslState>,
    /// All operations.
    pub operations: Vec<SmslOperation>,
    /// All valid transitions.
    pub transitions: Vec<SmslTransition>,
    /// Coverage paths from the initial state.
    pub coverage: Coverage,
}

/// The current SMSL JSON format version.
pub const SMSL_VERSION: u32 = 1;

impl Smsl {
    /// States the initial one never reaches, as a sentence naming a few and
    /// the transitions that start from them; `None` where every state is
    /// reached. Legal, but usually a modelling surprise: `plan` warns, and a
    /// build says it records those transitions too.
    pub fn unreachable_report(&self) -> Option<String> {
        let unreachable = &self.coverage.unreachable_states;
        if unreachable.is_empty() {
            return None;
        }
        let names: Vec<&str> = unreachable
            .iter()
            .take(5)
            .map(|s| self.states[s.0 as usize].name.as_str())
            .collect();
        let more = if unreachable.len() > names.len() {
            format!(" and {} more", unreachable.len() - names.len())
        } else {
            String::new()
        };
        let from_them = self
            .transitions
            .iter()
            .filter(|t| unreachable.binary_search(&t.from).is_ok())
            .count();
        Some(format!(
            "{} of {} states are unreachable from the initial state ({from_them} of {} transitions start there): {}{more}",
            unreachable.len(),
            self.states.len(),
            self.transitions.len(),
            names.join("; ")
        ))
    }

    /// The shortest sequence of transitions from `from` to `to`, if any
    /// (breadth first, the first found in transition order).
    pub fn shortest_path(&self, from: StateId, to: StateId) -> Option<Vec<TransitionId>> {
        let (distance, parent) = self.breadth_first(from);
        if distance[to.0 as usize] == usize::MAX {
            return None;
        }
        Some(walk_back(&parent, to.0 as usize))
    }

    /// The whole puzzle: the shortest solution from the initial state to
    /// `[goal]`; for a job file without one, to the reachable state farthest
    /// from the initial state (the first such in state order).
    pub fn whole_puzzle(&self) -> Vec<TransitionId> {
        let start = self.initial_state;
        if let Some(goal) = self.goal_state {
            return self.shortest_path(start, goal).unwrap_or_default();
        }
        let (distance, parent) = self.breadth_first(start);
        let far = (0..self.states.len())
            .filter(|&s| distance[s] != usize::MAX)
            .max_by_key(|&s| (distance[s], std::cmp::Reverse(s)))
            .unwrap_or(start.0 as usize);
        walk_back(&parent, far)
    }

    /// Distances from `from` and the transition that first reached each state.
    fn breadth_first(&self, from: StateId) -> (Vec<usize>, Vec<Option<(usize, TransitionId)>>) {
        let n = self.states.len();
        let mut outgoing: Vec<Vec<&SmslTransition>> = vec![Vec::new(); n];
        for t in &self.transitions {
            outgoing[t.from.0 as usize].push(t);
        }
        let mut distance = vec![usize::MAX; n];
        let mut parent = vec![None; n];
        distance[from.0 as usize] = 0;
        let mut queue = std::collections::VecDeque::from([from.0 as usize]);
        while let Some(s) = queue.pop_front() {
            for t in &outgoing[s] {
                let to = t.to.0 as usize;
                if distance[to] == usize::MAX {
                    distance[to] = distance[s] + 1;
                    parent[to] = Some((s, t.id));
                    queue.push_back(to);
                }
            }
        }
        (distance, parent)
    }

    /// Number of transitions along all coverage paths.
    pub fn path_steps(&self) -> usize {
        self.coverage
            .paths
            .iter()
            .map(|p| p.transitions.len())
            .sum()
    }
}

/// Valid states in compact form: per state, the position then the level of every entity.
struct StateTable {
    entities: usize,
    data: Vec<u8>,
    index: FxHashMap<Box<[u8]>, u32>,
}

impl StateTable {
    fn len(&self) -> usize {
        self.data.len() / (2 * self.entities)
    }
    fn get(&self, id: usize) -> (&[u8], &[u8]) {
        let row = &self.data[id * 2 * self.entities..(id + 1) * 2 * self.entities];
        row.split_at(self.entities)
    }
    fn push(&mut self, key: &[u8]) {
        let id = self.len() as u32;
        self.data.extend_from_slice(key);
        self.index.insert(key.into(), id);
    }
}

/// How many candidates the enumeration visits: the Cartesian product of entity
/// positions, times every order of every free stack. Counted by dynamic
/// programming over positions (entities are labelled, so splitting `k` of them
/// off to one more position multiplies by `C(k, m)`, and a free stack of `m`
/// by `m!`), in floating point: only its size matters, and it may be astronomic.
pub fn candidate_count(task: &Task) -> f64 {
    let n = task.entities.len();
    let mut ways = vec![0.0f64; n + 1];
    ways[0] = 1.0;
    for p in &task.positions {
        let mut next = vec![0.0f64; n + 1];
        for (k, slot) in next.iter_mut().enumerate() {
            let mut choose = 1.0f64; // C(k, m)
            let mut orders = 1.0f64; // m!
            for m in 0..=k {
                if m > 0 {
                    choose = choose * (k + 1 - m) as f64 / m as f64;
                    if p.layout == Layout::Stack {
                        orders *= m as f64;
                    }
                }
                *slot += ways[k - m] * choose * orders;
            }
        }
        ways = next;
    }
    ways[n]
}

/// Rough bytes a plan holds per state and per transition (tables, names, goals),
/// for the messages of [`PlanError::TooLarge`].
fn bytes_per_state(task: &Task) -> u64 {
    let names: usize = task
        .entities
        .iter()
        .map(|e| e.name.len() + 1)
        .sum::<usize>()
        + task
            .positions
            .iter()
            .map(|p| p.named.name.len() + 2)
            .sum::<usize>();
    (2 * names + 40 * task.entities.len() + 24 * task.positions.len() + 160) as u64
}
const BYTES_PER_TRANSITION: u64 = 120;

fn human_bytes(b: f64) -> String {
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else {
        format!("{:.0} MB", b / 1e6)
    }
}

fn human_count(c: f64) -> String {
    if c < 1e12 {
        format!("{c:.0}")
    } else {
        format!("{c:.2e}")
    }
}

/// Plans the task: states, transitions and coverage paths.
pub fn plan(task: &Task) -> Result<Smsl, PlanError> {
    let candidates = candidate_count(task);
    let limit = task.plan.max_candidates;
    if candidates > limit as f64 {
        return Err(PlanError::TooManyCandidates {
            entities: task.entities.len(),
            positions: task.positions.len(),
            count: human_count(candidates),
            limit,
        });
    }
    let table = enumerate_states(task)?;
    if table.len() == 0 {
        return Err(PlanError::NoStates);
    }
    let (initial_pos, initial_level) = task.encode(&task.initial);
    let initial_key: Vec<u8> = [initial_pos, initial_level].concat();
    // The compiled task checked the initial state against the constraints.
    let initial = *table
        .index
        .get(initial_key.as_slice())
        .ok_or(PlanError::InitialMissing)?;

    let edges = transitions(task, &table)?;
    let mut coverage = cover(&table, &edges, initial, task.plan.search_steps);
    let (table, edges, initial) =
        if task.plan.unreachable == Unreachable::Skip && !coverage.unreachable_states.is_empty() {
            // The reached states alone, in their order, numbered again.
            let reduced = reachable_only(&table, &edges, initial, &coverage.unreachable_states);
            coverage = cover(&reduced.0, &reduced.1, reduced.2, task.plan.search_steps);
            reduced
        } else {
            (table, edges, initial)
        };
    let goal_state = match &task.goal {
        Some(goal) => Some(goal_state(task, &table, &coverage, goal)?),
        None => None,
    };

    let states = (0..table.len())
        .map(|id| {
            let (pos, level) = table.get(id);
            let stacks = stacks_of(task, pos, level);
            SmslState {
                id: StateId(id as u32),
                name: state_name(task, &stacks),
                placement: stacks
                    .iter()
                    .map(|s| {
                        s.iter()
                            .map(|&e| task.entities[usize::from(e)].name.clone())
                            .collect()
                    })
                    .collect(),
            }
        })
        .collect();
    let transitions = edges
        .iter()
        .enumerate()
        .map(|(t, &(from, op, to))| {
            let operation = &task.operations[op as usize];
            let (pos, level) = table.get(from as usize);
            let moved = moved_entity(task, operation, pos, level).unwrap_or(operation.entity);
            let source = pos[usize::from(moved)];
            let to_label = &task.positions[usize::from(operation.to)].named.label;
            // {onto}: the top of a stack at `to` in the source state (the
            // entity itself excluded), else the position.
            let onto = match task.positions[usize::from(operation.to)].layout {
                Layout::Set => None,
                Layout::Stack | Layout::SortedStack(_) => (0..pos.len())
                    .filter(|&e| e != usize::from(moved) && pos[e] == operation.to)
                    .max_by_key(|&e| level[e])
                    .map(|e| task.display_label(e as u8)),
            };
            let goal = operation.goal.fill_all(
                task.display_label(operation.entity),
                Some(&task.positions[usize::from(source)].named.label),
                to_label,
                onto.unwrap_or(to_label),
                &|who, attr| {
                    task.vocabulary.attribute_text(
                        who,
                        attr,
                        operation.entity,
                        source,
                        operation.to,
                    )
                },
            );
            SmslTransition {
                id: TransitionId(t as u32),
                from: StateId(from),
                operation: OperationId(op),
                to: StateId(to),
                goal,
                moves: task.kind_of[usize::from(operation.entity)]
                    .map(|_| task.entities[usize::from(moved)].name.clone()),
            }
        })
        .collect();
    Ok(Smsl {
        smsl_version: SMSL_VERSION,
        task: task.name.clone(),
        description: task.description.clone(),
        entities: task.entities.iter().map(|e| e.name.clone()).collect(),
        positions: task
            .positions
            .iter()
            .map(|p| p.named.name.clone())
            .collect(),
        initial_state: StateId(initial),
        goal_state,
        states,
        operations: task
            .operations
            .iter()
            .enumerate()
            .map(|(i, o)| SmslOperation {
                id: OperationId(i as u32),
                name: o.name.clone(),
                entity: task.entities[usize::from(o.entity)].name.clone(),
                kind: task.kind_of[usize::from(o.entity)]
                    .map(|k| task.kinds[usize::from(k)].named.name.clone()),
                from: o
                    .from
                    .map(|f| task.positions[usize::from(f)].named.name.clone()),
                to: task.positions[usize::from(o.to)].named.name.clone(),
            })
            .collect(),
        transitions,
        coverage,
    })
}

/// The transitions that lead to `at`, first to last.
fn walk_back(parent: &[Option<(usize, TransitionId)>], mut at: usize) -> Vec<TransitionId> {
    let mut path = Vec::new();
    while let Some((from, t)) = parent[at] {
        path.push(t);
        at = from;
    }
    path.reverse();
    path
}

/// Per position, entities bottom to top.
fn stacks_of(task: &Task, pos: &[u8], level: &[u8]) -> Vec<Vec<u8>> {
    let mut stacks: Vec<Vec<u8>> = vec![Vec::new(); task.positions.len()];
    for (e, &p) in pos.iter().enumerate() {
        stacks[usize::from(p)].push(e as u8);
    }
    for s in &mut stacks {
        s.sort_by_key(|&e| (level[usize::from(e)], e));
    }
    stacks
}

/// `red_land{human,sheep} boat{} green_land{wolf,grass}`; stacks use `[bottom,...,top]`.
pub fn state_name(task: &Task, stacks: &[Vec<u8>]) -> String {
    let mut name = String::new();
    for (p, stack) in stacks.iter().enumerate() {
        if p > 0 {
            name.push(' ');
        }
        let (open, close) = if task.positions[p].layout == Layout::Set {
            ('{', '}')
        } else {
            ('[', ']')
        };
        name.push_str(&task.positions[p].named.name);
        name.push(open);
        for (i, &e) in stack.iter().enumerate() {
            if i > 0 {
                name.push(',');
            }
            name.push_str(task.display_name(e));
        }
        name.push(close);
    }
    name
}

fn eval_error(
    task: &Task,
    c: &crate::task::Constraint,
    pos: &[u8],
    level: &[u8],
    why: EvalError,
) -> PlanError {
    PlanError::Eval {
        constraint: c.name.clone(),
        location: c.location.clone(),
        state: state_name(task, &stacks_of(task, pos, level)),
        why,
    }
}

/// Coverage paths over `edges` (from, operation, to) from `initial`.
fn cover(table: &StateTable, edges: &[(u32, u32, u32)], initial: u32, budget: u64) -> Coverage {
    let mut successors: Vec<Vec<(u32, u32)>> = vec![Vec::new(); table.len()];
    for (t, &(from, _, to)) in edges.iter().enumerate() {
        successors[from as usize].push((to, t as u32));
    }
    coverage::plan(&successors, initial, budget)
}

/// The states not in `unreachable` (sorted) and the transitions between
/// them, renumbered in their order; the initial state's new id.
fn reachable_only(
    table: &StateTable,
    edges: &[(u32, u32, u32)],
    initial: u32,
    unreachable: &[StateId],
) -> (StateTable, Vec<(u32, u32, u32)>, u32) {
    let mut kept = StateTable {
        entities: table.entities,
        data: Vec::new(),
        index: FxHashMap::default(),
    };
    let mut new_id = vec![u32::MAX; table.len()];
    for (id, slot) in new_id.iter_mut().enumerate() {
        if unreachable.binary_search(&StateId(id as u32)).is_err() {
            *slot = kept.len() as u32;
            let (pos, level) = table.get(id);
            kept.push(&[pos, level].concat());
        }
    }
    // A reached state's successors are reached: only `from` needs checking.
    let edges = edges
        .iter()
        .filter(|(from, _, _)| new_id[*from as usize] != u32::MAX)
        .map(|&(from, op, to)| (new_id[from as usize], op, new_id[to as usize]))
        .collect();
    (kept, edges, new_id[initial as usize])
}

/// The goal's state id, if the initial state reaches it.
fn goal_state(
    task: &Task,
    table: &StateTable,
    coverage: &Coverage,
    goal: &crate::task::Goal,
) -> Result<StateId, PlanError> {
    let (pos, level) = task.encode(&goal.stacks);
    let key: Vec<u8> = [pos, level].concat();
    // The coverage plan already knows which states the initial one reaches.
    match table.index.get(key.as_slice()) {
        Some(&id)
            if coverage
                .unreachable_states
                .binary_search(&StateId(id))
                .is_err() =>
        {
            Ok(StateId(id))
        }
        _ => Err(PlanError::GoalUnreachable {
            location: goal.location.clone(),
            goal: state_name(task, &goal.stacks),
            reachable: coverage.covered_states,
            states: table.len(),
        }),
    }
}

/// Streams the Cartesian product of positions (and free-stack orders) and keeps
/// the candidates that satisfy every state constraint.
fn enumerate_states(task: &Task) -> Result<StateTable, PlanError> {
    let n_e = task.entities.len();
    let n_p = task.positions.len();
    let mut table = StateTable {
        entities: n_e,
        data: Vec::new(),
        index: FxHashMap::default(),
    };
    let mut pos = vec![0u8; n_e];
    let mut level = vec![0u8; n_e];
    let mut occupancy = Occupancy::new(n_p);
    let mut key = vec![0u8; 2 * n_e];
    let mut stacks: Vec<Vec<u8>> = vec![Vec::new(); n_p];
    let max_states = task.plan.max_states;

    loop {
        // Group the assignment into stacks in canonical order.
        for s in &mut stacks {
            s.clear();
        }
        for (e, &p) in pos.iter().enumerate() {
            stacks[usize::from(p)].push(e as u8);
        }
        for (p, s) in stacks.iter_mut().enumerate() {
            if let Layout::SortedStack(attr) = task.positions[p].layout {
                sort_stack(s, &task.vocabulary.entity_attrs[attr]);
            }
        }
        // Every order of every free stack (lexicographic permutations, nested).
        let free: Vec<usize> = (0..n_p)
            .filter(|&p| task.positions[p].layout == Layout::Stack && stacks[p].len() > 1)
            .collect();
        loop {
            for (p, s) in stacks.iter().enumerate() {
                let ordered = task.positions[p].layout != Layout::Set;
                for (l, &e) in s.iter().enumerate() {
                    level[usize::from(e)] = if ordered { l as u8 } else { 0 };
                }
            }
            // A multiset state is enumerated once: its members in order.
            let canonical = task.is_canonical(&pos, &level);
            let mut valid = canonical;
            occupancy.fill(&pos, &level);
            let constraints = if canonical {
                &task.state_constraints[..]
            } else {
                &[]
            };
            for c in constraints {
                let env = occupancy.env(task, &pos, &level, None);
                if !c
                    .expr
                    .holds(&env)
                    .map_err(|e| eval_error(task, c, &pos, &level, e))?
                {
                    valid = false;
                    break;
                }
            }
            if valid {
                if table.len() as u64 >= max_states {
                    return Err(PlanError::TooLarge {
                        what: "states",
                        limit: max_states,
                        bytes: human_bytes((max_states * bytes_per_state(task)) as f64),
                    });
                }
                key[..n_e].copy_from_slice(&pos);
                key[n_e..].copy_from_slice(&level);
                table.push(&key);
            }
            // Advance the innermost free stack; carry into the next one.
            let mut advanced = false;
            for &p in free.iter().rev() {
                if next_permutation(&mut stacks[p]) {
                    advanced = true;
                    break;
                }
                // next_permutation wrapped it back to sorted order: carry.
            }
            if !advanced {
                break;
            }
        }
        // Advance the mixed-radix assignment (entity 0 is the most significant digit).
        let mut e = n_e;
        loop {
            if e == 0 {
                return Ok(table);
            }
            e -= 1;
            pos[e] += 1;
            if usize::from(pos[e]) < n_p {
                break;
            }
            pos[e] = 0;
        }
    }
}

/// The member that an operation over a kind moves in a state: the top of its
/// source if that is a member (stacks), else the first member there (sets);
/// `None` where none is there, or where the operation is over no kind.
fn moved_entity(task: &Task, op: &crate::task::Operation, pos: &[u8], level: &[u8]) -> Option<u8> {
    let kind = task.kind_of[usize::from(op.entity)]?;
    // Compiling refused an operation over a kind without a source.
    let from = op.from?;
    let members = &task.kinds[usize::from(kind)].members;
    let mut there = members
        .iter()
        .copied()
        .filter(|&m| pos[usize::from(m)] == from);
    if task.positions[usize::from(from)].layout == Layout::Set {
        return there.next();
    }
    let top = (0..pos.len())
        .filter(|&x| pos[x] == from)
        .max_by_key(|&x| level[x])?;
    there.find(|&m| usize::from(m) == top)
}

/// Rearranges into the next lexicographic permutation; returns false (and sorts
/// ascending) after the last one.
fn next_permutation(s: &mut [u8]) -> bool {
    let Some(i) = s.windows(2).rposition(|w| w[0] < w[1]) else {
        s.reverse();
        return false;
    };
    let j = s.iter().rposition(|&x| x > s[i]).unwrap_or(i + 1);
    s.swap(i, j);
    s[i + 1..].reverse();
    true
}

/// All valid transitions as (from, operation, to), ordered by source then operation.
fn transitions(task: &Task, table: &StateTable) -> Result<Vec<(u32, u32, u32)>, PlanError> {
    let n_e = task.entities.len();
    let mut out = Vec::new();
    let mut occupancy = Occupancy::new(task.positions.len());
    let mut next = vec![0u8; 2 * n_e];
    let mut stack: Vec<u8> = Vec::new();
    for s in 0..table.len() {
        let (pos, level) = table.get(s);
        occupancy.fill(pos, level);
        'ops: for (o, op) in task.operations.iter().enumerate() {
            let e = match moved_entity(task, op, pos, level) {
                Some(member) => usize::from(member),
                None if task.kind_of[usize::from(op.entity)].is_some() => continue,
                None => usize::from(op.entity),
            };
            let from = pos[e];
            if op.from.is_some_and(|f| f != from) || op.to == from {
                continue;
            }
            // Only the top of a stack can be picked.
            if task.positions[usize::from(from)].layout != Layout::Set
                && usize::from(occupancy.top[usize::from(from)]) != e
            {
                continue;
            }
            let bindings = Some(Bindings {
                entity: u16::from(op.entity),
                from: u16::from(from),
                to: u16::from(op.to),
            });
            let env = occupancy.env(task, pos, level, bindings);
            let checks = op
                .requires
                .iter()
                .map(|c| c.as_ref())
                .chain(&task.transition_constraints);
            for c in checks {
                if !c
                    .expr
                    .holds(&env)
                    .map_err(|err| eval_error(task, c, pos, level, err))?
                {
                    continue 'ops;
                }
            }
            // Apply: move the entity onto the destination.
            next[..n_e].copy_from_slice(pos);
            next[n_e..].copy_from_slice(level);
            next[e] = op.to;
            let to = usize::from(op.to);
            match task.positions[to].layout {
                Layout::Set => next[n_e + e] = 0,
                Layout::Stack => next[n_e + e] = occupancy.count[to],
                Layout::SortedStack(attr) => {
                    stack.clear();
                    stack.extend(
                        (0..n_e)
                            .filter(|&x| usize::from(next[x]) == to)
                            .map(|x| x as u8),
                    );
                    sort_stack(&mut stack, &task.vocabulary.entity_attrs[attr]);
                    for (l, &x) in stack.iter().enumerate() {
                        next[n_e + usize::from(x)] = l as u8;
                    }
                }
            }
            {
                let (p, l) = next.split_at_mut(n_e);
                task.canonicalize(p, l);
            }
            if let Some(&target) = table.index.get(next.as_slice()) {
                if out.len() as u64 >= task.plan.max_transitions {
                    return Err(PlanError::TooLarge {
                        what: "transitions",
                        limit: task.plan.max_transitions,
                        bytes: human_bytes(
                            (task.plan.max_transitions * BYTES_PER_TRANSITION) as f64,
                        ),
                    });
                }
                out.push((s as u32, o as u32, target));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permutations_cycle() {
        let mut s = [0u8, 1, 2];
        let mut seen = vec![s];
        while next_permutation(&mut s) {
            seen.push(s);
        }
        assert_eq!(seen.len(), 6);
        assert_eq!(s, [0, 1, 2]);
    }
}
