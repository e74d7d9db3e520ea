//! `coordinator plan` end to end: the real binary on the shipped job files.

use std::path::Path;

use crate::support::{coordinator, repo, summary as json_of};

#[test]
fn plan_json_reports_table_one() {
    for (job, states, operations, transitions) in [
        ("jobs/hanoi.toml", 27, 9, 78),
        ("jobs/river.toml", 40, 16, 92),
        ("jobs/chess.toml", 90, 18, 324),
    ] {
        let summary = json_of(&coordinator(&["plan", job, "--json"]));
        assert_eq!(summary["states"], states, "{job}");
        assert_eq!(summary["operations"], operations, "{job}");
        assert_eq!(summary["transitions"], transitions, "{job}");
        for key in [
            "task",
            "paths",
            "path_steps",
            "covered_states",
            "unreachable_states",
        ] {
            assert!(summary.get(key).is_some(), "{job}: missing {key}");
        }
        let covered = summary["covered_states"].as_u64().expect("number");
        let unreachable = summary["unreachable_states"].as_u64().expect("number");
        assert_eq!(covered + unreachable, states, "{job}");
    }
}

#[test]
fn plan_out_writes_the_smsl() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("nested/smsl.json");
    let summary = json_of(&coordinator(&[
        "plan",
        "jobs/river.toml",
        "--json",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]));
    assert_eq!(summary["task"], "river");
    let smsl: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&out).expect("written")).expect("JSON");
    assert_eq!(smsl["states"].as_array().expect("states").len(), 40);
    assert_eq!(
        smsl["transitions"].as_array().expect("transitions").len(),
        92
    );
    let t = &smsl["transitions"][0];
    for key in ["id", "from", "operation", "to", "goal"] {
        assert!(t.get(key).is_some(), "transition lacks {key}");
    }
    assert_eq!(smsl["initial_state"], 0);
    assert!(
        smsl["states"][0]["name"]
            .as_str()
            .expect("name")
            .contains("red_land{human")
    );
}

#[test]
fn set_overrides_any_job_value() {
    let summary = json_of(&coordinator(&[
        "plan",
        "jobs/hanoi.toml",
        "--json",
        "--set",
        "plan.search_steps=0",
    ]));
    assert_eq!(summary["coverage_method"], "covering-walk");
    let summary = json_of(&coordinator(&["plan", "jobs/hanoi.toml", "--json"]));
    assert_eq!(summary["coverage_method"], "single-path");
    let out = coordinator(&["plan", "jobs/hanoi.toml", "--set", "plan.search_steps"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("--set plan.search_steps: expected key=value")
    );
}

#[test]
fn bad_job_files_fail_cleanly_and_write_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let river = std::fs::read_to_string(repo().join("jobs/river.toml")).expect("river");
    let cases = [
        (
            "malformed.toml",
            river.replace("[constraints.state]", "[constraints.state"),
            ":",
        ),
        (
            "unknown-key.toml",
            river.replace("[task]\n", "[task]\ncolour = 1\n"),
            "unknown field `colour`",
        ),
        (
            "unknown-name.toml",
            river.replace("at(wolf)", "at(wolverine)"),
            "unknown name `wolverine`",
        ),
        (
            "type.toml",
            river.replace("count(boat) <= 2", "count(boat) <= sheep"),
            "cannot compare",
        ),
        (
            "initial.toml",
            river.replace(
                "red_land = [\"human\", \"sheep\", \"wolf\", \"grass\"]",
                "red_land = [\"sheep\", \"wolf\", \"grass\"]\nboat = [\"human\"]",
            ),
            "the initial state violates",
        ),
    ];
    for (name, text, fragment) in cases {
        let job = dir.path().join(name);
        std::fs::write(&job, text).expect("write job");
        let out_file = dir.path().join(format!("{name}.json"));
        let out = coordinator(&[
            "plan",
            job.to_str().expect("utf-8"),
            "--out",
            out_file.to_str().expect("utf-8"),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {stderr}");
        let prefix = format!("error: {}:", job.display());
        assert!(stderr.starts_with(&prefix), "{name}: {stderr}");
        assert!(stderr.contains(fragment), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert!(
            !Path::new(&out_file).exists(),
            "{name}: wrote output despite the error"
        );
    }
}
