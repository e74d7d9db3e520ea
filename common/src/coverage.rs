//! Coverage paths (the paper's "Demonstration Dataset Generation"): the walks a
//! simulator takes from the initial state so that every reachable state is visited.
//!
//! First a depth-first search for one path through every reachable state, tracking
//! visited states in a bitmask and trying successors with the fewest unvisited
//! neighbours first (Warnsdorff's rule), bounded by a step budget. If it fails, a
//! covering walk: greedy steps to the nearest unvisited state, a new path from the
//! initial state only where nothing unvisited is reachable. Its length stays close
//! to the number of states (separate shortest paths to every leaf of a
//! breadth-first tree, the former fallback, repeat their common prefixes: Hanoi
//! with 12 rings needed 484 million steps for 531,441 states).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::ids::{StateId, TransitionId};

/// How the paths were found.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum CoverageMethod {
    /// One path visits every reachable state.
    SinglePath,
    /// A walk that steps to the nearest unvisited state, restarting at the
    /// initial state only where nothing unvisited is reachable.
    CoveringWalk,
}

/// One walk from the initial state.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct CoveragePath {
    /// Visited states, starting with the initial state.
    pub states: Vec<StateId>,
    /// Transitions taken; one fewer than states.
    pub transitions: Vec<TransitionId>,
}

/// The coverage plan.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct Coverage {
    /// Which strategy produced the paths.
    pub method: CoverageMethod,
    /// The paths.
    pub paths: Vec<CoveragePath>,
    /// Distinct states on the paths (= reachable states).
    pub covered_states: usize,
    /// States no path from the initial state reaches.
    pub unreachable_states: Vec<StateId>,
    /// Edge expansions the depth-first search used.
    pub search_steps: u64,
}

/// Plans coverage over `successors[s] = [(next state, transition), ...]`.
pub fn plan(successors: &[Vec<(u32, u32)>], initial: u32, budget: u64) -> Coverage {
    let n = successors.len();
    let reached = reachable_from(successors, initial);
    let reachable = reached.iter().filter(|&&r| r).count();
    let unreachable_states: Vec<StateId> = (0..n)
        .filter(|&s| !reached[s])
        .map(|s| StateId(s as u32))
        .collect();

    let (found, search_steps) = single_path(successors, initial, reachable, budget);
    let (method, paths) = match found {
        Some(path) => (CoverageMethod::SinglePath, vec![path]),
        None => (
            CoverageMethod::CoveringWalk,
            covering_walk(successors, initial, reachable),
        ),
    };
    Coverage {
        method,
        paths,
        covered_states: reachable,
        unreachable_states,
        search_steps,
    }
}

/// Which states a path from `initial` reaches.
fn reachable_from(successors: &[Vec<(u32, u32)>], initial: u32) -> Vec<bool> {
    let mut reached = vec![false; successors.len()];
    reached[initial as usize] = true;
    let mut queue = VecDeque::from([initial]);
    while let Some(s) = queue.pop_front() {
        for &(next, _) in &successors[s as usize] {
            if !reached[next as usize] {
                reached[next as usize] = true;
                queue.push_back(next);
            }
        }
    }
    reached
}

/// A walk through every reachable state, cut where it must start again: from
/// where it stands it steps to an unvisited successor (the one with the fewest
/// unvisited onward options, as the depth-first search chooses), else walks the
/// shortest route to the nearest unvisited state, and only where none is
/// reachable does a new path start at the initial state. Each step is a real
/// transition, so every path can be executed from the initial scene.
fn covering_walk(
    successors: &[Vec<(u32, u32)>],
    initial: u32,
    reachable: usize,
) -> Vec<CoveragePath> {
    let n = successors.len();
    let mut visited = vec![false; n];
    visited[initial as usize] = true;
    let mut remaining = reachable.saturating_sub(1);
    // Breadth-first scratch, reused: the search that reached a state last, and
    // the (state, transition) it was reached from.
    let mut seen = vec![0u32; n];
    let mut via = vec![(0u32, 0u32); n];
    let mut search = 0u32;
    let mut queue = VecDeque::new();
    let fresh = || CoveragePath {
        states: vec![StateId(initial)],
        transitions: Vec::new(),
    };
    let mut paths = Vec::new();
    let mut path = fresh();
    let mut at = initial;
    // The (state, transition) steps to the next unvisited state, reused.
    let mut route: Vec<(u32, u32)> = Vec::new();
    while remaining > 0 {
        let step = successors[at as usize]
            .iter()
            .filter(|&&(next, _)| !visited[next as usize])
            .min_by_key(|&&(next, t)| {
                let onward = unvisited_onward(successors, next, |x| visited[x as usize]);
                (onward, next, t)
            });
        route.clear();
        if let Some(&(next, t)) = step {
            route.push((next, t));
        } else {
            search += 1;
            queue.clear();
            queue.push_back(at);
            seen[at as usize] = search;
            let mut found = None;
            'search: while let Some(s) = queue.pop_front() {
                for &(next, t) in &successors[s as usize] {
                    if seen[next as usize] == search {
                        continue;
                    }
                    seen[next as usize] = search;
                    via[next as usize] = (s, t);
                    if !visited[next as usize] {
                        found = Some(next);
                        break 'search;
                    }
                    queue.push_back(next);
                }
            }
            let Some(target) = found else {
                // Nothing unvisited is reachable from here: start again at the
                // initial state, from which every state is reachable.
                paths.push(std::mem::replace(&mut path, fresh()));
                at = initial;
                continue;
            };
            let mut s = target;
            while s != at {
                let (from, t) = via[s as usize];
                route.push((s, t));
                s = from;
            }
            route.reverse();
        }
        for &(next, t) in &route {
            path.states.push(StateId(next));
            path.transitions.push(TransitionId(t));
            at = next;
        }
        visited[at as usize] = true;
        remaining -= 1;
    }
    if paths.is_empty() || !path.transitions.is_empty() {
        paths.push(path);
    }
    paths
}

/// How many successors of `s` other than itself are not yet visited: the
/// Warnsdorff key both searches order their next steps by.
fn unvisited_onward(
    successors: &[Vec<(u32, u32)>],
    s: u32,
    visited: impl Fn(u32) -> bool,
) -> usize {
    successors[s as usize]
        .iter()
        .filter(|&&(x, _)| x != s && !visited(x))
        .count()
}

/// Depth-first search for a path through `target` states; returns it and the steps used.
fn single_path(
    successors: &[Vec<(u32, u32)>],
    initial: u32,
    target: usize,
    budget: u64,
) -> (Option<CoveragePath>, u64) {
    let n = successors.len();
    let mut visited = vec![0u64; n.div_ceil(64)];
    let is_visited = |v: &[u64], s: u32| v[s as usize / 64] >> (s % 64) & 1 == 1;
    let set = |v: &mut [u64], s: u32, on: bool| {
        let bit = 1u64 << (s % 64);
        if on {
            v[s as usize / 64] |= bit;
        } else {
            v[s as usize / 64] &= !bit;
        }
    };
    // Successors of `s` not yet visited, fewest onward options first.
    let ordered = |v: &[u64], s: u32| -> Vec<(u32, u32)> {
        let mut c: Vec<(usize, u32, u32)> = successors[s as usize]
            .iter()
            .filter(|(next, _)| !is_visited(v, *next))
            .map(|&(next, t)| {
                let onward = unvisited_onward(successors, next, |x| is_visited(v, x));
                (onward, next, t)
            })
            .collect();
        c.sort_unstable();
        c.dedup_by_key(|x| x.1);
        c.into_iter().map(|(_, next, t)| (next, t)).collect()
    };

    set(&mut visited, initial, true);
    let mut states = vec![initial];
    let mut transitions: Vec<u32> = Vec::new();
    let mut frames: Vec<(Vec<(u32, u32)>, usize)> = vec![(ordered(&visited, initial), 0)];
    let mut steps = 0u64;
    while states.len() < target {
        let Some((candidates, next_index)) = frames.last_mut() else {
            return (None, steps);
        };
        if let Some(&(next, t)) = candidates.get(*next_index) {
            *next_index += 1;
            steps += 1;
            if steps > budget {
                return (None, steps);
            }
            if is_visited(&visited, next) {
                continue;
            }
            set(&mut visited, next, true);
            states.push(next);
            transitions.push(t);
            let options = ordered(&visited, next);
            frames.push((options, 0));
        } else {
            frames.pop();
            if let Some(last) = states.pop() {
                set(&mut visited, last, false);
            }
            transitions.pop();
            if states.is_empty() {
                return (None, steps);
            }
        }
    }
    let path = CoveragePath {
        states: states.into_iter().map(StateId).collect(),
        transitions: transitions.into_iter().map(TransitionId).collect(),
    };
    (Some(path), steps)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A star: 0 -> 1, 0 -> 2, 0 -> 3 has no single path; the walk restarts twice.
    #[test]
    fn star_falls_back_to_a_walk_that_restarts() {
        let succ = vec![
            vec![(1, 0), (2, 1), (3, 2)],
            vec![],
            vec![],
            vec![],
            vec![(0, 3)],
        ];
        let c = plan(&succ, 0, 1000);
        assert_eq!(c.method, CoverageMethod::CoveringWalk);
        assert_eq!(c.paths.len(), 3);
        assert_eq!(c.covered_states, 4);
        assert_eq!(c.unreachable_states, vec![StateId(4)]);
    }

    /// A cycle 0 -> 1 -> 2 -> 3 -> 0 with a chord has a single path.
    #[test]
    fn cycle_has_a_single_path() {
        let succ = vec![
            vec![(2, 4), (1, 0)],
            vec![(2, 1)],
            vec![(3, 2)],
            vec![(0, 3)],
        ];
        let c = plan(&succ, 0, 1000);
        assert_eq!(c.method, CoverageMethod::SinglePath);
        assert_eq!(c.paths[0].states.len(), 4);
    }

    /// A zero budget forces the fallback even where a single path exists.
    #[test]
    fn budget_bounds_the_search() {
        let succ = vec![vec![(1, 0)], vec![(2, 1)], vec![]];
        let c = plan(&succ, 0, 0);
        assert_eq!(c.method, CoverageMethod::CoveringWalk);
        assert_eq!(c.paths.len(), 1);
    }
}
