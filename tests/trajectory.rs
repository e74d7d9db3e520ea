//! Trajectory datasets end to end: `record = "trajectory"` builds the same
//! bytes with one worker or three and across a kill and resume, numbers its
//! episodes and frames contiguously over every shard, and refuses settings
//! out of range at load with their line.

use std::path::Path;
use std::process::{Command, Stdio};

use crate::support::{assert_same_files, coordinator, refused, repo, submit, summary};

/// A small River trajectory build: one seed, small frames.
const TRAJECTORY: &[&str] = &[
    "--set",
    "dataset.record=\"trajectory\"",
    "--set",
    "dataset.demos_per_transition=1",
    "--set",
    "dataset.transitions_per_shard=30",
    "--set",
    "dataset.resolution=[64, 48]",
];

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("reads")).expect("JSON")
}

#[test]
fn a_trajectory_build_is_the_same_whatever_the_workers_and_a_kill() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (one, three) = (dir.path().join("one"), dir.path().join("three"));
    let a = summary(&submit(
        "jobs/river.toml",
        &one,
        &[TRAJECTORY, &["--workers", "1"]].concat(),
    ));
    assert_eq!(a["demos"], 92);
    summary(&submit(
        "jobs/river.toml",
        &three,
        &[TRAJECTORY, &["--workers", "3"]].concat(),
    ));
    assert_same_files(&one, &three);

    let info = read_json(&one.join("meta/info.json"));
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 92);
    let frames = info["total_frames"].as_u64().expect("frames");
    // A pick and place takes about two seconds: some 20 frames.
    assert!(frames > 92 * 10, "{frames} frames for 92 pick-and-places");
    assert_eq!(
        info["features"]["observation.state"]["names"][0],
        "shoulder_pan"
    );
    let front = &info["features"]["observation.images.front"];
    assert_eq!(front["shape"], serde_json::json!([48, 64, 3]));
    // Colour frames are videos by default (depth stays PNG images).
    assert_eq!(front["dtype"], "video");
    assert_eq!(front["info"]["video.codec"], "h264");
    assert_eq!(
        info["features"]["observation.depth.front"]["dtype"],
        "image"
    );
    assert!(
        info["video_path"]
            .as_str()
            .is_some_and(|p| p.contains("{video_key}"))
    );
    // The data files hold every frame once; the workers' shards stay in .leap.
    let manifest = read_json(&one.join("manifest.json"));
    let rows: u64 = manifest["shards"]
        .as_array()
        .expect("shards")
        .iter()
        .map(|s| {
            assert!(s["path"].as_str().expect("path").starts_with("data/"));
            s["rows"].as_u64().expect("rows")
        })
        .sum();
    assert_eq!(rows, frames);
    // One video per camera and data file, every frame in each.
    let videos = manifest["videos"].as_array().expect("videos");
    assert_eq!(
        videos.len(),
        3 * manifest["shards"].as_array().map_or(0, Vec::len)
    );
    for camera in ["front", "left", "right"] {
        let path = format!("videos/observation.images.{camera}/chunk-000/file-000.mp4");
        assert!(one.join(&path).is_file(), "{path}");
        let frames_in: u64 = videos
            .iter()
            .filter(|v| v["path"].as_str().is_some_and(|p| p.contains(camera)))
            .map(|v| v["rows"].as_u64().expect("rows"))
            .sum();
        assert_eq!(frames_in, frames, "{camera}");
    }
    assert!(
        one.join(".leap/frames/chunk-000/file-000.parquet")
            .is_file()
    );
    let verified = coordinator(&["verify", one.to_str().expect("utf-8")]);
    assert!(
        verified.status.success(),
        "{}",
        String::from_utf8_lossy(&verified.stdout)
    );

    // What reads one-frame records says it does not read these.
    let sheet = dir.path().join("sheet.png");
    let inspect = coordinator(&[
        "inspect",
        one.to_str().expect("utf-8"),
        "--contact-sheet",
        sheet.to_str().expect("utf-8"),
    ]);
    assert!(refused(&inspect).contains("is a trajectory dataset"));
    assert!(!sheet.exists());
    let exported = dir.path().join("ravens");
    let export = coordinator(&[
        "export",
        one.to_str().expect("utf-8"),
        "--format",
        "ravens",
        "--out",
        exported.to_str().expect("utf-8"),
    ]);
    assert!(refused(&export).contains("lerobot-train"));
    assert!(!exported.exists());

    // Killed in stage 2, then resumed: the same bytes.
    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", "jobs/river.toml", "--json", "--out"])
        .arg(&killed)
        .args(TRAJECTORY)
        .args(["--workers", "2"])
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let stderr = child.stderr.take().expect("piped");
    use std::io::BufRead;
    for line in std::io::BufReader::new(stderr).lines() {
        if line.expect("utf-8").contains("stage 2/2: demos") {
            child.kill().expect("kill");
            break;
        }
    }
    child.wait().expect("reaped");
    summary(&submit("jobs/river.toml", &killed, TRAJECTORY));
    assert_same_files(&one, &killed);
}

#[test]
fn trajectory_settings_out_of_range_are_refused_with_their_line() {
    let cases: [(&str, &str); 3] = [
        ("dataset.fps=7", "fps is 7; it must divide the physics rate"),
        ("dataset.fps=60", "one of 1, 2, 3, 4, 5, 6, 8, 10"),
        ("dataset.resolution=[1024, 768]", "width must be 16-640"),
    ];
    for (set, message) in cases {
        let out = coordinator(&["plan", "jobs/river.toml", "--set", set]);
        let stderr = refused(&out);
        assert!(stderr.contains(message), "{set}: {stderr}");
        assert!(stderr.contains("--set"), "{set}: names the flag: {stderr}");
    }
    let dry = coordinator(&[
        "plan",
        "jobs/river.toml",
        "--set",
        "dataset.record=\"trajectory\"",
        "--set",
        "dataset.mode=\"dry-run\"",
    ]);
    assert!(refused(&dry).contains("simulates nothing"));
    // H.264's 4:2:0 frames have an even size; PNG images need not.
    let odd = [
        "plan",
        "jobs/river.toml",
        "--set",
        "dataset.record=\"trajectory\"",
        "--set",
        "dataset.resolution=[65, 48]",
    ];
    let stderr = refused(&coordinator(&odd));
    assert!(
        stderr.contains("use [66, 48], or frames = \"images\""),
        "{stderr}"
    );
    let images = coordinator(&[&odd[..], &["--set", "dataset.frames=\"images\""]].concat());
    assert!(
        images.status.success(),
        "{}",
        String::from_utf8_lossy(&images.stderr)
    );
    let codec = coordinator(&[&odd[..4], &["--set", "dataset.frames=\"av1\""]].concat());
    assert!(refused(&codec).contains("frames"), "names the key");
}
