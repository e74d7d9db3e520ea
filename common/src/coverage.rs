//! Coverage paths (the paper's "Demonstration Dataset Generation"): the walks a
//! simulator takes from the initial state so that every reachable state is visited.
//!
//! First a depth-first search for one path through every reachable state, tracking
//! visited states in a bitmask and trying successors with the fewest unvisited
//! neighbours first (Warnsdorff's rule), bounded by a step budget. If it fails, the
//! shortest paths from the initial state to the leaves of a breadth-first tree:
//! every state lies on one of them, and none of them can be dropped.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::ids::{StateId, TransitionId};

/// How the paths were found.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum CoverageMethod {
    /// One path visits every reachable state.
    SinglePath,
    /// Several minimum-length paths from the initial state together cover them.
    ShortestPaths,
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
    let tree = bfs_tree(successors, initial);
    let reachable = tree.iter().filter(|t| t.is_some()).count();
    let unreachable_states: Vec<StateId> = (0..n)
        .filter(|&s| tree[s].is_none())
        .map(|s| StateId(s as u32))
        .collect();

    let (found, search_steps) = single_path(successors, initial, reachable, budget);
    let (method, paths) = match found {
        Some(path) => (CoverageMethod::SinglePath, vec![path]),
        None => (CoverageMethod::ShortestPaths, leaf_paths(&tree, initial)),
    };
    Coverage {
        method,
        paths,
        covered_states: reachable,
        unreachable_states,
        search_steps,
    }
}

/// Parent links (state, transition) of a breadth-first tree; the root points to itself.
fn bfs_tree(successors: &[Vec<(u32, u32)>], initial: u32) -> Vec<Option<(u32, u32)>> {
    let mut parent = vec![None; successors.len()];
    parent[initial as usize] = Some((initial, u32::MAX));
    let mut queue = VecDeque::from([initial]);
    while let Some(s) = queue.pop_front() {
        for &(next, t) in &successors[s as usize] {
            if parent[next as usize].is_none() {
                parent[next as usize] = Some((s, t));
                queue.push_back(next);
            }
        }
    }
    parent
}

/// Root-to-leaf paths of the breadth-first tree, deepest first.
fn leaf_paths(tree: &[Option<(u32, u32)>], initial: u32) -> Vec<CoveragePath> {
    let n = tree.len();
    let mut has_child = vec![false; n];
    for (s, p) in tree.iter().enumerate() {
        if let Some((parent, _)) = p
            && *parent as usize != s
        {
            has_child[*parent as usize] = true;
        }
    }
    let mut paths: Vec<CoveragePath> = (0..n)
        .filter(|&s| tree[s].is_some() && !has_child[s])
        .map(|leaf| {
            let mut states = vec![StateId(leaf as u32)];
            let mut transitions = Vec::new();
            let mut s = leaf as u32;
            while s != initial {
                // Every reachable non-root state has a parent in the tree.
                let Some((parent, t)) = tree[s as usize] else {
                    break;
                };
                transitions.push(TransitionId(t));
                states.push(StateId(parent));
                s = parent;
            }
            states.reverse();
            transitions.reverse();
            CoveragePath {
                states,
                transitions,
            }
        })
        .collect();
    paths.sort_by(|a, b| {
        b.states
            .len()
            .cmp(&a.states.len())
            .then(a.states.cmp(&b.states))
    });
    paths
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
                let onward = successors[next as usize]
                    .iter()
                    .filter(|(x, _)| *x != next && !is_visited(v, *x))
                    .count();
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

    /// A star: 0 -> 1, 0 -> 2, 0 -> 3 has no single path; three shortest paths.
    #[test]
    fn star_falls_back_to_leaf_paths() {
        let succ = vec![
            vec![(1, 0), (2, 1), (3, 2)],
            vec![],
            vec![],
            vec![],
            vec![(0, 3)],
        ];
        let c = plan(&succ, 0, 1000);
        assert_eq!(c.method, CoverageMethod::ShortestPaths);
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
        assert_eq!(c.method, CoverageMethod::ShortestPaths);
        assert_eq!(c.paths.len(), 1);
    }
}
