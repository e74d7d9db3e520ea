//! `trainer train` and `trainer eval` end to end: the loss goes down, a resumed
//! run gives the uninterrupted run's weights, the scoring is right (the expert
//! scores 1, random picks about 0), and bad input is refused with nothing written.

use std::collections::BTreeMap;

use tch::Tensor;

use crate::support::{hanoi, json, path, trainer};

const SMALL: [&str; 4] = ["--set", "train.every=10", "--set", "train.warmup=5"];

fn weights(dir: &std::path::Path) -> BTreeMap<String, Tensor> {
    Tensor::read_safetensors(dir.join("model.safetensors"))
        .expect("weights")
        .into_iter()
        .collect()
}

#[test]
fn a_few_steps_lower_the_loss() {
    let data = hanoi(2);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("m");
    let mut args = vec![
        "train",
        "--dataset",
        path(data),
        "--out",
        path(&out),
        "--steps",
        "40",
        "--json",
    ];
    args.extend(SMALL);
    let v = json(&trainer(&args));
    assert_eq!(v["steps"], 40);
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("state.json")).expect("state"))
            .expect("JSON");
    let history = state["history"].as_array().expect("history");
    let loss = |k: usize| history[k][1].as_f64().expect("a loss");
    assert!(
        loss(history.len() - 1) < loss(0),
        "the loss did not go down: {history:?}"
    );
    assert!(
        history.iter().all(|h| h[2].is_number()),
        "every checkpoint logs a validation loss"
    );
}

#[test]
fn a_killed_and_resumed_run_gives_the_uninterrupted_weights() {
    let data = hanoi(2);
    let dir = tempfile::tempdir().expect("temp dir");
    let (whole, killed) = (dir.path().join("whole"), dir.path().join("killed"));
    let args = |out: &std::path::Path| -> Vec<String> {
        let mut a: Vec<String> = [
            "train",
            "--dataset",
            path(data),
            "--out",
            path(out),
            "--steps",
            "20",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(
            [
                "--set",
                "train.every=5",
                "--set",
                "train.warmup=5",
                "--threads",
                "1",
            ]
            .map(String::from),
        );
        a
    };
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args(&whole))
        .output()
        .expect("runs");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    // SIGKILL once a checkpoint past step 5 is on disk, wherever the run is then.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args(&killed))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starts");
    let stderr = child.stderr.take().expect("piped");
    for line in std::io::BufRead::lines(std::io::BufReader::new(stderr)) {
        if line.expect("utf-8").starts_with("step 10:") {
            break;
        }
    }
    child.kill().expect("kill");
    child.wait().expect("reaped");
    let mut resume = args(&killed);
    resume.extend(["--resume".into(), "--json".into()]);
    let resume: Vec<&str> = resume.iter().map(String::as_str).collect();
    assert_eq!(json(&trainer(&resume))["steps"], 20);
    // The model names its dataset by identity, not by this machine's path.
    let config = std::fs::read_to_string(whole.join("config.json")).expect("config.json");
    let config: serde_json::Value = serde_json::from_str(&config).expect("JSON");
    let manifest = std::fs::read(data.join("manifest.json")).expect("manifest");
    assert_eq!(
        config["dataset_identity"]["manifest_sha256"],
        leap_dataset::shard::sha256_hex(&manifest)
    );
    assert!(config.get("dataset").is_none(), "{config}");
    assert!(
        !config.to_string().contains(path(data)),
        "the dataset's path is in config.json: {config}"
    );
    let (a, b) = (weights(&whole), weights(&killed));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, t) in &a {
        assert!(
            t.equal(&b[name]),
            "{name} differs between the whole and the resumed run"
        );
    }
    // Without --resume, a model folder is never overwritten.
    let again = trainer(&["train", "--dataset", path(data), "--out", path(&whole)]);
    assert_eq!(again.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("already holds a model; pass --resume")
    );
}

#[test]
fn the_expert_scores_one_and_random_picks_about_zero() {
    for job in ["jobs/hanoi.toml", "jobs/river.toml"] {
        let expert = json(&trainer(&[
            "eval",
            "--job",
            job,
            "--policy",
            "expert",
            "--episodes",
            "3",
            "--rollouts",
            "2",
            "--json",
        ]));
        assert_eq!(expert["mean_success"], 1.0, "{job}: {expert}");
        // Whole puzzles, each step from the scene the last one left: the expert solves them.
        let rolled = &expert["rollouts"];
        assert_eq!(rolled["solved"], 2, "{job}: {rolled}");
        // To the job file's [goal]: the tower on another stand, everyone across.
        let goal = match job {
            "jobs/hanoi.toml" => "blue[green,yellow,gray] red[] brown[]",
            _ => "red_land{} boat{} green_land{human,sheep,wolf,grass}",
        };
        assert_eq!(rolled["target"], goal, "{job}: {rolled}");
        assert!(
            rolled["steps_per_puzzle"].as_u64() > Some(1),
            "{job}: {rolled}"
        );
        let random = json(&trainer(&[
            "eval",
            "--job",
            job,
            "--policy",
            "random",
            "--episodes",
            "3",
            "--rollouts",
            "2",
            "--json",
        ]));
        assert_eq!(random["rollouts"]["solved"], 0, "{job}: {random}");
        assert!(
            random["mean_success"].as_f64().expect("a score") <= 0.1,
            "{job}: {random}"
        );
        let ops = expert["per_operation"].as_object().expect("per operation");
        assert!(ops.values().all(|o| o["episodes"] == 3));
    }
}

#[test]
fn bad_input_is_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().expect("temp dir");
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let out = dir.path().join("never");
    let r = trainer(&["train", "--dataset", path(&empty), "--out", path(&out)]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("has no manifest.json"));
    assert!(!out.exists(), "a refused training writes nothing");
    // A Hanoi model on River, and on a Hanoi job whose operations were renamed.
    let model = dir.path().join("m");
    let mut args = vec![
        "train",
        "--dataset",
        path(hanoi(2)),
        "--out",
        path(&model),
        "--steps",
        "2",
    ];
    args.extend(SMALL);
    json(&{
        let mut a = args.clone();
        a.push("--json");
        trainer(&a)
    });
    let plot = dir.path().join("plot.png");
    for (job, extra, fragment) in [
        ("jobs/river.toml", None, "trained on task `hanoi`"),
        (
            "jobs/hanoi.toml",
            Some("operations.0.name=shift_{entity}_to_{to}"),
            "whose operations differ",
        ),
    ] {
        let mut a = vec![
            "eval",
            "--model",
            path(&model),
            "--job",
            job,
            "--plot",
            path(&plot),
        ];
        if let Some(set) = extra {
            a.extend(["--set", set]);
        }
        let r = trainer(&a);
        let msg = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{msg}");
        assert!(msg.contains(fragment), "{msg}");
        assert!(!plot.exists(), "a refused evaluation writes nothing");
    }
    let r = trainer(&["eval", "--job", "jobs/hanoi.toml"]);
    assert!(String::from_utf8_lossy(&r.stderr).contains("--policy model needs --model"));
}

#[test]
fn a_trajectory_dataset_is_refused_naming_what_trains_on_it() {
    // The manifest says what a demo records: the trainer reads one-frame
    // pick-and-place records, and says so before reading anything else.
    let dir = tempfile::tempdir().expect("temp dir");
    let data = dir.path().join("trajectory");
    std::fs::create_dir(&data).expect("folder");
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(hanoi(2).join("manifest.json")).expect("manifest"))
            .expect("JSON");
    manifest["record"] = "trajectory".into();
    std::fs::write(
        data.join("manifest.json"),
        serde_json::to_vec(&manifest).expect("JSON"),
    )
    .expect("written");
    let out = dir.path().join("m");
    let run = trainer(&["train", "--dataset", path(&data), "--out", path(&out)]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("is a trajectory dataset") && stderr.contains("lerobot-train"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing written");
}
