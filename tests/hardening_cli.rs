//! What an adversarial tester broke, end to end through the real binaries: data
//! written outside the dataset folder or lost, silent corruption, panics and
//! hangs, and unclear errors. Each test failed before its fix.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use leap_fixtures::workspace::copy_of_the_tasks;

use crate::support::{
    BALL_URDF, RIVER_SMALL, ROLLING_BALL, coordinator, files, refused, repo, submit, summary,
    worker,
};

fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn built_river(dir: &Path) -> PathBuf {
    let out = dir.join("river");
    summary(&submit("jobs/river.toml", &out, RIVER_SMALL));
    out
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8")
}

// --- Data loss and writing outside the dataset folder --------------------------

#[test]
fn plan_never_writes_over_its_job_file() {
    let dir = tempdir();
    let job = dir.path().join("river.toml");
    std::fs::copy(repo().join("jobs/river.toml"), &job).expect("copy");
    let before = std::fs::read(&job).expect("read");
    let msg = refused(&coordinator(&["plan", path(&job), "--out", path(&job)]));
    assert!(msg.contains("is the job file itself"), "{msg}");
    assert_eq!(
        std::fs::read(&job).expect("read"),
        before,
        "the job file is intact"
    );
    // Another spelling of the same file is caught too.
    let other = dir.path().join(".").join("river.toml");
    refused(&coordinator(&["plan", path(&job), "--out", path(&other)]));
    assert_eq!(std::fs::read(&job).expect("read"), before);
}

#[test]
fn task_names_cannot_escape_the_datasets_folder() {
    let dir = tempdir();
    let job = repo().join("jobs/river.toml");
    for name in ["../../etc", "/abs/path", ""] {
        let out = Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(["submit", path(&job), "--set"])
            .arg(format!("task.name=\"{name}\""))
            .current_dir(dir.path())
            .output()
            .expect("runs");
        let msg = refused(&out);
        assert!(
            msg.contains("not usable as a folder name"),
            "{name:?}: {msg}"
        );
    }
    assert!(
        std::fs::read_dir(dir.path())
            .expect("list")
            .next()
            .is_none(),
        "nothing was created"
    );
}

#[test]
fn a_new_folder_is_locked_before_it_is_claimed() {
    let dir = tempdir();
    let out = dir.path().join("river");
    // Someone else holds the lock of a folder that has no job file yet.
    std::fs::create_dir_all(out.join(".leap")).expect("mkdir");
    let lock = std::fs::File::create(out.join(".leap/lock")).expect("lock file");
    lock.try_lock().expect("locked");
    let msg = refused(&submit("jobs/river.toml", &out, RIVER_SMALL));
    assert!(
        msg.contains("another `coordinator submit` is building"),
        "{msg}"
    );
    assert!(!out.join("job.toml").exists(), "the loser wrote nothing");
    drop(lock);
    // Two different builds racing for one new folder: one wins, the other is
    // refused, and the folder holds one consistent dataset.
    for round in 0..4 {
        let out = dir.path().join(format!("race-{round}"));
        let start = |seed: &str| {
            Command::new(env!("CARGO_BIN_EXE_coordinator"))
                .args(["submit", "jobs/river.toml", "--json", "--out", path(&out)])
                .args(RIVER_SMALL)
                .args(["--set", seed])
                .current_dir(repo())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .expect("starts")
        };
        let (a, b) = (start("dataset.seed=0"), start("dataset.seed=1"));
        let (a, b) = (
            a.wait_with_output().expect("a"),
            b.wait_with_output().expect("b"),
        );
        let wins = [&a, &b].iter().filter(|o| o.status.success()).count();
        assert!(wins >= 1, "round {round}: neither build finished");
        let winner = if a.status.success() { &a } else { &b };
        let manifest: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("manifest.json")).expect("manifest"))
                .expect("JSON");
        let job_toml = std::fs::read_to_string(out.join("job.toml")).expect("job.toml");
        let seed = summary(winner)["out"].clone();
        assert_eq!(seed, serde_json::json!(out));
        assert_eq!(manifest["counts"]["demos"], 92, "round {round}");
        // The manifest's seeds are the job file's seed.
        let first_seed = manifest["state_configs"][0]["path"].as_str().expect("path");
        let want = if job_toml.contains("seed = 1") {
            "states/seed-000001.json"
        } else {
            "states/seed-000000.json"
        };
        assert_eq!(
            first_seed, want,
            "round {round}: job.toml and data disagree"
        );
        assert_eq!(
            files(&out)
                .keys()
                .filter(|k| k.starts_with("states/"))
                .count(),
            1,
            "round {round}: one build's state files only"
        );
    }
}

#[test]
fn clean_up_never_follows_links_or_touches_foreign_files() {
    let dir = tempdir();
    let out = built_river(dir.path());
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).expect("mkdir");
    for name in [".x.tmp-1", ".x.leap-tmp-1"] {
        std::fs::write(elsewhere.join(name), "keep").expect("write");
    }
    std::os::unix::fs::symlink(&elsewhere, out.join("link")).expect("symlink");
    // Inside the folder: a temporary of ours (stale) and a user's look-alike.
    std::fs::write(out.join("data/.file-000.parquet.leap-tmp-999999"), "stale").expect("write");
    std::fs::write(out.join(".notes.tmp-1"), "mine").expect("write");
    // Links to the folder itself would loop a walk that follows them.
    std::os::unix::fs::symlink(".", out.join("a")).expect("symlink");
    std::os::unix::fs::symlink(".", out.join("b")).expect("symlink");
    let child = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["submit", "jobs/river.toml", "--json", "--out", path(&out)])
        .args(RIVER_SMALL)
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let output = wait_bounded(child, Duration::from_secs(120));
    assert_eq!(summary(&output)["up_to_date"], true);
    for name in [".x.tmp-1", ".x.leap-tmp-1"] {
        assert!(elsewhere.join(name).exists(), "{name} outside was removed");
    }
    assert!(
        out.join(".notes.tmp-1").exists(),
        "a file not named as ours was removed"
    );
    assert!(!out.join("data/.file-000.parquet.leap-tmp-999999").exists());
}

/// Waits for `child`, killing it (and failing) past `limit`: a hang is a failure.
fn wait_bounded(mut child: std::process::Child, limit: Duration) -> std::process::Output {
    let started = Instant::now();
    loop {
        if child.try_wait().expect("poll").is_some() {
            return child.wait_with_output().expect("output");
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            panic!("the command hung for {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

// --- Silent corruption, wrong output ------------------------------------------

#[test]
fn submit_repairs_what_the_manifest_vouches_for() {
    let dir = tempdir();
    let out = built_river(dir.path());
    let reference = files(&out);
    // Deleted metadata, junk metadata, a corrupt manifest: each is rebuilt.
    let damage: [(&str, Option<&[u8]>); 3] = [
        ("meta/info.json", None),
        ("meta/tasks.parquet", Some(b"junk")),
        ("manifest.json", Some(b"{1: 2}")),
    ];
    for (file, bytes) in damage {
        match bytes {
            None => std::fs::remove_file(out.join(file)).expect("rm"),
            Some(b) => std::fs::write(out.join(file), b).expect("write"),
        }
        if file == "manifest.json" {
            let msg = refused(&coordinator(&["inspect", path(&out)]));
            assert_eq!(msg.matches("key must be a string").count(), 1, "{msg}");
            assert!(msg.contains("manifest.json is corrupt") && msg.contains("coordinator submit"));
        }
        let again = summary(&submit("jobs/river.toml", &out, RIVER_SMALL));
        assert_eq!(again["up_to_date"], false, "{file} was not noticed");
        assert_eq!(files(&out), reference, "{file} was not repaired");
    }
}

#[test]
fn verify_and_inspect_catch_damaged_shards() {
    let dir = tempdir();
    let out = built_river(dir.path());
    let ok = coordinator(&["verify", path(&out)]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("match the manifest"));
    let shard = out.join("data/chunk-000/file-001.parquet");
    let good = std::fs::read(&shard).expect("shard");
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 0x10;
    let cases: [(&str, Option<Vec<u8>>, bool); 3] = [
        ("truncated", Some(good[..good.len() - 100].to_vec()), true),
        ("deleted", None, true),
        ("bit-flipped", Some(flipped), false),
    ];
    for (what, bytes, inspect_sees_it) in cases {
        match &bytes {
            Some(b) => std::fs::write(&shard, b).expect("write"),
            None => std::fs::remove_file(&shard).expect("rm"),
        }
        let msg = refused(&coordinator(&["verify", path(&out)]));
        let stdout =
            String::from_utf8_lossy(&coordinator(&["verify", path(&out)]).stdout).into_owned();
        assert!(
            stdout.contains("data/chunk-000/file-001.parquet") && msg.contains("1 of"),
            "{what}: {stdout} {msg}"
        );
        let inspect = coordinator(&["inspect", path(&out)]);
        assert_eq!(
            !inspect.status.success(),
            inspect_sees_it,
            "{what}: inspect"
        );
        std::fs::write(&shard, &good).expect("restore");
    }
    let verify = coordinator(&["verify", path(&out), "--json"]);
    assert_eq!(summary(&verify)["ok"], true);
}

/// Found by a tester: two services sharing a data folder left a version
/// whose `job.toml` said seed 100 while its shard held seed 200, with a
/// manifest vouching for those bytes, and `verify` passed. It reads each
/// shard's demos against what the dataset's own job file makes.
#[test]
fn verify_catches_a_shard_another_build_wrote() {
    let dir = tempdir();
    let build = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        let mut args = RIVER_SMALL.to_vec();
        args.extend(["--set", seed]);
        summary(&submit("jobs/river.toml", &out, &args));
        out
    };
    let ours = build("seed-100", "dataset.seed=100");
    let theirs = build("seed-200", "dataset.seed=200");
    let name = "data/chunk-000/file-001.parquet";
    let foreign = std::fs::read(theirs.join(name)).expect("shard");
    std::fs::write(ours.join(name), &foreign).expect("write");
    // The manifest vouches for the foreign bytes, as the other build's did.
    let manifest_path = ours.join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest_path).expect("manifest")).expect("json");
    let their_manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(theirs.join("manifest.json")).expect("manifest"))
            .expect("json");
    let entry = |m: &serde_json::Value| {
        m["shards"]
            .as_array()
            .expect("shards")
            .iter()
            .position(|s| s["path"] == name)
            .expect("listed")
    };
    let (at, their_at) = (entry(&manifest), entry(&their_manifest));
    manifest["shards"][at] = their_manifest["shards"][their_at].clone();
    std::fs::write(
        &manifest_path,
        serde_json::to_vec_pretty(&manifest).expect("json"),
    )
    .expect("write");
    let verify = coordinator(&["verify", path(&ours)]);
    let msg = refused(&verify);
    let stdout = String::from_utf8_lossy(&verify.stdout);
    assert!(
        stdout.contains(&format!(
            "{name}: row 0 holds seed 200, its job's seed is 100"
        )) && stdout.contains("does not match the dataset's job file")
            && msg.contains("1 of"),
        "{stdout} {msg}"
    );
    // A shard the job file does not make, listed and vouched for, is caught too.
    let extra = "data/chunk-000/file-999.parquet";
    std::fs::write(ours.join(extra), &foreign).expect("write");
    let mut listed = their_manifest["shards"][their_at].clone();
    listed["path"] = extra.into();
    manifest["shards"]
        .as_array_mut()
        .expect("shards")
        .push(listed);
    std::fs::write(
        &manifest_path,
        serde_json::to_vec_pretty(&manifest).expect("json"),
    )
    .expect("write");
    let stdout =
        String::from_utf8_lossy(&coordinator(&["verify", path(&ours)]).stdout).into_owned();
    assert!(
        stdout.contains(&format!(
            "{extra}: listed by the manifest, but the dataset's job file makes no such shard"
        )),
        "{stdout}"
    );
    // The other build's own folder is whole.
    assert_eq!(
        summary(&coordinator(&["verify", path(&theirs), "--json"]))["ok"],
        true
    );
}

#[test]
fn assets_are_part_of_a_builds_identity() {
    let dir = tempdir();
    let jobs = copy_of_the_tasks(dir.path());
    let job = jobs.join("river.toml");
    let out = dir.path().join("river");
    let mut args = vec!["submit", path(&job), "--json", "--out", path(&out)];
    args.extend_from_slice(RIVER_SMALL);
    summary(&coordinator(&args));
    // A comment-only edit is the same job: the dataset stays complete.
    let text = std::fs::read_to_string(&job).expect("job");
    std::fs::write(&job, format!("# edited\n{text}")).expect("write");
    assert_eq!(summary(&coordinator(&args))["up_to_date"], true);
    // An edited URDF and a lost shard: a resume would mix old and new geometry.
    let urdf = dir.path().join("assets/river/boat.urdf");
    let edited = std::fs::read_to_string(&urdf)
        .expect("urdf")
        .replacen("0.0125", "0.0150", 1);
    std::fs::write(&urdf, edited).expect("write");
    std::fs::remove_file(out.join("data/chunk-000/file-001.parquet")).expect("rm");
    let msg = refused(&coordinator(&args));
    assert!(
        msg.contains("was built from other assets (river/boat.urdf changed"),
        "{msg}"
    );
}

#[test]
fn a_build_whose_demos_fail_exits_non_zero_with_a_summary() {
    let dir = tempdir();
    let out = dir.path().join("river");
    let mut args = RIVER_SMALL.to_vec();
    args.extend(["--set", "scene.tolerance.position_m=0.000000001"]);
    let msg = refused(&submit("jobs/river.toml", &out, &args));
    assert!(
        msg.contains(
            "92 of 92 demos failed (100.0%), more than dataset.max_failed_fraction = 0.25"
        ),
        "{msg}"
    );
    assert!(
        out.join("manifest.json").exists(),
        "the dataset is still written"
    );
    // The limit is a setting.
    args.extend(["--set", "dataset.max_failed_fraction=1"]);
    let other = dir.path().join("river-allowed");
    assert_eq!(
        summary(&submit("jobs/river.toml", &other, &args))["failed"],
        92
    );
}

// --- Panics, stack overflow, out of memory, hang --------------------------------

#[test]
fn a_urdf_without_links_is_refused_cleanly() {
    let dir = tempdir();
    let jobs = copy_of_the_tasks(dir.path());
    std::fs::write(
        dir.path().join("assets/hanoi/ring_gray.urdf"),
        "<robot name=\"empty\"></robot>",
    )
    .expect("write");
    let job = jobs.join("hanoi.toml");
    let out = dir.path().join("hanoi");
    let msg = refused(&coordinator(&[
        "submit",
        path(&job),
        "--out",
        path(&out),
        "--set",
        "dataset.demos_per_transition=1",
    ]));
    assert!(
        msg.contains("ring_gray.urdf") && msg.contains("declares no <link>"),
        "{msg}"
    );
    assert!(!out.exists(), "a refused job writes nothing");
    let msg = refused(&worker(&["run-one", path(&job), "--transition", "0"]));
    assert!(msg.contains("declares no <link>"), "{msg}");
}

#[test]
fn sizes_that_cannot_fit_are_refused_at_once() {
    let started = Instant::now();
    let msg = refused(&coordinator(&[
        "submit",
        "jobs/river.toml",
        "--set",
        "dataset.demos_per_transition=1000000000",
    ]));
    assert!(
        msg.contains("1000000000 demos per transition x 92 transitions")
            && msg.contains("more than one build tracks"),
        "{msg}"
    );
    let dir = tempdir();
    let wide = dir.path().join("wide.toml");
    let mut text = String::from("[task]\nname = \"wide\"\n");
    for e in 0..50 {
        text.push_str(&format!("[[entities]]\nname = \"e{e}\"\n"));
    }
    for p in 0..3 {
        text.push_str(&format!("[[positions]]\nname = \"p{p}\"\nkind = \"set\"\n"));
    }
    let all: Vec<String> = (0..50).map(|e| format!("\"e{e}\"")).collect();
    text.push_str(&format!("[initial]\np0 = [{}]\n", all.join(", ")));
    text.push_str("[[operations]]\nname = \"m_{entity}_{to}\"\ngoal = \"move {entity} to {to}\"\n");
    std::fs::write(&wide, text).expect("write");
    let msg = refused(&coordinator(&["plan", path(&wide)]));
    assert!(msg.contains("7.18e23 candidate states"), "{msg}");
    // Both refusals came from estimates, not from allocating (a generous bound
    // against the seconds-to-minutes an attempt took).
    assert!(started.elapsed() < Duration::from_secs(60));
}

#[test]
fn huge_expressions_are_an_error_not_an_abort() {
    let dir = tempdir();
    let job = dir.path().join("river.toml");
    let long = vec!["count(boat) <= 2"; 12_000].join(" && ");
    let text = std::fs::read_to_string(repo().join("jobs/river.toml"))
        .expect("river")
        .replace("capacity = \"", &format!("capacity = \"{long} && "));
    std::fs::write(&job, text).expect("write");
    for args in [
        vec!["plan", path(&job)],
        vec!["run-one", path(&job), "--transition", "0"],
    ] {
        let out = if args[0] == "plan" {
            coordinator(&args)
        } else {
            worker(&args)
        };
        let msg = refused(&out);
        assert!(msg.contains("the expression is too large"), "{msg}");
    }
}

// --- Unclear errors -----------------------------------------------------------

#[test]
fn set_errors_name_the_flag() {
    for (setting, fragment) in [
        ("nope=1", "unknown field `nope`"),
        ("a.b.c.d=1", "unknown field `a`"),
        ("operations.0=1", "is a table; set one of its keys"),
        ("dataset.seed=01", "`01` is not a TOML value"),
    ] {
        let msg = refused(&coordinator(&["plan", "jobs/river.toml", "--set", setting]));
        assert!(
            msg.starts_with(&format!("error: --set {setting}: ")) && msg.contains(fragment),
            "{setting}: {msg}"
        );
    }
    // Beside a valid flag, before or after it, the mistaken one is named.
    for (setting, fragment) in [
        ("a.b.c.d=1", "unknown field `a`"),
        ("foo.bar=1", "unknown field `foo`"),
        ("dataset.nope.x=1", "unknown field `nope`"),
        ("dataset.seed=-1", "invalid value"),
    ] {
        let other = if setting.starts_with("dataset.seed") {
            "task.description=x"
        } else {
            "dataset.seed=3"
        };
        for (first, second) in [(setting, other), (other, setting)] {
            let msg = refused(&coordinator(&[
                "plan",
                "jobs/river.toml",
                "--set",
                first,
                "--set",
                second,
            ]));
            assert!(
                msg.starts_with(&format!("error: --set {setting}: ")) && msg.contains(fragment),
                "--set {first} --set {second}: {msg}"
            );
        }
    }
}

#[test]
fn impossible_numbers_and_names_are_refused_by_submit() {
    let dir = tempdir();
    for (setting, fragment) in [
        // Parquet stores seeds as int64: the last seed must fit.
        (
            "dataset.seed=9223372036854775807",
            "seeds run from 9223372036854775807 to 9223372036854775808",
        ),
        ("dataset.demos_per_transition=0", "would be empty"),
        ("dataset.transitions_per_shard=0", "at least 1"),
    ] {
        let out = dir.path().join("refused");
        let msg = refused(&submit(
            "jobs/river.toml",
            &out,
            &["--set", "dataset.demos_per_transition=2", "--set", setting],
        ));
        assert!(
            msg.contains(&format!("--set {setting}")) && msg.contains(fragment),
            "{setting}: {msg}"
        );
        assert!(!out.exists(), "{setting}: nothing is written");
    }
    // Names: ASCII letters, digits and `_`, and the message says so.
    let text = std::fs::read_to_string(repo().join("jobs/river.toml"))
        .expect("river")
        .replace("\"wolf\"", "\"w\u{f6}lf\"");
    let job = dir.path().join("river.toml");
    std::fs::write(&job, text).expect("job file");
    let msg = refused(&coordinator(&["plan", job.to_str().expect("utf-8")]));
    assert!(msg.contains("use ASCII letters"), "{msg}");
}

#[test]
fn worker_warnings_carry_no_colour_codes_off_a_terminal() {
    // A worker with nobody to connect to warns while it retries.
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(["--connect", "tcp/127.0.0.1:9", "--connect-timeout", "1"])
        .output()
        .expect("worker runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("WARN") && stderr.contains("error:"),
        "it warns, then fails: {stderr}"
    );
    assert!(!stderr.contains('\u{1b}'), "ANSI codes: {stderr:?}");
}

#[test]
fn output_paths_are_named_in_errors() {
    let dir = tempdir();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").expect("write");
    let msg = refused(&submit("jobs/river.toml", &file, RIVER_SMALL));
    assert!(
        msg.contains(&format!("--out {} is a file", file.display())),
        "{msg}"
    );
    let msg = refused(&worker(&["assets", "--out", path(&file)]));
    assert!(
        msg.contains(&format!("--out {} is a file", file.display())),
        "{msg}"
    );
    let below = file.join("sub");
    let msg = refused(&worker(&["assets", "--out", path(&below)]));
    assert!(msg.contains(path(&below)), "{msg}");
    let msg = refused(&worker(&[
        "run-one",
        "jobs/river.toml",
        "--transition",
        "0",
        "--out",
        path(&file),
    ]));
    assert!(msg.contains("is a file, not a folder"), "{msg}");
    let msg = refused(&coordinator(&[
        "plan",
        "jobs/river.toml",
        "--out",
        path(dir.path()),
    ]));
    assert!(msg.contains("is a folder"), "{msg}");
}

#[test]
fn a_corrupt_shard_is_named_by_the_contact_sheet() {
    let dir = tempdir();
    let out = built_river(dir.path());
    let shard = out.join("data/chunk-000/file-000.parquet");
    let len = std::fs::metadata(&shard).expect("shard").len() as usize;
    std::fs::write(&shard, vec![b'x'; len]).expect("same size, junk bytes");
    let sheet = dir.path().join("sheet.png");
    let msg = refused(&coordinator(&[
        "inspect",
        path(&out),
        "--contact-sheet",
        path(&sheet),
    ]));
    assert!(
        msg.contains("file-000.parquet cannot be read") && msg.contains("coordinator verify"),
        "{msg}"
    );
}

#[test]
fn scene_mistakes_name_the_job_files_line() {
    let text = std::fs::read_to_string(repo().join("jobs/river.toml")).expect("river");
    let dir = tempdir();
    let cases = [
        (
            "position_m = 0.06",
            "position_m = -0.06",
            "tolerance.position_m is -0.06",
        ),
        (
            "position_m = 0.06",
            "position_m = nan",
            "tolerance.position_m is NaN",
        ),
        (
            "yaw_deg = 15.0",
            "yaw_deg = -inf",
            "tolerance.yaw_deg is -inf",
        ),
    ];
    for (from, to, fragment) in cases {
        let job = dir.path().join("river.toml");
        let mutated = text.replacen(from, to, 1);
        assert_ne!(mutated, text);
        std::fs::write(&job, &mutated).expect("write");
        let line = mutated.lines().position(|l| l.contains(to)).expect("line") + 1;
        for out in [
            worker(&["run-one", path(&job), "--transition", "0"]),
            coordinator(&["submit", path(&job), "--out", path(&dir.path().join("d"))]),
        ] {
            let msg = refused(&out);
            assert!(
                msg.contains(&format!("river.toml:{line}:")) && msg.contains(fragment),
                "{to}: {msg}"
            );
        }
        assert!(
            !dir.path().join("d").exists(),
            "a refused build writes nothing"
        );
    }
}

// --- Small things -------------------------------------------------------------

#[test]
fn warnings_carry_no_colour_codes_off_a_terminal() {
    let out = coordinator(&["plan", "jobs/chess.toml"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("WARN"),
        "chess warns about unreachable states: {stderr}"
    );
    assert!(!stderr.contains('\u{1b}'), "ANSI codes: {stderr:?}");
}

#[test]
fn zero_workers_are_refused_unless_others_may_join() {
    let msg = refused(&coordinator(&[
        "submit",
        "jobs/river.toml",
        "--workers",
        "0",
    ]));
    assert!(msg.contains("--workers 0 starts no local worker"), "{msg}");
}

#[test]
fn progress_shows_stage_one_on_its_own() {
    let dir = tempdir();
    let mut child = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args([
            "submit",
            "jobs/river.toml",
            "--out",
            path(&dir.path().join("r")),
        ])
        .args(RIVER_SMALL)
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let lines: Vec<String> = BufReader::new(child.stderr.take().expect("piped"))
        .lines()
        .map(|l| l.expect("utf-8"))
        .filter(|l| l.starts_with("progress:"))
        .collect();
    assert!(child.wait().expect("exit").success());
    let first_demo = lines
        .iter()
        .position(|l| l.contains("stage 2/2: demos") && !l.contains(" 0/92"))
        .expect("stage 2 lines");
    assert!(
        lines[..first_demo]
            .iter()
            .any(|l| l.contains("stage 1/2: state configurations 1/1 seeds")),
        "{lines:?}"
    );
    assert!(
        lines
            .last()
            .is_some_and(|l| l.contains("demos 92/92 demos")),
        "{lines:?}"
    );
}

// --- The service's round: bounds a careless command line cannot pass ------------

/// `submit --workers 100000` started processes until a process limit killed
/// them all, with advice about LEAP_WORKER that did not apply.
#[test]
fn local_workers_are_bounded_by_the_cores() {
    let dir = tempdir();
    let out = dir.path().join("river");
    for flags in [
        vec![
            "submit",
            "jobs/river.toml",
            "--workers",
            "100000",
            "--out",
            path(&out),
        ],
        vec!["serve", "--workers", "100000", "--state", path(&out)],
    ] {
        let o = coordinator(&flags);
        let msg = String::from_utf8_lossy(&o.stderr);
        // A usage error, as clap reports every bad flag.
        assert_eq!(o.status.code(), Some(2), "{msg}");
        assert!(
            msg.contains("100000 local workers on") && msg.contains("worker --connect"),
            "{msg}"
        );
        assert!(!out.exists(), "nothing is created");
    }
}

/// A closed stderr (its reader gone) ended the program with a panic, exit 101:
/// a build's progress lines, and an error's own line, are lost instead.
#[test]
fn a_closed_stderr_ends_nothing() {
    let dir = tempdir();
    let run = |args: &[&str]| {
        let (reader, writer) = std::io::pipe().expect("a pipe");
        drop(reader);
        Command::new(env!("CARGO_BIN_EXE_coordinator"))
            .args(args)
            .current_dir(repo())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(writer)
            .status()
            .expect("runs")
    };
    let out = dir.path().join("river");
    let mut args = vec!["submit", "jobs/river.toml", "--out", path(&out)];
    args.extend(RIVER_SMALL);
    assert_eq!(run(&args).code(), Some(0), "the build succeeds unseen");
    assert!(out.join("manifest.json").is_file(), "and is complete");
    assert_eq!(run(&["plan", "jobs/no-such-job.toml"]).code(), Some(1));
}

/// `run-one --out` into a dataset's folder wrote its files among the
/// dataset's, silently.
#[test]
fn run_one_never_writes_into_a_dataset() {
    let dir = tempdir();
    let out = built_river(dir.path());
    let before = files(&out);
    let msg = refused(&worker(&[
        "run-one",
        "jobs/river.toml",
        "--transition",
        "0",
        "--out",
        path(&out),
    ]));
    assert!(msg.contains("is a dataset's folder"), "{msg}");
    assert_eq!(files(&out), before, "the dataset is untouched");
}

/// Found on a real Slurm: submitted from the repository root, the script's
/// `worker` was the `worker/` crate folder ("cannot execute: Is a
/// directory"), and its fixed `--cpus-per-task=8` failed on smaller nodes.
/// Now the binary comes from LEAP_WORKER_BIN or PATH with a clear error, and
/// the slots are what Slurm granted. (The script itself is run; `echo`
/// stands in for the worker to show the command it would start.)
#[test]
fn the_slurm_script_names_a_missing_worker_and_takes_the_granted_cpus() {
    let script = repo().join("deploy/slurm-workers.sbatch");
    let text = std::fs::read_to_string(&script).expect("script");
    assert!(
        !text.contains("#SBATCH --cpus-per-task") && !text.contains("#SBATCH --mem"),
        "no fixed CPU or memory request: either fails on smaller nodes"
    );
    let run = |bin: &str, cpus: Option<&str>| {
        let mut cmd = Command::new("bash");
        cmd.arg(&script)
            .env("LEAP_COORDINATOR", "tcp/127.0.0.1:7447")
            .env("LEAP_WORKER_BIN", bin)
            .env("SLURM_ARRAY_JOB_ID", "12")
            .env("SLURM_ARRAY_TASK_ID", "3")
            .env_remove("SLURM_CPUS_PER_TASK")
            .current_dir(repo());
        if let Some(cpus) = cpus {
            cmd.env("SLURM_CPUS_PER_TASK", cpus);
        }
        cmd.output().expect("bash runs")
    };
    for bad in ["worker", "/nonexistent/worker"] {
        let out = run(bad, None);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let why = String::from_utf8_lossy(&out.stderr);
        assert!(why.contains("set LEAP_WORKER_BIN"), "{bad}: {why}");
    }
    let out = run("/bin/echo", Some("3"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8_lossy(&out.stdout);
    assert!(
        line.contains("--connect tcp/127.0.0.1:7447 --slots 3 --name slurm-12-3"),
        "{line}"
    );
    let out = run("/bin/echo", None);
    let nproc =
        String::from_utf8(Command::new("nproc").output().expect("nproc").stdout).expect("utf-8");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("--slots {}", nproc.trim())),
        "without SLURM_CPUS_PER_TASK the CPUs it may use"
    );
}

/// `serve --workers 0` on loopback advised `--listen tcp/0.0.0.0:7447`,
/// which is then refused (clear text beyond loopback needs --insecure). The
/// advice now is one that starts.
#[test]
fn workers_0_on_loopback_advises_a_listener_that_is_accepted() {
    let dir = tempdir();
    let state = dir.path().join("state");
    let data = dir.path().join("data");
    let serve = coordinator(&[
        "serve",
        "--workers",
        "0",
        "--state",
        path(&state),
        "--data",
        path(&data),
    ]);
    let submit = coordinator(&[
        "submit",
        "jobs/river.toml",
        "--workers",
        "0",
        "--out",
        path(&data),
    ]);
    for out in [serve, submit] {
        let why = refused(&out);
        assert!(
            why.contains("--listen tls/0.0.0.0:7447 with --tls FOLDER")
                && why.contains("--insecure")
                && !why.contains("tcp/0.0.0.0"),
            "{why}"
        );
    }
}

/// The scene check before any build: an overlapping set refuses `plan`,
/// `submit` (which writes nothing) and `worker run-one` alike, at the slots'
/// line; `scene.check = "warn"` plans it with the same words as a warning.
#[test]
fn a_scene_whose_neighbours_overlap_is_refused_before_any_build() {
    let dir = tempdir();
    let river = repo().join("jobs/river.toml");
    let river = path(&river);
    let tight = "scene.positions.boat.slots=[[0.01, 0.0, 0.01], [-0.01, 0.0, 0.01]]";
    let expect = |why: &str| {
        assert!(why.contains("of `boat` overlap by"), "{why}");
        assert!(why.contains("the slots are 0.020 m apart"), "{why}");
    };
    // A refusal names where the slots were given: here the --set flag.
    let at_the_flag = |why: String| {
        assert!(why.contains("--set scene.positions.boat.slots="), "{why}");
        why
    };
    expect(&at_the_flag(refused(&coordinator(&[
        "plan", river, "--set", tight,
    ]))));
    let out = dir.path().join("tight");
    expect(&at_the_flag(refused(&submit(
        river,
        &out,
        &["--set", tight],
    ))));
    assert!(!out.exists(), "a refused scene writes nothing");
    expect(&refused(&worker(&[
        "run-one",
        river,
        "--transition",
        "0",
        "--set",
        tight,
    ])));

    let warned = coordinator(&[
        "plan",
        river,
        "--set",
        tight,
        "--set",
        "scene.check=\"warn\"",
    ]);
    assert!(
        warned.status.success(),
        "{}",
        String::from_utf8_lossy(&warned.stderr)
    );
    expect(&String::from_utf8_lossy(&warned.stderr));
}

/// What needs physics: a ball placed at a land's edge rolls off. `plan` and
/// `submit` settle a scene of every state that puts an entity somewhere new
/// (in the worker program, `worker settle`), `worker run-one` the scene it is
/// about to run: each is refused, naming the entity, the position and how far
/// it went, before anything is written; warned of with `scene.check = "warn"`.
#[test]
fn a_scene_that_does_not_come_to_rest_is_refused_before_any_build() {
    let dir = tempdir();
    let jobs = copy_of_the_tasks(dir.path());
    std::fs::write(dir.path().join("assets/river/ball.urdf"), BALL_URDF).expect("a ball");
    let river = jobs.join("river.toml");
    let ball = ROLLING_BALL;
    let expect = |why: &str| {
        assert!(why.contains("`human` placed on `red_land`"), "{why}");
        assert!(
            why.contains("does not come to rest where it is placed"),
            "{why}"
        );
        assert!(
            why.contains("more than half the success tolerance (0.030 m)"),
            "{why}"
        );
        // At the entity's line of the job file.
        assert!(why.contains("river.toml:"), "{why}");
    };
    let run_one = |extra: &[&str]| {
        let mut args = vec!["run-one", path(&river), "--transition", "0"];
        args.extend_from_slice(&ball);
        args.extend_from_slice(extra);
        worker(&args)
    };
    expect(&refused(&run_one(&[])));
    let mut plan = vec!["plan", path(&river)];
    plan.extend_from_slice(&ball);
    expect(&refused(&coordinator(&plan)));
    let out = dir.path().join("rolling");
    expect(&refused(&submit(path(&river), &out, &ball)));
    assert!(!out.exists(), "a refused scene writes nothing");
    // The worker's own command for it, which plan and submit run.
    let mut settle = vec!["settle", path(&river)];
    settle.extend_from_slice(&ball);
    expect(&refused(&worker(&settle)));
    let shipped = worker(&["settle", "jobs/river.toml"]);
    assert!(shipped.status.success(), "{shipped:?}");
    assert!(
        String::from_utf8_lossy(&shipped.stdout)
            .contains("every entity comes to rest where it is placed"),
        "{shipped:?}"
    );

    let warned = run_one(&["--set", "scene.check=\"warn\""]);
    let stderr = String::from_utf8_lossy(&warned.stderr);
    assert!(
        stderr.contains("warning: `human` placed on `red_land`"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    plan.extend_from_slice(&["--set", "scene.check=\"warn\""]);
    let warned = coordinator(&plan);
    let stderr = String::from_utf8_lossy(&warned.stderr);
    assert!(warned.status.success(), "{stderr}");
    assert!(stderr.contains("`human` placed on `red_land`"), "{stderr}");
}
