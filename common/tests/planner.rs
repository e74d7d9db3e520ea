//! The planner against the paper's Table I, generated tasks, and an independent count.

mod support;

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::Path;

use leap_common::coverage::CoverageMethod;
use leap_common::job_file::JobFile;
use leap_common::smsl::{self, Smsl};

fn plan_file(name: &str) -> Smsl {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../jobs")
        .join(name);
    let job = JobFile::load(&path, &[]).expect("job loads");
    smsl::plan(&job.compile().expect("job compiles")).expect("plans")
}

fn plan_text(text: &str) -> Smsl {
    let job = JobFile::parse(Path::new("generated.toml"), text, &[]).expect("job parses");
    smsl::plan(&job.compile().expect("job compiles")).expect("plans")
}

/// Every path starts at the initial state, follows real transitions, and the paths
/// together visit every reachable state.
fn assert_paths_cover(m: &Smsl) {
    let mut covered = BTreeSet::new();
    for path in &m.coverage.paths {
        assert_eq!(path.states[0], m.initial_state);
        assert_eq!(path.transitions.len() + 1, path.states.len());
        for (i, t) in path.transitions.iter().enumerate() {
            let t = &m.transitions[t.0 as usize];
            assert_eq!(
                (t.from, t.to),
                (path.states[i], path.states[i + 1]),
                "broken chain"
            );
        }
        covered.extend(path.states.iter().copied());
    }
    assert_eq!(covered.len(), m.coverage.covered_states);
    assert_eq!(
        covered.len() + m.coverage.unreachable_states.len(),
        m.states.len()
    );
    // Independent reachability: a plain graph search over the transitions.
    let mut outgoing: HashMap<_, Vec<&leap_common::smsl::SmslTransition>> = HashMap::new();
    for t in &m.transitions {
        outgoing.entry(t.from).or_default().push(t);
    }
    let mut seen = HashSet::from([m.initial_state]);
    let mut frontier = vec![m.initial_state];
    while let Some(s) = frontier.pop() {
        for t in outgoing.get(&s).into_iter().flatten() {
            if seen.insert(t.to) {
                frontier.push(t.to);
            }
        }
    }
    assert_eq!(seen.len(), covered.len());
    assert!(
        m.transitions
            .iter()
            .all(|t| !t.goal.is_empty() && !t.goal.contains('{'))
    );
}

#[test]
fn table_one_is_reproduced() {
    for (file, states, operations, transitions) in [
        ("hanoi.toml", 27, 9, 78),
        ("river.toml", 40, 16, 92),
        ("chess.toml", 90, 18, 324),
    ] {
        let m = plan_file(file);
        assert_eq!(
            (m.states.len(), m.operations.len(), m.transitions.len()),
            (states, operations, transitions),
            "{file}"
        );
        assert_paths_cover(&m);
        println!(
            "{file}: {states} states, {operations} operations, {transitions} transitions, {:?} with {} path(s), {} steps, {} unreachable",
            m.coverage.method,
            m.coverage.paths.len(),
            m.path_steps(),
            m.coverage.unreachable_states.len()
        );
    }
}

#[test]
fn names_and_goals_read_well() {
    let m = plan_file("hanoi.toml");
    let initial = &m.states[m.initial_state.0 as usize];
    assert_eq!(initial.name, "blue[] red[] brown[green,yellow,gray]");
    let first = m
        .transitions
        .iter()
        .find(|t| t.from == m.initial_state)
        .expect("the initial state has moves");
    assert!(
        first.goal.starts_with("move the gray ring to the "),
        "{}",
        first.goal
    );
    let river = plan_file("river.toml");
    let t = river
        .transitions
        .iter()
        .find(|t| t.from == river.initial_state)
        .expect("moves");
    assert!(
        t.goal.contains("from the red land to the boat"),
        "{}",
        t.goal
    );
}

#[test]
fn hanoi_with_n_rings_follows_the_closed_form() {
    for n in 4..=6u32 {
        let m = plan_text(&leap_fixtures::hanoi::hanoi_job(n as usize));
        assert_eq!(m.states.len(), 3usize.pow(n), "states for {n} rings");
        assert_eq!(
            m.transitions.len(),
            3usize.pow(n + 1) - 3,
            "transitions for {n} rings"
        );
        assert_eq!(m.operations.len(), 3 * n as usize);
        assert_paths_cover(&m);
        assert_eq!(m.coverage.method, CoverageMethod::SinglePath, "{n} rings");
    }
}

/// Blocks world, counted by a separate brute-force model: states are lists of
/// three ordered stacks; a move takes a top block to another spot.
type Arrangement = [Vec<u8>; 3];

/// Every way to put `blocks` in three free stacks, each listed bottom to top.
fn arrangements(blocks: &[u8]) -> Vec<Arrangement> {
    let Some((&first, rest)) = blocks.split_first() else {
        return vec![[vec![], vec![], vec![]]];
    };
    let mut out = Vec::new();
    for a in arrangements(rest) {
        for spot in 0..3 {
            for at in 0..=a[spot].len() {
                let mut b = a.clone();
                b[spot].insert(at, first);
                out.push(b);
            }
        }
    }
    out
}

/// The states among the arrangements of `blocks` that are `valid`, and the
/// moves of a top block to another spot between them.
fn count_stacks(blocks: &[u8], valid: impl Fn(&Arrangement) -> bool) -> (usize, usize) {
    let states: Vec<Arrangement> = arrangements(blocks).into_iter().filter(&valid).collect();
    let unique: HashSet<Arrangement> = states.iter().cloned().collect();
    assert_eq!(unique.len(), states.len());
    let mut moves = 0;
    for s in &states {
        for from in 0..3 {
            for to in 0..3 {
                if from == to || s[from].is_empty() {
                    continue;
                }
                let mut next = s.clone();
                let block = next[from].pop().expect("non-empty");
                next[to].push(block);
                if valid(&next) {
                    moves += 1;
                }
            }
        }
    }
    (states.len(), moves)
}

#[test]
fn blocks_world_matches_an_independent_count() {
    let (states, moves) = count_stacks(&[0, 1, 2], |a| a[2].len() <= 2);
    let m = plan_file("blocks.toml");
    assert_eq!(m.states.len(), states);
    assert_eq!(m.states.len(), 54);
    assert_eq!(m.transitions.len(), moves);
    assert_eq!(m.operations.len(), 9);
    assert_paths_cover(&m);
}

/// Where no single path is found (or none is searched for), the covering walk
/// takes at most 1.3x the fewest steps any walk could (one per state beyond the
/// first): the former fallback, a shortest path to every leaf of a
/// breadth-first tree, took 752 steps for Hanoi's 256 states on 4 stands and
/// 484 million for 12 rings.
#[test]
fn covering_walks_stay_close_to_one_step_per_state() {
    for (rings, stands, search) in [(4, 4, None), (8, 3, Some(0)), (12, 3, Some(0))] {
        let mut text = leap_fixtures::hanoi::hanoi_job_on(rings, stands);
        if let Some(steps) = search {
            text.push_str(&format!("\n[plan]\nsearch_steps = {steps}\n"));
        }
        let m = plan_text(&text);
        assert_eq!(m.states.len(), stands.pow(rings as u32));
        assert_eq!(
            m.coverage.method,
            CoverageMethod::CoveringWalk,
            "{rings} rings"
        );
        assert_paths_cover(&m);
        let floor = m.coverage.covered_states - 1;
        let ratio = m.path_steps() as f64 / floor as f64;
        println!(
            "hanoi {rings} rings, {stands} stands: {} states, {} path(s), {} steps, {ratio:.3}x the floor",
            m.states.len(),
            m.coverage.paths.len(),
            m.path_steps()
        );
        assert!(
            ratio <= 1.3,
            "{rings} rings on {stands} stands: {ratio:.3}x"
        );
    }
}

#[test]
fn overrides_reach_the_plan_settings() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
    let job = JobFile::load(&path, &["plan.search_steps=0".to_string()]).expect("loads");
    let m = smsl::plan(&job.compile().expect("compiles")).expect("plans");
    assert_eq!(m.coverage.method, CoverageMethod::CoveringWalk);
    assert_paths_cover(&m);
}

#[test]
fn plans_are_deterministic() {
    let a = serde_json::to_string(&plan_file("chess.toml")).expect("serializes");
    let b = serde_json::to_string(&plan_file("chess.toml")).expect("serializes");
    assert_eq!(a, b);
}

/// The whole Hanoi machine as text, compared with `tests/golden/hanoi3.plan.txt`;
/// `LEAP_BLESS=1` rewrites the golden file (review the diff).
#[test]
fn hanoi_plan_matches_the_golden_file() {
    let m = plan_file("hanoi.toml");
    let mut text = format!(
        "# {} states, {} transitions, initial {}\n",
        m.states.len(),
        m.transitions.len(),
        m.initial_state
    );
    for s in &m.states {
        text.push_str(&format!("state {:>2} {}\n", s.id, s.name));
    }
    for t in &m.transitions {
        let op = &m.operations[t.operation.0 as usize].name;
        text.push_str(&format!(
            "transition {:>2} {:>2} --{op}--> {:>2} \"{}\"\n",
            t.id, t.from, t.to, t.goal
        ));
    }
    for p in &m.coverage.paths {
        let states: Vec<String> = p.states.iter().map(|s| s.to_string()).collect();
        text.push_str(&format!("path {}\n", states.join(" ")));
    }
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/hanoi3.plan.txt");
    if std::env::var_os("LEAP_BLESS").is_some() {
        std::fs::write(&golden, &text).expect("bless");
    }
    let expected =
        std::fs::read_to_string(&golden).expect("golden file (run with LEAP_BLESS=1 to create)");
    assert!(
        expected == text,
        "the plan changed; review and re-bless with LEAP_BLESS=1"
    );
}

/// The loader's error for a job file text, with its sources.
fn goal_error(text: &str) -> String {
    let job = match JobFile::parse(Path::new("goal.toml"), text, &[]) {
        Ok(job) => job,
        Err(e) => return e.to_string(),
    };
    let task = match job.compile() {
        Ok(task) => task,
        Err(e) => return e.to_string(),
    };
    match smsl::plan(&task) {
        Ok(_) => panic!("planned:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("line") + 1
}

/// Every shipped job file names the state its whole puzzle must reach, and
/// the planner's shortest solution gets there one transition after another.
#[test]
fn every_shipped_job_file_has_a_reachable_goal() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("jobs") {
        let name = entry.expect("entry").file_name();
        let name = name.to_str().expect("utf-8");
        if !name.ends_with(".toml") {
            continue;
        }
        let m = plan_file(name);
        let goal = m
            .goal_state
            .unwrap_or_else(|| panic!("{name} names no [goal]"));
        let steps = m.whole_puzzle();
        assert!(!steps.is_empty(), "{name}: the goal is the initial state");
        let mut at = m.initial_state;
        for t in &steps {
            let t = &m.transitions[t.0 as usize];
            assert_eq!(t.from, at, "{name}: broken chain");
            at = t.to;
        }
        assert_eq!(at, goal, "{name}");
        // Shortest: nothing reaches the goal in fewer steps.
        assert_eq!(
            m.shortest_path(m.initial_state, goal).map(|p| p.len()),
            Some(steps.len())
        );
        seen += 1;
    }
    assert!(seen >= 5, "{seen} job files");
    // The paper's puzzles: 2^3 - 1 Hanoi moves; River's 7 crossings, each a
    // boarding and a landing, plus the human's boarding and last landing.
    assert_eq!(plan_file("hanoi.toml").whole_puzzle().len(), 7);
    let river = plan_file("river.toml");
    assert_eq!(
        river.states[river.goal_state.expect("goal").0 as usize].name,
        "red_land{} boat{} green_land{human,sheep,wolf,grass}"
    );
}

/// A goal that is no state, or no state the initial one reaches, is refused
/// at load with the line of `[goal]`.
#[test]
fn bad_goals_are_refused_with_their_line() {
    let river =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml"))
            .expect("river");
    let goal_line = line_of(&river, "[goal]");
    let with_goal = |goal: &str| {
        let start = river.find("[goal]\n").expect("a goal");
        let end = start + river[start..].find("\n\n").expect("its end");
        format!("{}[goal]\n{goal}{}", &river[..start], &river[end..])
    };
    let cases = [
        (
            "green_land = [\"human\", \"sheep\", \"wolf\"]",
            "[goal] does not place entity `grass`",
        ),
        (
            "green_land = [\"human\", \"sheep\", \"wolf\", \"grass\", \"grass\"]",
            "entity `grass` is placed twice in [goal]",
        ),
        (
            "moon = [\"human\", \"sheep\", \"wolf\", \"grass\"]",
            "[goal] names unknown position `moon`",
        ),
        (
            "green_land = [\"sheep\", \"wolf\"]\nred_land = [\"human\", \"grass\"]",
            "the goal state violates state constraint `safety`",
        ),
    ];
    for (goal, why) in cases {
        let msg = goal_error(&with_goal(goal));
        // A name placed twice is pointed at itself, on the line under [goal].
        let line = goal_line + usize::from(why.contains("twice"));
        assert!(
            msg.contains(why) && msg.starts_with(&format!("goal.toml:{line}:")),
            "{goal}: {msg}"
        );
    }
    // A valid state no operation reaches: the boat never lands on green_land.
    let stranded = with_goal("green_land = [\"human\", \"sheep\", \"wolf\", \"grass\"]").replace(
        "[constraints.transition]\n",
        "[constraints.transition]\nno_landing = \"to != green_land\"\n",
    );
    let msg = goal_error(&stranded);
    assert!(
        msg.starts_with(&format!("goal.toml:{goal_line}:"))
            && msg.contains("cannot be reached from the initial state"),
        "{msg}"
    );
    // Without [goal], a whole puzzle runs to the farthest state, as before.
    let start = river.find("[goal]\n").expect("a goal");
    let end = start + river[start..].find("\n\n").expect("its end");
    let none = plan_text(&format!("{}{}", &river[..start], &river[end + 2..]));
    assert_eq!(none.goal_state, None);
    assert!(!none.whole_puzzle().is_empty());
}

/// `plan.unreachable = "skip"` leaves out the states the initial one never
/// reaches and the transitions from them; the default keeps the paper's
/// Chess counts (90 states, 48 unreachable).
#[test]
fn unreachable_states_are_built_or_skipped_as_the_job_file_says() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/chess.toml");
    let built = plan_file("chess.toml");
    assert_eq!((built.states.len(), built.transitions.len()), (90, 324));
    assert_eq!(built.coverage.unreachable_states.len(), 48);
    let set = ["plan.unreachable=\"skip\"".to_string()];
    let job = JobFile::load(&path, &set).expect("job loads");
    let skipped = smsl::plan(&job.compile().expect("compiles")).expect("plans");
    assert_eq!(skipped.states.len(), 42);
    assert!(skipped.coverage.unreachable_states.is_empty());
    assert_paths_cover(&skipped);
    // The same states and transitions as the reached part of the full machine.
    let reached: Vec<&str> = built
        .states
        .iter()
        .filter(|s| {
            built
                .coverage
                .unreachable_states
                .binary_search(&s.id)
                .is_err()
        })
        .map(|s| s.name.as_str())
        .collect();
    let names: Vec<&str> = skipped.states.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, reached);
    let from_reached = built
        .transitions
        .iter()
        .filter(|t| {
            built
                .coverage
                .unreachable_states
                .binary_search(&t.from)
                .is_err()
        })
        .count();
    assert_eq!(skipped.transitions.len(), from_reached);
    assert_eq!(
        skipped.states[skipped.initial_state.0 as usize].name,
        built.states[built.initial_state.0 as usize].name
    );
    let bad = ["plan.unreachable=\"drop\"".to_string()];
    let err = JobFile::load(&path, &bad)
        .expect_err("an unknown choice")
        .to_string();
    assert!(
        err.contains("unknown variant `drop`") && err.contains("build") && err.contains("skip"),
        "{err}"
    );
}

/// "A bowl holds one" was a hand-written constraint kept in step with the
/// slots by hand. `capacity = N` writes it: River's boat with `capacity = 2`
/// plans to the same machine as its hand-written `count(boat) <= 2`.
#[test]
fn a_positions_capacity_is_the_constraint_written_for_it() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
    let text = std::fs::read_to_string(&path).expect("river");
    let with_capacity = text
        .replacen(
            "name = \"boat\"\nkind = \"set\"",
            "name = \"boat\"\nkind = \"set\"\ncapacity = 2",
            1,
        )
        .replace(
            "capacity = \"count(boat) <= 2 && (count(boat) < 2 || is_at(human, boat))\"",
            "escorted_boat = \"count(boat) < 2 || is_at(human, boat)\"",
        );
    assert_ne!(with_capacity, text);
    let (a, b) = (plan_text(&text), plan_text(&with_capacity));
    assert_eq!((a.states.len(), a.transitions.len()), (40, 92));
    assert_eq!(a.transitions, b.transitions);
    let zero = text.replacen(
        "name = \"boat\"\nkind = \"set\"",
        "name = \"boat\"\nkind = \"set\"\ncapacity = 0",
        1,
    );
    let err = JobFile::parse(Path::new("river.toml"), &zero, &[])
        .and_then(|j| j.compile().map(|_| ()))
        .expect_err("capacity 0")
        .to_string();
    assert!(
        err.contains("river.toml:29:") && err.contains("capacity 0 would keep `boat` empty"),
        "{err}"
    );
}

/// "Stack the red block on the green block" needed one operation table per
/// target block. `{onto}` in a goal names what the entity lands on: the top
/// of the stack at `{to}` in the source state, else the position.
#[test]
fn onto_names_what_the_entity_lands_on() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/blocks.toml");
    let text = std::fs::read_to_string(&path).expect("blocks").replace(
        "goal = \"put the {entity} on the {to}\"",
        "goal = \"put the {entity} on the {onto}\"",
    );
    let m = plan_text(&text);
    let plain = plan_file("blocks.toml");
    assert_eq!(
        m.transitions.len(),
        plain.transitions.len(),
        "the same machine"
    );
    let mut onto_block = 0;
    for (t, p) in m.transitions.iter().zip(&plain.transitions) {
        let to = &m.operations[t.operation.0 as usize].to;
        let below = m.states[t.from.0 as usize].placement[m
            .positions
            .iter()
            .position(|p| p == to)
            .expect("a position")]
        .last()
        .filter(|e| **e != m.operations[t.operation.0 as usize].entity);
        match below {
            Some(entity) => {
                let label = m
                    .entities
                    .iter()
                    .position(|e| e == entity)
                    .expect("an entity");
                let label = ["red block", "green block", "blue block"][label];
                assert_eq!(
                    t.goal,
                    p.goal
                        .replace(&p.goal[p.goal.rfind(" on the ").expect("on") + 8..], label)
                );
                onto_block += 1;
            }
            None => assert_eq!(t.goal, p.goal, "an empty spot reads as the spot"),
        }
    }
    assert!(onto_block > 0);
    let in_name = text.replace(
        "name = \"move_{entity}_to_{to}\"",
        "name = \"move_{entity}_onto_{onto}\"",
    );
    let err = JobFile::parse(Path::new("blocks.toml"), &in_name, &[])
        .and_then(|j| j.compile().map(|_| ()))
        .expect_err("{onto} in a name")
        .to_string();
    assert!(err.contains("the name uses {onto}"), "{err}");
}

/// "attribute colour is declared on entities and on positions; rename one":
/// the two are namespaces of their own now, told apart by the argument.
#[test]
fn an_attribute_may_be_declared_on_entities_and_on_positions() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/blocks.toml");
    // Without its goal: the rule below makes it unreachable.
    let mut text = std::fs::read_to_string(&path).expect("blocks").replace(
        "[goal]\nmiddle = [\"block_c\", \"block_b\", \"block_a\"]\n",
        "",
    );
    for (k, (entity, position)) in [
        ("block_a", "left"),
        ("block_b", "middle"),
        ("block_c", "right"),
    ]
    .into_iter()
    .enumerate()
    {
        text = text
            .replacen(
                &format!("name = \"{entity}\"\n"),
                &format!("name = \"{entity}\"\nattrs = {{ colour = {k} }}\n"),
                1,
            )
            .replacen(
                &format!("name = \"{position}\"\n"),
                &format!("name = \"{position}\"\nattrs = {{ colour = {} }}\n", 2 - k),
                1,
            );
    }
    // Blocks go only onto a spot of their colour or onto another block.
    let with_rule = text.replacen(
        "[[operations]]",
        "[constraints.transition]\nsorted = \"colour(entity) == colour(to) || !is_empty(to)\"\n\n[[operations]]",
        1,
    );
    let all = plan_text(&text);
    let sorted = plan_text(&with_rule);
    assert!(sorted.transitions.len() < all.transitions.len());
    for t in &sorted.transitions {
        let op = &sorted.operations[t.operation.0 as usize];
        let to = sorted
            .positions
            .iter()
            .position(|p| *p == op.to)
            .expect("a position");
        let entity = sorted
            .entities
            .iter()
            .position(|e| *e == op.entity)
            .expect("an entity");
        let empty = sorted.states[t.from.0 as usize].placement[to].is_empty();
        assert!(
            !empty || entity == 2 - to,
            "{} onto an empty {}",
            op.entity,
            op.to
        );
    }
}

/// Colour had to be coded 1, 2, 3. Attributes may be words: compared with
/// `==` and `!=`, a word no attribute holds refused as the typo it is.
#[test]
fn attributes_may_be_words() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/blocks.toml");
    let mut text = std::fs::read_to_string(&path).expect("blocks").replace(
        "[goal]\nmiddle = [\"block_c\", \"block_b\", \"block_a\"]\n",
        "",
    );
    for ((entity, position), (mine, spot)) in [
        ("block_a", "left"),
        ("block_b", "middle"),
        ("block_c", "right"),
    ]
    .into_iter()
    .zip([("red", "blue"), ("green", "green"), ("blue", "red")])
    {
        text = text
            .replacen(
                &format!("name = \"{entity}\"\n"),
                &format!("name = \"{entity}\"\nattrs = {{ colour = \"{mine}\" }}\n"),
                1,
            )
            .replacen(
                &format!("name = \"{position}\"\n"),
                &format!("name = \"{position}\"\nattrs = {{ colour = \"{spot}\" }}\n"),
                1,
            );
    }
    let rule = |r: &str| {
        text.replacen(
            "[[operations]]",
            &format!("[constraints.transition]\nsorted = \"{r}\"\n\n[[operations]]"),
            1,
        )
    };
    let sorted = plan_text(&rule("colour(entity) == colour(to) || !is_empty(to)"));
    let literal = plan_text(&rule(
        "!is_empty(to) || (colour(to) == \\\"blue\\\" && entity == block_c) || (colour(to) == \\\"green\\\" && entity == block_b) || (colour(to) == \\\"red\\\" && entity == block_a)",
    ));
    assert_eq!(
        sorted.transitions, literal.transitions,
        "the words compare as the attributes say"
    );
    // Templates read attributes: names stay unique, goals read as words.
    let named = text
        .replace(
            "name = \"move_{entity}_to_{to}\"",
            "name = \"move_{entity.colour}_to_{to}\"",
        )
        .replace(
            "goal = \"put the {entity} on the {to}\"",
            "goal = \"put the {entity.colour} block on the {to.colour} spot\"",
        );
    let m = plan_text(&named);
    assert!(
        m.operations.iter().any(|o| o.name == "move_red_to_middle"),
        "{:?}",
        m.operations.iter().map(|o| &o.name).collect::<Vec<_>>()
    );
    assert!(
        m.transitions
            .iter()
            .any(|t| t.goal == "put the green block on the red spot")
    );
    let missing = named.replace("{to.colour}", "{to.size}");
    let err = JobFile::parse(Path::new("blocks.toml"), &missing, &[])
        .and_then(|j| j.compile().map(|_| ()))
        .expect_err("no size")
        .to_string();
    assert!(
        err.contains("reads attribute `size`, which positions do not have (theirs: colour)"),
        "{err}"
    );
    let refused = |r: &str| {
        JobFile::parse(Path::new("blocks.toml"), &rule(r), &[])
            .and_then(|j| j.compile().map(|_| ()))
            .expect_err(r)
            .to_string()
    };
    let typo = refused("colour(entity) != \\\"purple\\\"");
    assert!(
        typo.contains(
            "no string attribute holds \"purple\"; the words they hold: red, green, blue"
        ),
        "{typo}"
    );
    let ordered = refused("colour(entity) < colour(to)");
    assert!(
        ordered.contains("cannot compare a string with a string by order"),
        "{ordered}"
    );
}

/// jobs/sort.toml, counted by hand: every block on the tray or in its own
/// bowl (2^3 = 8 states), and from each state every block moves one way, in
/// or out (8 x 3 = 24 transitions); the solution puts the three in, 3 steps.
#[test]
fn the_sorting_task_has_its_hand_counts() {
    let m = plan_file("sort.toml");
    assert_eq!((m.states.len(), m.transitions.len()), (8, 24));
    assert_eq!(m.whole_puzzle().len(), 3);
    assert!(m.transitions.iter().all(|t| {
        let op = &m.operations[t.operation.0 as usize];
        op.to == "tray" || op.to == op.entity.replace("_block", "_bowl")
    }));
    assert_paths_cover(&m);
}

/// `accepts` on a position: what it takes, instead of a transition
/// constraint kept in step with it. Sorting written with it has the same
/// transitions, from fewer operations; a placement it forbids is refused.
#[test]
fn a_position_accepts_what_its_expression_says() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/sort.toml");
    let text = std::fs::read_to_string(&path).expect("sort");
    let accepting = text
        .replace("[constraints.transition]\nsorted = \"fits\"\n", "")
        .replace(
            "capacity = 1\n",
            "capacity = 1\naccepts = \"colour(entity) == colour(to)\"\n",
        );
    assert_eq!(accepting.matches("accepts =").count(), 3);
    let (a, b) = (plan_file("sort.toml"), plan_text(&accepting));
    assert_eq!((b.states.len(), b.transitions.len()), (8, 24));
    assert_eq!(
        b.operations.len(),
        3 * 4 + 3 * 2,
        "only the moves each bowl accepts"
    );
    let goals = |m: &Smsl| {
        m.transitions
            .iter()
            .map(|t| t.goal.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(goals(&a), goals(&b));
    let wrong = accepting
        .replace("red_bowl = [\"red_block\"]", "red_bowl = [\"green_block\"]")
        .replace(
            "green_bowl = [\"green_block\"]",
            "green_bowl = [\"red_block\"]",
        );
    let err = JobFile::parse(Path::new("sort.toml"), &wrong, &[])
        .and_then(|j| j.compile().map(|_| ()))
        .expect_err("a goal the bowls do not accept")
        .to_string();
    assert!(
        err.contains("[goal] puts `green_block` on `red_bowl`, which does not accept it"),
        "{err}"
    );
}

/// jobs/tower.toml against the same independent count: four blocks in free
/// stacks on three spots, 360 states, every top block to either other spot.
#[test]
fn the_tower_matches_an_independent_count() {
    let (states, moves) = count_stacks(&[0, 1, 2, 3], |_| true);
    assert_eq!((states, moves), (360, 1440));
    let m = plan_file("tower.toml");
    assert_eq!((m.states.len(), m.transitions.len()), (states, moves));
    assert_eq!(m.whole_puzzle().len(), 5);
    assert!(
        m.transitions
            .iter()
            .any(|t| t.goal == "put the red block on the green block")
    );
    assert_paths_cover(&m);
}

/// jobs/rows.toml, counted by hand in its header: 838 boards, 1593 moves.
/// A state names its pieces by kind, and every move says which member it
/// takes: one lying in the side's tray.
#[test]
fn the_game_has_its_hand_counts() {
    let m = plan_file("rows.toml");
    assert_eq!((m.states.len(), m.transitions.len()), (838, 1593));
    assert_eq!(m.operations.len(), 18);
    // The whole game: crosses on a1, a nought, crosses on a2.
    assert_eq!(m.whole_puzzle().len(), 3);
    assert!(m.coverage.unreachable_states.is_empty());
    let tray = |name: &str| m.positions.iter().position(|p| p == name).expect("a tray");
    for t in &m.transitions {
        let op = &m.operations[t.operation.0 as usize];
        let moved = t
            .moves
            .as_deref()
            .expect("a move over a kind names its piece");
        let kind = op.kind.as_deref().expect("over a kind");
        let from = m.states[t.from.0 as usize].placement[tray(&format!("{kind}_tray"))].clone();
        assert!(
            from.iter().any(|e| e == moved),
            "{moved} is not in the tray of {t:?}"
        );
        assert!(moved.starts_with(kind));
    }
    let initial = &m.states[m.initial_state.0 as usize].name;
    assert!(initial.starts_with("cross_tray{cross,cross} nought_tray{nought,nought}"));
    assert_paths_cover(&m);
}

/// Pieces of one kind on three places, counted by hand. Labelled, two
/// entities on three sets give 3^2 = 9 states and 9 x 2 x 2 = 36 moves; as a
/// multiset, C(4, 2) = 6 states: from the 3 with both together one source
/// and two destinations (6 moves), from the 3 apart two sources and two
/// destinations each (12): 18. On two stacks, labelled: 2 orders in each
/// stack and 2 splits = 6 states; interchangeable: 3.
#[test]
fn interchangeable_pieces_are_counted_as_multisets() {
    let task = |layout: &str, kind: bool, positions: &[&str]| {
        let kind = if kind { "kind = \"peg\"\n" } else { "" };
        let mut text = String::from("[task]\nname = \"pegs\"\n\n");
        for e in ["peg_1", "peg_2"] {
            text += &format!("[[entities]]\nname = \"{e}\"\n{kind}\n");
        }
        for p in positions {
            text += &format!("[[positions]]\nname = \"{p}\"\nkind = \"{layout}\"\n\n");
        }
        text += &format!(
            "[initial]\n{} = [\"peg_1\", \"peg_2\"]\n\n[[operations]]\nname = \"move_{{entity}}_from_{{from}}_to_{{to}}\"\nfrom = [{}]\ngoal = \"move a peg from the {{from}} to the {{to}}\"\n",
            positions[0],
            positions
                .iter()
                .map(|p| format!("\"{p}\""))
                .collect::<Vec<_>>()
                .join(", ")
        );
        plan_text(&text)
    };
    let counts = |m: &Smsl| (m.states.len(), m.transitions.len());
    let three = ["left", "middle", "right"];
    assert_eq!(counts(&task("set", false, &three)), (9, 36));
    let multiset = task("set", true, &three);
    assert_eq!(counts(&multiset), (6, 18));
    // One operation per (from, to), named by the kind.
    assert_eq!(multiset.operations.len(), 6);
    assert!(
        multiset
            .operations
            .iter()
            .all(|o| o.name.starts_with("move_peg_from_") && o.kind.as_deref() == Some("peg"))
    );
    // No two states are one multiset.
    let names: BTreeSet<&str> = multiset.states.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names.len(), 6);
    assert!(
        names.contains("left{peg,peg} middle{} right{}"),
        "{names:?}"
    );
    let stacks = ["a", "b"];
    assert_eq!(task("stack", false, &stacks).states.len(), 6);
    assert_eq!(task("stack", true, &stacks).states.len(), 3);
}

/// What would tell the pieces of a kind apart is refused at its line, naming
/// the way to write it.
#[test]
fn kinds_are_refused_where_members_would_differ() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/rows.toml");
    let text = std::fs::read_to_string(&path).expect("rows");
    let error = |text: &str| {
        JobFile::parse(Path::new("rows.toml"), text, &[])
            .and_then(|j| j.compile().map(|_| ()))
            .expect_err("refused")
            .to_string()
    };
    let named = text.replace(
        "crosses_turn = \"count(cross_tray)",
        "crosses_turn = \"at(cross_1) == cross_tray && count(cross_tray)",
    );
    let e = error(&named);
    assert!(
        e.contains("`cross_1` is one of the interchangeable `cross` pieces"),
        "{e}"
    );
    let differ = text.replacen(
        "name = \"cross_2\"\nkind = \"cross\"\nattrs = { side = \"x\" }",
        "name = \"cross_2\"\nkind = \"cross\"\nattrs = { side = \"o\" }",
        1,
    );
    let e = error(&differ);
    assert!(
        e.contains("rows.toml:")
            && e.contains("`cross_1` and `cross_2` are both of kind `cross` but differ in `side`"),
        "{e}"
    );
    let sourceless = text.replacen("from = [\"cross_tray\"]\n", "", 1);
    let e = error(&sourceless);
    assert!(
        e.contains("moves `cross` pieces, which are interchangeable: give it a `from` list"),
        "{e}"
    );
    let clash = text.replacen("kind = \"cross\"", "kind = \"a1\"", 1);
    let e = error(&clash);
    assert!(e.contains("kind `a1` needs a name of its own"), "{e}");
    let too_many = text.replace(
        "cross_tray = [\"cross\", \"cross\"]",
        "cross_tray = [\"cross\", \"cross\", \"cross\"]",
    );
    let e = error(&too_many);
    assert!(
        e.contains("places more `cross` pieces than the 2 declared"),
        "{e}"
    );
}
