//! What an adversarial tester broke in the planner's input handling: `--set`
//! errors that point at the flag, names that become paths, seeds and integers
//! that wrap, expressions that overflow the stack, sizes that cannot fit,
//! templates expanded twice.

use std::path::Path;

use leap_common::job_file::{JobError, JobFile};
use leap_common::smsl::{self, PlanError};

mod support;
use support::{job_text, line_of};

fn river_text() -> String {
    job_text("river.toml")
}

fn load(text: &str, overrides: &[&str]) -> Result<JobFile, JobError> {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    JobFile::parse(Path::new("river.toml"), text, &overrides)
}

fn load_error(text: &str, overrides: &[&str]) -> String {
    match load(text, overrides) {
        Ok(_) => panic!("accepted with {overrides:?}"),
        Err(e) => e.to_string(),
    }
}

/// An error with its sources, as `anyhow`'s `{:#}` prints it to a user.
fn with_sources(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut at = e.source();
    while let Some(s) = at {
        out.push_str(": ");
        out.push_str(&s.to_string());
        at = s.source();
    }
    out
}

/// Loads, compiles and plans; the error of whichever step refuses, with its
/// sources.
fn plan_error(text: &str) -> String {
    let job = match load(text, &[]) {
        Ok(job) => job,
        Err(e) => return with_sources(&e),
    };
    let task = match job.compile() {
        Ok(task) => task,
        Err(e) => return with_sources(&e),
    };
    match smsl::plan(&task) {
        Ok(_) => panic!("planned:\n{text}"),
        Err(e) => with_sources(&e),
    }
}

#[test]
fn set_errors_name_the_flag_not_the_file() {
    let text = river_text();
    let cases = [
        ("nope=1", "unknown field `nope`"),
        ("a.b.c.d=1", "unknown field `a`"),
        ("foo.bar=1", "unknown field `foo`"),
        ("dataset.nope.x=1", "unknown field `nope`"),
        (
            "operations.0=1",
            "`operations.0` is a table; set one of its keys",
        ),
        ("dataset.seed=01", "`01` is not a TOML value"),
        ("dataset.seed=-1", "invalid value"),
        ("dataset.demos_per_transition=0", "at least 1"),
        (
            "dataset.seed=9223372036854775807",
            "past the largest stored seed",
        ),
    ];
    for (setting, fragment) in cases {
        let msg = load_error(&text, &[setting]);
        assert!(
            msg.starts_with(&format!("--set {setting}: ")),
            "{setting}: {msg:?} does not name the flag"
        );
        assert!(
            msg.contains(fragment),
            "{setting}: {msg:?} lacks {fragment:?}"
        );
    }
    // Beside a valid flag, before or after it, the mistaken flag is named.
    for (setting, fragment) in cases {
        let other = if setting.starts_with("dataset.seed") {
            "task.description=x"
        } else {
            "dataset.seed=3"
        };
        for flags in [[setting, other], [other, setting]] {
            let msg = load_error(&text, &flags);
            assert!(
                msg.starts_with(&format!("--set {setting}: ")) && msg.contains(fragment),
                "{flags:?}: {msg:?} does not name {setting}"
            );
        }
    }
    // Two mistaken flags: whichever the message reports, it names that one.
    for (first, first_fragment) in cases {
        for (second, second_fragment) in cases {
            let msg = load_error(&text, &[first, second]);
            let names = |setting: &str, fragment: &str| {
                msg.starts_with(&format!("--set {setting}: ")) && msg.contains(fragment)
            };
            assert!(
                names(first, first_fragment) || names(second, second_fragment),
                "[{first}, {second}]: {msg:?} names the wrong flag"
            );
        }
    }
    // Two flags that write the same line: the one whose value is wrong.
    let bad = "scene.tolerance.position_m=-1";
    for flags in [
        [bad, "scene.tolerance.yaw_deg=2.0"],
        ["scene.tolerance.yaw_deg=2.0", bad],
    ] {
        let msg = load_error(&text, &flags);
        assert!(
            msg.starts_with(&format!("--set {bad}: "))
                && msg.contains("tolerance.position_m is -1"),
            "{flags:?}: {msg:?}"
        );
    }
    // With an unrelated flag, a mistake in the file still names the file's line.
    let broken = text.replace("seed = 0", "seed = \"zero\"");
    let msg = load_error(&broken, &["task.description=x", "plan.search_steps=3"]);
    let want = format!("river.toml:{}:", line_of(&broken, "seed = \"zero\""));
    assert!(msg.starts_with(&want), "{msg:?} should start with {want:?}");
}

#[test]
fn compile_errors_behind_a_flag_name_the_flag() {
    let job = load(&river_text(), &["operations.0.goal=\"go {nowhere}\""]).expect("loads");
    let msg = job.compile().expect_err("unknown placeholder").to_string();
    assert!(
        msg.starts_with("--set operations.0.goal=\"go {nowhere}\": ")
            && msg.contains("unknown placeholder `{nowhere}`"),
        "{msg}"
    );
    // Lines after an inserted override still map to the file's own lines.
    let text = river_text().replace("only = \"adjacent(from, to)\"", "only = \"adjacent(from)\"");
    let job = load(&text, &["task.description=x", "dataset.cameras=true"]).expect("loads");
    let msg = job.compile().expect_err("arity").to_string();
    let want = format!("river.toml:{}:", line_of(&text, "only = "));
    assert!(msg.starts_with(&want), "{msg:?} should start with {want:?}");
}

#[test]
fn task_names_must_be_plain_folder_names() {
    let text = river_text();
    for name in ["../../etc", "/abs/path", "", "a/b", ".hidden", "é"] {
        let msg = load_error(
            &text.replace("name = \"river\"", &format!("name = \"{name}\"")),
            &[],
        );
        assert!(
            msg.contains("is not usable as a folder name")
                && msg.starts_with(&format!(
                    "river.toml:{}:",
                    line_of(&text, "name = \"river\"")
                )),
            "{name:?}: {msg}"
        );
    }
    let msg = load_error(&text, &["task.name=/abs/path"]);
    assert!(
        msg.starts_with("--set task.name=/abs/path:") && msg.contains("folder name"),
        "{msg}"
    );
    load(&text, &["task.name=river-2.small_v1"]).expect("a plain name is fine");
}

#[test]
fn seeds_must_fit_the_stored_range() {
    let text = river_text();
    let ok = load(
        &text,
        &[
            "dataset.seed=9223372036854775806",
            "dataset.demos_per_transition=2",
        ],
    );
    assert!(ok.is_ok(), "the last seed is i64::MAX: fits");
    let msg = load_error(
        &text,
        &[
            "dataset.seed=9223372036854775807",
            "dataset.demos_per_transition=2",
        ],
    );
    assert!(
        msg.contains("seeds run from 9223372036854775807 to 9223372036854775808"),
        "{msg}"
    );
}

#[test]
fn empty_or_shardless_datasets_are_refused() {
    let text = river_text().replace("seed = 0", "seed = 0\ntransitions_per_shard = 0");
    let msg = load_error(&text, &[]);
    assert!(
        msg.starts_with(&format!(
            "river.toml:{}:",
            line_of(&text, "transitions_per_shard")
        )) && msg.contains("at least 1"),
        "{msg}"
    );
    let text = river_text().replace("demos_per_transition = 10", "demos_per_transition = 0");
    assert!(load_error(&text, &[]).contains("a build with none would be empty"));
    let msg = load_error(&river_text(), &["dataset.max_failed_fraction=1.5"]);
    assert!(msg.contains("between 0 and 1"), "{msg}");
}

#[test]
fn integer_overflow_in_a_constraint_is_an_error() {
    for (expr, op) in [
        ("count(boat) * 9223372036854775807 * 2 >= 0", "*"),
        ("count(boat) + 9223372036854775807 > 0", "+"),
        ("-(count(boat) - 9223372036854775807 - 2) > 0", "-"),
    ] {
        let text = river_text().replace(
            "capacity = \"count(boat) <= 2 &&",
            &format!("capacity = \"{expr} && count(boat) <= 2 &&"),
        );
        let msg = plan_error(&text);
        // Said once: the clause was repeated by the error's source chain.
        assert!(
            msg.matches(&format!("integer overflow in `{op}`")).count() == 1
                && msg.contains("capacity"),
            "{expr}: {msg}"
        );
    }
}

#[test]
fn huge_expressions_are_refused_not_a_stack_overflow() {
    let long_and = vec!["count(boat) <= 2"; 12_000].join(" && ");
    let long_not = format!("{}true", "!".repeat(50_000));
    let deep = format!("{}true{}", "(".repeat(5_000), ")".repeat(5_000));
    for expr in [long_and, long_not, deep] {
        let text = river_text().replace(
            "capacity = \"count(boat) <= 2",
            &format!("capacity = \"{expr} && count(boat) <= 2"),
        );
        let msg = plan_error(&text);
        assert!(msg.contains("the expression is too large"), "{msg}");
        assert!(
            msg.starts_with(&format!("river.toml:{}:", line_of(&text, "capacity ="))),
            "{msg}"
        );
    }
    // At the bound, the deepest trees still compile and plan on a 2 MB test thread.
    let chain = vec!["count(boat) <= 2"; 124].join(" && ");
    let nots = format!("{}(count(boat) <= 2)", "!!".repeat(120));
    let parens = format!("{}count(boat) <= 2{}", "(".repeat(63), ")".repeat(63));
    for fine in [chain, nots, parens] {
        let text = river_text().replace(
            "capacity = \"count(boat) <= 2",
            &format!("capacity = \"{fine} && count(boat) <= 2"),
        );
        let task = load(&text, &[])
            .expect("loads")
            .compile()
            .expect("compiles");
        assert_eq!(smsl::plan(&task).expect("plans").states.len(), 40);
    }
}

/// A task of `entities` tokens on `positions` positions of `kind`, no constraints.
fn wide_task(entities: usize, positions: usize, kind: &str) -> String {
    let mut text = String::from("[task]\nname = \"wide\"\n");
    for e in 0..entities {
        text.push_str(&format!("[[entities]]\nname = \"e{e}\"\n"));
    }
    for p in 0..positions {
        text.push_str(&format!(
            "[[positions]]\nname = \"p{p}\"\nkind = \"{kind}\"\n"
        ));
    }
    let all: Vec<String> = (0..entities).map(|e| format!("\"e{e}\"")).collect();
    text.push_str(&format!("[initial]\np0 = [{}]\n", all.join(", ")));
    text.push_str(
        "[[operations]]\nname = \"move_{entity}_to_{to}\"\ngoal = \"move {entity} to {to}\"\n",
    );
    text
}

#[test]
fn sizes_that_cannot_fit_are_refused_before_enumerating() {
    let started = std::time::Instant::now();
    let msg = plan_error(&wide_task(50, 3, "set"));
    assert!(
        msg.contains("50 entities on 3 positions give 7.18e23 candidate states")
            && msg.contains("plan.max_candidates = 50000000"),
        "{msg}"
    );
    // 10 entities on 3 free stacks: 10! x C(12, 2) = 239,500,800 orders.
    let msg = plan_error(&wide_task(10, 3, "stack"));
    assert!(msg.contains("give 239500800 candidate states"), "{msg}");
    // Refused from the count alone: no enumeration ran (ratio, not a threshold:
    // both refusals together cost less than planning river once more than 50 times).
    let refusals = started.elapsed();
    let river = load(&river_text(), &[])
        .expect("loads")
        .compile()
        .expect("compiles");
    let started = std::time::Instant::now();
    smsl::plan(&river).expect("plans");
    assert!(refusals < started.elapsed() * 50 + std::time::Duration::from_millis(50));
    // Within the candidate bound, too many kept states are refused with an estimate.
    let text = wide_task(8, 3, "set").replace("[initial]", "[plan]\nmax_states = 1000\n[initial]");
    let msg = plan_error(&text);
    assert!(
        msg.contains("more than 1000 valid states (plan.max_states)"),
        "{msg}"
    );
}

#[test]
fn labels_are_text_not_templates() {
    let text = river_text().replace(
        "[[entities]]\nname = \"wolf\"",
        "[[entities]]\nname = \"wolf\"\nlabel = \"{to} wolf {from}\"",
    );
    let task = load(&text, &[])
        .expect("loads")
        .compile()
        .expect("compiles");
    let machine = smsl::plan(&task).expect("plans");
    let goal = machine
        .transitions
        .iter()
        .map(|t| t.goal.as_str())
        .find(|g| g.contains("wolf"))
        .expect("a wolf move");
    assert!(
        goal.starts_with("move the {to} wolf {from} from the "),
        "{goal}"
    );
    let msg = load(&river_text().replace("{entity} from", "{entity from"), &[])
        .expect("loads")
        .compile()
        .expect_err("unclosed")
        .to_string();
    assert!(msg.contains("an unclosed `{`"), "{msg}");
}

#[test]
fn equal_order_by_values_are_named() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml");
    let text = std::fs::read_to_string(&path).expect("hanoi");
    let radius_line = text
        .lines()
        .find(|l| l.contains("radius ="))
        .expect("a radius")
        .to_string();
    assert!(radius_line.contains("radius = 0.030"), "{radius_line}");
    let tied = text.replacen("radius = 0.035", "radius = 0.030", 1);
    assert_ne!(tied, text);
    let job = JobFile::parse(Path::new("hanoi.toml"), &tied, &[]).expect("loads");
    let msg = job.compile().expect_err("ties").to_string();
    // The value as the file writes it, not as Rust debug-prints it (`Float(0.03)`).
    assert!(
        msg.contains(
            "`order_by = \"radius\"` needs a different value for every entity, but `gray` \
             and `yellow` both have 0.03; give them distinct values or use a free stack"
        ),
        "{msg}"
    );
}

#[test]
fn names_say_they_must_be_ascii() {
    let msg = load(
        &river_text().replace("name = \"wolf\"", "name = \"wölf\""),
        &[],
    )
    .expect("loads")
    .compile()
    .expect_err("not ascii")
    .to_string();
    assert!(msg.contains("ASCII letters"), "{msg}");
}

#[test]
fn plan_errors_are_typed() {
    let task = load(&wide_task(50, 3, "set"), &[])
        .expect("loads")
        .compile()
        .expect("compiles");
    assert!(matches!(
        smsl::plan(&task),
        Err(PlanError::TooManyCandidates { .. })
    ));
}
