//! `worker run-one` and `worker render` end to end: the real binary, real physics.

use std::process::Output;

use crate::support::worker;

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn run_one_reports_the_transition() {
    let stdout = ok(&worker(&[
        "run-one",
        "jobs/hanoi.toml",
        "--transition",
        "5",
        "--seed",
        "3",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("one JSON object");
    for key in [
        "success",
        "from",
        "to",
        "observed",
        "pick",
        "place",
        "sim_steps",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["success"], true, "{v}");
    assert_eq!(v["observed"], v["to"]);
    assert!(v["sim_steps"].as_u64().expect("steps") > 100);
    assert_eq!(v["pick"]["position"].as_array().expect("xyz").len(), 3);
    assert_eq!(v["place"]["quaternion"].as_array().expect("xyzw").len(), 4);
}

/// Two separate processes, same inputs: byte-identical pose dictionaries and images.
#[test]
fn two_processes_give_identical_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut outputs = Vec::new();
    for run in ["a", "b"] {
        let out = dir.path().join(run);
        ok(&worker(&[
            "run-one",
            "jobs/chess.toml",
            "--transition",
            "17",
            "--seed",
            "11",
            "--cameras",
            "--out",
            out.to_str().expect("utf-8"),
        ]));
        outputs.push(out);
    }
    let files = [
        "outcome.json",
        "heightmap.png",
        "colormap.png",
        "front_rgb.png",
        "front_depth.png",
        "left_rgb.png",
        "right_depth.png",
    ];
    for f in files {
        let a = std::fs::read(outputs[0].join(f)).expect("first run wrote it");
        let b = std::fs::read(outputs[1].join(f)).expect("second run wrote it");
        assert!(!a.is_empty(), "{f} is empty");
        assert!(a == b, "{f} differs between processes");
    }
}

#[test]
fn render_writes_viewable_pngs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("river");
    ok(&worker(&[
        "render",
        "jobs/river.toml",
        "--seed",
        "2",
        "--out",
        out.to_str().expect("utf-8"),
    ]));
    for f in [
        "heightmap.png",
        "heightmap_preview.png",
        "colormap.png",
        "front_rgb.png",
        "left_rgb.png",
        "right_rgb.png",
        "front_depth.png",
        "poses.json",
    ] {
        let bytes = std::fs::read(out.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        if f.ends_with(".png") {
            assert_eq!(&bytes[1..4], b"PNG", "{f}");
        }
    }
    let poses: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("poses.json")).expect("poses"))
            .expect("JSON");
    for name in [
        "human",
        "sheep",
        "wolf",
        "grass",
        "red_land",
        "boat",
        "green_land",
    ] {
        assert!(poses.get(name).is_some(), "pose of {name} missing");
    }
}

#[test]
fn bad_ids_fail_cleanly() {
    let out = worker(&["run-one", "jobs/hanoi.toml", "--transition", "999"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("transition 999 does not exist"));
    let out = worker(&[
        "render",
        "jobs/hanoi.toml",
        "--state",
        "999",
        "--out",
        "/tmp/leap-never",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("state 999 does not exist"));
}
