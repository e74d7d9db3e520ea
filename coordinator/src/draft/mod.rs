//! `coordinator draft`: a job file from words, the paper's LLM front end with
//! leap as the checker. A language model behind any OpenAI-compatible API
//! (`chat`) is prompted with the schema, the reference, example job files and
//! the assets (`prompt`); each draft goes through the loader, the planner and
//! the scripted expert (`checks`), and what they find goes back to the model,
//! until a draft passes or the rounds run out. Only a draft that passed is
//! written (atomically); every request and answer goes to a transcript.

pub mod chat;
pub mod checks;
pub mod prompt;
pub mod transcript;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, bail};
use serde::Serialize;
use serde_json::json;

use crate::cli::DraftArgs;
use crate::pipeline::check::PlanLimits;
use chat::{Chat, Message};
use checks::{Checker, Verdict};
use transcript::Transcript;

/// One round, as `--json` and the transcript report it.
#[derive(Debug, Serialize)]
struct Round {
    round: u32,
    /// `answer` (no job file in it), or the stage its draft reached.
    stage: &'static str,
    passed: bool,
    feedback: String,
    counts: Option<checks::Counts>,
    demos: Option<(usize, usize)>,
}

/// Drafts, checks and writes the job file.
pub fn run(args: &DraftArgs) -> anyhow::Result<()> {
    let out = &args.out;
    if out.is_dir() {
        bail!(
            "--out {} is a folder; name the job file, e.g. --out {}/task.toml",
            out.display(),
            out.display()
        );
    }
    if out.exists() {
        bail!(
            "--out {} exists; draft into another file (or remove it first)",
            out.display()
        );
    }
    let out_dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "task".into());
    let assets = args.assets.clone().unwrap_or(out_dir.join("../assets"));
    if !assets.is_dir() {
        bail!(
            "no assets folder at {}: pass the folder the job may name with --assets DIR",
            assets.display()
        );
    }
    let key = std::env::var(&args.api_key_env)
        .ok()
        .filter(|k| !k.is_empty());
    let transcript_path = args
        .transcript
        .clone()
        .unwrap_or_else(|| out_dir.join(format!("{stem}.transcript.jsonl")));

    let chat = Chat::new(
        &args.endpoint,
        &args.model,
        key.clone(),
        Duration::from_secs(args.timeout),
        args.retries,
    );
    let assets_setting = prompt::relative(&assets, &out_dir).display().to_string();
    let checker = Checker {
        worker: crate::pipeline::local_workers::worker_program()?,
        scratch: out_dir.join(format!(".{stem}.draft-{}.toml", std::process::id())),
        shown_as: out.display().to_string(),
        sample: args.sample as usize,
        seeds: u64::from(args.seeds),
        run_timeout: Duration::from_secs(300),
        assets: assets
            .canonicalize()
            .with_context(|| format!("cannot resolve {}", assets.display()))?,
        assets_setting: assets_setting.clone(),
        limits: PlanLimits::default(),
    };
    let catalogue = prompt::catalogue(&assets)?;
    let examples = prompt::examples(&args.examples)?;
    let system = prompt::system(
        &leap_common::schema::job_schema_text(),
        &examples,
        &catalogue,
        &assets_setting,
    );
    let mut messages = vec![
        Message::new("system", system),
        Message::new("user", prompt::task(&args.description)),
    ];
    let mut transcript = Transcript::create(&transcript_path, key)?;
    transcript.write(
        "start",
        0,
        json!({
            "url": chat.url(),
            "model": args.model,
            "description": args.description,
            "key_from": args.api_key_env,
            "assets": assets_setting,
            "examples": examples.iter().map(|(n, _)| n).collect::<Vec<_>>(),
        }),
    )?;

    // Each request repeats the whole conversation: the transcript holds
    // every message once, in the first exchange that sent it.
    let mut messages_logged = 0;
    let mut rounds: Vec<Round> = Vec::new();
    let mut last_draft: Option<String> = None;
    for round in 1..=args.rounds {
        leap_common::note!(
            "draft: round {round} of {}: asking {} at {}",
            args.rounds,
            args.model,
            chat.url()
        );
        let mut log_error = None;
        let answer = chat.complete(&messages, &mut |exchange| {
            let written = transcript.write(
                "exchange",
                round,
                transcript::exchange(exchange, &mut messages_logged),
            );
            if let Err(e) = written {
                log_error.get_or_insert(e);
            }
        });
        if let Some(e) = log_error {
            return Err(e.context(format!("cannot write {}", transcript_path.display())));
        }
        let answer = match answer {
            Ok(a) => a,
            Err(e) => {
                transcript.write(
                    "end",
                    round,
                    json!({"passed": false, "error": e.to_string()}),
                )?;
                bail!(
                    "{e}; no job file was written (the transcript: {})",
                    transcript_path.display()
                );
            }
        };
        messages.push(Message::new("assistant", answer.content.clone()));
        let cut_off = answer.finish_reason.as_deref() == Some("length");
        let verdict = match prompt::job_in(&answer.content) {
            None => None,
            Some(text) => {
                let v = checker.check(&text)?;
                last_draft = Some(text);
                Some(v)
            }
        };
        let feedback = match &verdict {
            None if cut_off => "your answer was cut off (the length limit) before it held a job \
                                file: answer with the job file alone, in one ```toml block, with \
                                fewer comments"
                .to_string(),
            None => "your answer holds no job file: answer with the whole job file in one \
                     ```toml block and nothing else"
                .to_string(),
            Some(v) if cut_off && !v.passed => format!(
                "your answer was cut off (the length limit), so the file ends early; {}",
                v.feedback
            ),
            Some(v) => v.feedback.clone(),
        };
        let report = Round {
            round,
            stage: verdict.as_ref().map_or("answer", |v| v.stage.name()),
            passed: verdict.as_ref().is_some_and(|v| v.passed),
            feedback: feedback.clone(),
            counts: verdict.as_ref().and_then(|v| v.counts.clone()),
            demos: verdict.as_ref().and_then(|v| v.demos),
        };
        transcript.write("check", round, serde_json::to_value(&report)?)?;
        leap_common::note!(
            "draft: round {round}: {}",
            feedback.lines().next().unwrap_or_default()
        );
        rounds.push(report);
        if let (Some(v), Some(text)) = (&verdict, &last_draft)
            && v.passed
        {
            let header = header(args, round, v);
            leap_dataset::atomic::write(out, format!("{header}\n{text}").as_bytes())
                .with_context(|| format!("cannot write {}", out.display()))?;
            transcript.write("end", round, json!({"passed": true, "out": out}))?;
            return finish(args, true, &rounds, None, &transcript_path);
        }
        messages.push(Message::new(
            "user",
            format!("{feedback}\n\nAnswer with the whole corrected job file in one ```toml block."),
        ));
    }
    let last = rounds
        .last()
        .map(|r| r.feedback.clone())
        .unwrap_or_default();
    let kept = match (&last_draft, args.keep_failed) {
        (Some(text), true) => {
            let path = out_dir.join(format!("{stem}.failed.toml"));
            let why: String = last.lines().map(|l| format!("#   {l}\n")).collect();
            let header = format!(
                "# A draft of `coordinator draft` that did not pass after {} rounds (model {}).\n\
                 # What the checks found last:\n{why}",
                args.rounds, args.model
            );
            leap_dataset::atomic::write(&path, format!("{header}\n{text}").as_bytes())
                .with_context(|| format!("cannot write {}", path.display()))?;
            Some(path)
        }
        _ => None,
    };
    transcript.write("end", args.rounds, json!({"passed": false, "kept": kept}))?;
    finish(args, false, &rounds, kept.as_deref(), &transcript_path)?;
    let kept = match (&kept, &last_draft) {
        (Some(p), _) => format!("; the last draft is in {}", p.display()),
        (None, Some(_)) => "; --keep-failed writes the last draft for you to finish".into(),
        (None, None) => "; no answer held a job file".into(),
    };
    bail!(
        "no draft passed the checks in {} rounds, so {} was not written{kept}. The last check: {}",
        args.rounds,
        out.display(),
        last.lines().next().unwrap_or_default()
    )
}

/// The comment a written job file starts with: who drafted it and what it passed.
fn header(args: &DraftArgs, round: u32, v: &Verdict) -> String {
    let task: String = args
        .description
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .chars()
        .take(200)
        .collect();
    let passed = v.feedback.trim_start_matches("every check passed: ");
    let passed: String = passed.lines().next().unwrap_or_default().to_string();
    format!(
        "# Drafted by `coordinator draft` (leap {}) on {} with the model `{}` in {round} round(s).\n\
         # Task: {task}\n\
         # Checks passed (loader, planner, expert): {passed}\n\
         # Review it before building: the checks show it loads, plans and runs, not that it is the task meant.\n",
        env!("CARGO_PKG_VERSION"),
        chrono::Utc::now().format("%Y-%m-%d"),
        args.model,
    )
}

/// Prints the outcome (`--json`: one object).
fn finish(
    args: &DraftArgs,
    passed: bool,
    rounds: &[Round],
    kept: Option<&Path>,
    transcript: &Path,
) -> anyhow::Result<()> {
    if args.json {
        let last = rounds.last();
        leap_common::say!(
            "{}",
            json!({
                "passed": passed,
                "out": passed.then_some(&args.out),
                "kept": kept,
                "rounds": rounds.len(),
                "model": args.model,
                "transcript": transcript,
                "counts": last.and_then(|r| r.counts.clone()),
                "demos": last.and_then(|r| r.demos),
                "checks": rounds,
            })
        )?;
    } else if passed {
        leap_common::say!(
            "wrote {} after {} round(s): {}\ntranscript: {}",
            args.out.display(),
            rounds.len(),
            rounds
                .last()
                .map(|r| r.feedback.as_str())
                .unwrap_or_default(),
            transcript.display()
        )?;
    }
    Ok(())
}
