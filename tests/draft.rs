//! `coordinator draft` against a scripted OpenAI-compatible server (the model's
//! stand-in; the client, the loop and every checker are the real ones): each
//! check's findings reach the next request, only a passing draft is written,
//! the key never reaches the transcript, and every way a server or a model
//! can fail ends in a clear outcome.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use crate::support::chat_server::{ChatServer, Reply};
use crate::support::{refused, repo};

const KEY: &str = "sk-scripted-secret-0123456789";

fn hanoi() -> String {
    let assets = repo().join("assets");
    std::fs::read_to_string(repo().join("jobs/hanoi.toml"))
        .expect("hanoi")
        .replace(
            "[scene]\n",
            &format!("[scene]\nassets = \"{}\"\n", assets.display()),
        )
}

fn block(text: &str) -> String {
    format!("Here is the job file.\n\n```toml\n{text}```\n")
}

/// `coordinator draft` into DIR/jobs/hanoi4.toml against `server`.
fn draft(server: &ChatServer, dir: &Path, extra: &[&str]) -> (Output, PathBuf) {
    let out = dir.join("jobs/hanoi4.toml");
    let output = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["draft", "Towers of Hanoi with three rings on three stands"])
        .args(["--out", out.to_str().expect("utf-8")])
        .args(["--endpoint", &server.url, "--model", "scripted"])
        .args(["--assets", repo().join("assets").to_str().expect("utf-8")])
        .args(["--sample", "2", "--seeds", "1"])
        .args(extra)
        .env("LEAP_DRAFT_API_KEY", KEY)
        .env("LEAP_WORKER", env!("CARGO_BIN_EXE_worker"))
        .current_dir(repo())
        .output()
        .expect("coordinator runs");
    (output, out)
}

#[test]
fn every_checks_findings_reach_the_next_request_until_a_draft_passes() {
    let good = hanoi();
    let broken = good.replacen("name = \"hanoi\"", "name = \"hanoi\"\nrings = 3", 1);
    let unplannable = good.replace(
        "requires = \"is_empty(to) || radius(top(to)) > radius(entity)\"",
        "requires = \"false\"",
    );
    // The blue stand's slot off its rod, beyond the table: no ring lands there.
    let demo_fails = good.replacen(
        "on = \"blue_stand\"\nslots = [[0.0, 0.0, 0.01]]",
        "on = \"blue_stand\"\nslots = [[0.0, 0.9, 0.01]]",
        1,
    );
    assert_ne!(demo_fails, good);
    let server = ChatServer::start(vec![
        Reply::Says("I would model each ring as an entity and each stand as a stack.".into()),
        Reply::Says(block(&broken)),
        Reply::Says(block(&unplannable)),
        Reply::Says(block(&demo_fails)),
        Reply::Says(block(&good)),
    ]);
    let dir = tempfile::tempdir().expect("temp dir");
    let (output, out) = draft(&server, dir.path(), &["--json"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).expect("JSON");
    let stages: Vec<&str> = report["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .map(|c| c["stage"].as_str().unwrap_or_default())
        .collect();
    assert_eq!(
        stages,
        ["answer", "load", "plan", "expert", "expert"],
        "{report}"
    );
    assert_eq!(report["passed"], true);
    assert_eq!(report["counts"]["transitions"], 78);
    assert_eq!(report["demos"], serde_json::json!([2, 2]));

    // What each round's request carried: the findings of the one before.
    let seen = server.seen();
    assert_eq!(seen.len(), 5);
    let system = seen[0].body["messages"][0]["content"]
        .as_str()
        .unwrap_or_default();
    for expected in [
        "hanoi/ring_gray.urdf",
        "\"title\": \"leap job file\"",
        "# Example: jobs/river.toml",
    ] {
        assert!(system.contains(expected), "the prompt lacks {expected}");
    }
    let shown = out.display().to_string();
    let feedback: Vec<String> = seen.iter().map(|s| s.last_message()).collect();
    assert!(feedback[1].contains("holds no job file"), "{}", feedback[1]);
    assert!(
        feedback[2].contains("check 1 of 3 (the loader) failed")
            && feedback[2].contains(&format!("{shown}:"))
            && feedback[2].contains("rings"),
        "{}",
        feedback[2]
    );
    assert!(
        feedback[3].contains("check 2 of 3 (the planner) failed")
            && feedback[3].contains("cannot be reached from the initial state"),
        "{}",
        feedback[3]
    );
    assert!(
        feedback[4].contains("check 3 of 3 (the expert in the simulator) failed")
            && feedback[4].contains("transition"),
        "{}",
        feedback[4]
    );
    for s in &seen {
        assert_eq!(
            s.authorization.as_deref(),
            Some(format!("Bearer {KEY}").as_str())
        );
        assert_eq!(s.body["model"], "scripted");
    }

    // The file: the passing draft under a header, and it plans as written.
    let text = std::fs::read_to_string(&out).expect("written");
    assert!(
        text.starts_with("# Drafted by `coordinator draft`"),
        "{text}"
    );
    assert!(
        text.contains("with the model `scripted` in 5 round(s)"),
        "{text}"
    );
    assert!(text.ends_with(&good), "the draft as the model wrote it");
    let plan = crate::support::coordinator(&["plan", &shown, "--json"]);
    assert_eq!(crate::support::summary(&plan)["transitions"], 78);
    let transcript = std::fs::read_to_string(dir.path().join("jobs/hanoi4.transcript.jsonl"))
        .expect("transcript");
    assert!(!transcript.contains(KEY), "the key is redacted");
    assert_eq!(
        transcript.matches("You write job files for leap").count(),
        1,
        "the system prompt, sent with every request, is kept once"
    );
    // Kept for docs/draft-transcript.md (an example made with this scripted server).
    let _ = std::fs::write(
        Path::new(env!("CARGO_TARGET_TMPDIR")).join("draft-example.transcript.jsonl"),
        &transcript,
    );
    let events: Vec<serde_json::Value> = transcript
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert_eq!(
        events.iter().filter(|e| e["event"] == "exchange").count(),
        5
    );
    assert_eq!(
        events.last().map(|e| e["passed"].clone()),
        Some(true.into())
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path().join("jobs"))
        .expect("jobs")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "no scratch file stays: {leftovers:?}");
}

#[test]
fn a_model_that_only_answers_prose_ends_after_its_rounds_with_nothing_written() {
    let server = ChatServer::start(vec![Reply::Says("Let me think about the rings.".into())]);
    let dir = tempfile::tempdir().expect("temp dir");
    let (output, out) = draft(&server, dir.path(), &["--rounds", "3", "--keep-failed"]);
    let stderr = refused(&output);
    assert!(
        stderr.contains("no draft passed the checks in 3 rounds")
            && stderr.contains("no answer held a job file"),
        "{stderr}"
    );
    assert_eq!(server.seen().len(), 3);
    assert!(!out.exists(), "nothing is written");
    assert!(
        !dir.path().join("jobs/hanoi4.failed.toml").exists(),
        "no draft to keep"
    );
}

#[test]
fn a_draft_that_never_passes_is_kept_only_when_asked() {
    let unplannable = hanoi().replace(
        "requires = \"is_empty(to) || radius(top(to)) > radius(entity)\"",
        "requires = \"false\"",
    );
    let server = ChatServer::start(vec![Reply::Says(block(&unplannable))]);
    let dir = tempfile::tempdir().expect("temp dir");
    let (output, out) = draft(&server, dir.path(), &["--rounds", "2", "--keep-failed"]);
    let stderr = refused(&output);
    assert!(stderr.contains("the last draft is in"), "{stderr}");
    assert!(!out.exists());
    let kept = std::fs::read_to_string(dir.path().join("jobs/hanoi4.failed.toml")).expect("kept");
    assert!(
        kept.starts_with("# A draft of `coordinator draft` that did not pass"),
        "{kept}"
    );
    assert!(
        kept.contains("#   check 2 of 3 (the planner) failed"),
        "{kept}"
    );
}

#[test]
fn rate_limits_and_server_errors_are_retried_and_a_cut_answer_goes_back() {
    let good = hanoi();
    let cut = good[..good.len() / 2].to_string();
    let server = ChatServer::start(vec![
        Reply::Status(429),
        Reply::Status(503),
        Reply::Garbage("<html>bad gateway</html>".into()),
        Reply::CutOff(format!("```toml\n{cut}")),
        Reply::Says(block(&good)),
    ]);
    let dir = tempfile::tempdir().expect("temp dir");
    let (output, out) = draft(&server, dir.path(), &["--json"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).expect("JSON");
    assert_eq!(
        report["rounds"], 2,
        "three failed tries are one round: {report}"
    );
    let seen = server.seen();
    assert_eq!(seen.len(), 5);
    assert!(
        seen[4].last_message().contains("was cut off"),
        "{}",
        seen[4].last_message()
    );
    assert!(out.exists());
}

#[test]
fn a_server_that_refuses_or_never_answers_is_a_clear_error_not_a_hang() {
    let dir = tempfile::tempdir().expect("temp dir");
    let server = ChatServer::start(vec![Reply::Status(401)]);
    let (output, out) = draft(&server, dir.path(), &[]);
    let stderr = refused(&output);
    assert!(stderr.contains("answered 401"), "{stderr}");
    assert_eq!(server.seen().len(), 1, "a refusal is not retried");
    assert!(!out.exists());

    // It would answer after 30 s: the client gives up after 1 s, twice.
    let server = ChatServer::start(vec![Reply::Stall(Duration::from_secs(30))]);
    let (output, _) = draft(&server, dir.path(), &["--timeout", "1", "--retries", "1"]);
    let stderr = refused(&output);
    assert!(
        stderr.contains("no answer after 2 tries") && stderr.contains("timed out"),
        "{stderr}"
    );
}

#[test]
fn draft_refuses_to_overwrite_a_job_file() {
    let server = ChatServer::start(vec![Reply::Says("unused".into())]);
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::create_dir_all(dir.path().join("jobs")).expect("mkdir");
    std::fs::write(dir.path().join("jobs/hanoi4.toml"), "# mine\n").expect("write");
    let (output, out) = draft(&server, dir.path(), &[]);
    let stderr = refused(&output);
    assert!(
        stderr.contains("exists; draft into another file"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(out).expect("kept"), "# mine\n");
    assert!(server.seen().is_empty(), "nothing was asked");
}
