//! Bad job files get clear, located errors; mutated files never panic.

use std::path::Path;

use leap_common::job_file::{JobError, JobFile};
use leap_common::smsl;
use proptest::prelude::*;

mod support;
use support::{job_text, line_of};

fn river() -> String {
    job_text("river.toml")
}

/// Loads and compiles `text`; returns the error message.
fn error_of(text: &str) -> String {
    let result = JobFile::parse(Path::new("river.toml"), text, &[]).and_then(|j| j.compile());
    match result {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn each_mistake_is_named_and_located() {
    let base = river();
    let cases: Vec<(String, &str, &str)> = vec![
        // (mutated text, expected fragment, text on the expected line)
        (
            base.replace(
                "kind = \"set\"\n\n[[positions]]\nname = \"boat\"",
                "kind = \"set\"\ncolour = \"red\"\n\n[[positions]]\nname = \"boat\"",
            ),
            "unknown field `colour`",
            "colour = \"red\"",
        ),
        (
            base.replace("name = \"river\"", "name = \"river"),
            "",
            "name = \"river",
        ),
        (
            base.replace("at(sheep) != at(wolf)", "at(sheep) != at(wolff)"),
            "unknown name `wolff`",
            "safety =",
        ),
        (
            base.replace("count(boat) <= 2", "count(boat) <= boat"),
            "cannot compare a int with a position",
            "capacity =",
        ),
        (
            base.replace("count(boat) <= 2 &&", "count(boat) &&"),
            "type error",
            "capacity =",
        ),
        (
            base.replace("adjacent(from, to)", "count(from) < 2"),
            "reads the state",
            "only =",
        ),
        (
            base.replace(
                "[\"boat\", \"green_land\"]]",
                "[\"boat\", \"green_lands\"]]",
            ),
            "unknown position `green_lands`",
            "pairs =",
        ),
        (
            base.replace(
                "red_land = [\"human\", \"sheep\", \"wolf\", \"grass\"]",
                "red_land = [\"human\", \"wolf\"]\ngreen_land = [\"sheep\", \"grass\"]",
            ),
            "the initial state violates state constraint `safety`",
            "[initial]",
        ),
        (
            base.replace(
                "red_land = [\"human\", \"sheep\", \"wolf\", \"grass\"]",
                "red_land = [\"human\", \"sheep\", \"wolf\"]",
            ),
            "does not place entity `grass`",
            "[initial]",
        ),
        (
            base.replace("red_land = [\"human\",", "red_land = [\"dog\", \"human\","),
            "unknown entity `dog`",
            "red_land =",
        ),
        (
            base.replace("goal = \"move the {entity}", "goal = \"move the {thing}"),
            "unknown placeholder `{thing}`",
            "goal = \"move the {thing}",
        ),
        (
            base.replace("only = \"adjacent(from, to)\"", "only = \"false\""),
            "the task has no operations",
            "name = \"move_",
        ),
    ];
    for (text, fragment, line_text) in cases {
        assert_ne!(text, base, "mutation for {fragment:?} did not apply");
        let msg = error_of(&text);
        assert!(msg.contains(fragment), "{msg:?} lacks {fragment:?}");
        let want = format!("river.toml:{}:", line_of(&text, line_text));
        assert!(msg.starts_with(&want), "{msg:?} should start with {want:?}");
    }
}

#[test]
fn a_task_without_entities_has_no_states() {
    let text =
        "entities = []\npositions = []\noperations = []\n[task]\nname = \"empty\"\n[initial]\n";
    let msg = error_of(text);
    assert!(msg.contains("the task has no states"), "{msg}");
}

#[test]
fn a_missing_file_is_named() {
    let e = JobFile::load(Path::new("/nonexistent/job.toml"), &[]).expect_err("missing");
    assert!(matches!(e, JobError::Io { .. }));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/job.toml: cannot read"),
        "{e}"
    );
}

/// Byte-level and line-level mutations of every shipped job file.
fn mutate(text: &str, kind: u8, at: usize, len: usize, insert: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let at = at % (chars.len() + 1);
    let end = (at + len).min(chars.len());
    match kind % 4 {
        0 => chars[..at].iter().chain(&chars[end..]).collect(),
        1 => chars[..at]
            .iter()
            .copied()
            .chain(insert.chars())
            .chain(chars[at..].iter().copied())
            .collect(),
        2 => {
            let mut lines: Vec<&str> = text.lines().collect();
            if lines.len() > 1 {
                let i = at % lines.len();
                let j = len % lines.len();
                lines.swap(i, j);
            }
            lines.join("\n")
        }
        _ => {
            let mut lines: Vec<&str> = text.lines().collect();
            if !lines.is_empty() {
                let i = at % lines.len();
                lines.insert(i, insert);
            }
            lines.join("\n")
        }
    }
}

/// Where a constraint expression is in a job file.
enum Expression {
    /// `only` or `requires` of the operation at this index.
    Operation(usize, &'static str),
    /// A `[constraints.state]` or `[constraints.transition]` entry.
    Constraint(&'static str, String),
}

/// Replaces (`how` % 3 == 0) or extends (`(old) && snippet`, `snippet || (old)`)
/// the `which`-th constraint expression of `text` with `snippet`. The file stays
/// valid TOML, so the snippet reaches the expression compiler; `None` if the file
/// has no expression or does not parse.
fn mutate_expression(text: &str, which: usize, how: u8, snippet: &str) -> Option<String> {
    let mut doc: toml_edit::DocumentMut = text.parse().ok()?;
    let mut found = Vec::new();
    if let Some(operations) = doc.get("operations").and_then(|o| o.as_array_of_tables()) {
        for (i, operation) in operations.iter().enumerate() {
            for key in ["only", "requires"] {
                if operation.get(key).is_some_and(|v| v.is_str()) {
                    found.push(Expression::Operation(i, key));
                }
            }
        }
    }
    for kind in ["state", "transition"] {
        let table = doc
            .get("constraints")
            .and_then(|c| c.get(kind))
            .and_then(|t| t.as_table_like());
        for (name, value) in table.into_iter().flat_map(|t| t.iter()) {
            if value.is_str() {
                found.push(Expression::Constraint(kind, name.to_string()));
            }
        }
    }
    if found.is_empty() {
        return None;
    }
    let item = match &found[which % found.len()] {
        Expression::Operation(i, key) => {
            &mut doc["operations"].as_array_of_tables_mut()?.get_mut(*i)?[*key]
        }
        Expression::Constraint(kind, name) => &mut doc["constraints"][*kind][name.as_str()],
    };
    let old = item.as_str()?.to_string();
    *item = toml_edit::value(match how % 3 {
        0 => snippet.to_string(),
        1 => format!("({old}) && {snippet}"),
        _ => format!("{snippet} || ({old})"),
    });
    Some(doc.to_string())
}

/// Generated expressions far past any hand-written one: they must be refused, not overflow the stack.
static LONG_AND: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| vec!["count(boat) <= 2"; 12_000].join(" && "));
static LONG_NOT: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| format!("{}true", "!".repeat(50_000)));

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn mutated_job_files_never_panic(
        file in 0usize..4,
        kind in any::<u8>(),
        at in any::<usize>(),
        len in 0usize..40,
        insert in prop::sample::select(vec![
            "\"", "[", "]", "{", "}", "=", "\n", "x", "(", ")", "&&", "||", "!", "0", "-1",
            "at(", "count(boat)", "[[entities]]\nname = \"e9\"", "kind = \"stack\"",
            "order_by = \"radius\"", "top(", "1e400", "99999999999999999999", "é",
            "label = \"{to} {\"", "9223372036854775807 * 2 > 0 && ",
            LONG_AND.as_str(), LONG_NOT.as_str(), "[dataset]\nseed = 9223372036854775807",
            "requires = \"top(to) == entity\"", "[plan]\nmax_candidates = 10",
        ]),
        // Half the cases rewrite one expression instead, so that long and
        // overflowing expressions reach the compiler and the evaluator.
        expression in prop::option::weighted(0.5, (
            any::<usize>(),
            any::<u8>(),
            prop::sample::select(vec![
                LONG_AND.as_str(), LONG_NOT.as_str(),
                "9223372036854775807 * 2 > 0", "-9223372036854775807 - 2 < 0",
                "abs(-9223372036854775807 - 1) > 0", "count(to) + 9223372036854775807 > 0",
            ]),
        )),
    ) {
        let name = ["hanoi.toml", "river.toml", "chess.toml", "blocks.toml"][file];
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs").join(name),
        ).expect("shipped job");
        let rewritten = expression.and_then(|(which, how, snippet)| {
            Some((mutate_expression(&text, which, how, snippet)?, snippet))
        });
        if let Some((mutated, snippet)) = rewritten {
            // Only an expression changed: the file loads, and the compiler sees it.
            let job = JobFile::parse(Path::new(name), &mutated, &[]);
            prop_assert!(job.is_ok(), "{name}: {:?}", job.err().map(|e| e.to_string()));
            let compiled = job.expect("loads").compile();
            if snippet.len() > 1000 {
                let msg = compiled.as_ref().err().map(|e| e.to_string()).unwrap_or_default();
                prop_assert!(msg.contains("operators, at most"), "{name}: {msg:?}");
            } else if let Ok(task) = compiled {
                let _ = smsl::plan(&task);
            }
            return Ok(());
        }
        let mutated = mutate(&text, kind, at, len, insert);
        // Ok or Err are both fine; a panic fails the property.
        if let Ok(job) = JobFile::parse(Path::new(name), &mutated, &[])
            && let Ok(task) = job.compile()
        {
            let _ = smsl::plan(&task);
        }
    }
}

/// A constraint written by `--set` that fails on a state was located as
/// "(--set ...: )", an error with an empty message; it is named by its
/// override.
#[test]
fn a_constraint_from_an_override_is_named_by_it_when_it_fails() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml");
    let set = "constraints.state.tops=\"radius(top(blue)) > 0\"".to_string();
    let job = JobFile::load(&path, std::slice::from_ref(&set)).expect("loads");
    let err = job
        .compile()
        .expect_err("top of the empty stand in the initial state");
    let text = err.to_string();
    assert!(
        text.contains(&format!(
            "state constraint `tops` (--set {set}): `top` of the empty position"
        )),
        "{text}"
    );
}

/// Long rules had no names: the 1,284-character win rule of a tester's game
/// was one expression. `[define]` names sub-expressions; River written with
/// them plans to the same machine.
#[test]
fn defines_name_sub_expressions_and_are_checked_where_used() {
    let base = river();
    let with_defines = base
        .replace(
            "[constraints.state]",
            "[define]\nguarded = \"at(human) == at(sheep)\"\nsheep_safe = \"(at(sheep) != at(wolf) && at(sheep) != at(grass)) || guarded\"\nwith_human = \"at(human) == from || at(human) == to\"\n\n[constraints.state]",
        )
        .replace(
            "safety = \"(at(sheep) != at(wolf) && at(sheep) != at(grass)) || at(human) == at(sheep)\"",
            "safety = \"sheep_safe\"",
        )
        .replace(
            "escorted = \"entity == human || at(human) == from || at(human) == to\"",
            "escorted = \"entity == human || with_human\"",
        );
    assert_ne!(with_defines, base);
    let plan = |text: &str| {
        let job = JobFile::parse(Path::new("river.toml"), text, &[]).expect("loads");
        smsl::plan(&job.compile().expect("compiles")).expect("plans")
    };
    let (a, b) = (plan(&base), plan(&with_defines));
    assert_eq!(
        (a.states.len(), a.transitions.len()),
        (b.states.len(), b.transitions.len())
    );
    assert_eq!(a.transitions, b.transitions);

    // Each mistake named, and located.
    for (define, fragment, line_text) in [
        (
            "loop_a = \"loop_b\"\nloop_b = \"loop_a\"\nx = \"loop_a\"",
            "uses itself (x -> loop_a -> loop_b -> loop_a)",
            "safety =",
        ),
        (
            "wolf = \"true\"",
            "a define needs a name of its own",
            "wolf =",
        ),
        (
            "broken = \"(at(sheep)\"",
            "[define] `broken`: cannot parse",
            "broken =",
        ),
        (
            "x = \"count(boat) && true\"",
            "in `x` ([define]): type error",
            "safety =",
        ),
        (
            "x = \"count(boat)\"",
            "has type int, but a bool is needed",
            "safety =",
        ),
        // Each define twice the last: refused by its expanded size, not a stack overflow.
        (
            "d0 = \"count(boat) <= 2 && count(boat) >= 0\"\nd1 = \"d0 && d0\"\nd2 = \"d1 && d1\"\nd3 = \"d2 && d2\"\nd4 = \"d3 && d3\"\nd5 = \"d4 && d4\"\nd6 = \"d5 && d5\"\nd7 = \"d6 && d6\"\nd8 = \"d7 && d7\"\nd9 = \"d8 && d8\"\nx = \"d9\"",
            "operators with its defines expanded, at most 1024",
            "safety =",
        ),
        (
            "x = \"from == boat\"",
            "in `x` ([define]): `from` is only bound",
            "safety =",
        ),
    ] {
        let text = base
            .replace("[constraints.state]", &format!("[define]\n{define}\n\n[constraints.state]"))
            .replace(
                "safety = \"(at(sheep) != at(wolf) && at(sheep) != at(grass)) || at(human) == at(sheep)\"",
                "safety = \"x\"",
            );
        let err = error_of(&text);
        assert!(err.contains(fragment), "{define}: {err}");
        let line = line_of(&text, line_text);
        assert!(
            err.contains(&format!("river.toml:{line}:")),
            "{define}: {err} is not at line {line}"
        );
    }
}
