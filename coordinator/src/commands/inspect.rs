//! `coordinator inspect`: what a dataset holds, read from its manifest, and a
//! contact sheet of sample observations with their goals.

use std::collections::BTreeMap;

use anyhow::{Context, bail};
use leap_dataset::manifest::Manifest;
use serde_json::json;

use crate::cli::InspectArgs;

/// Prints the summary and writes the contact sheet if asked.
pub fn run(args: &InspectArgs) -> anyhow::Result<()> {
    let Some(m) = Manifest::read(&args.dir)? else {
        bail!(
            "{} has no manifest.json: it is not a finished leap dataset (run coordinator submit)",
            args.dir.display()
        );
    };
    // Cheap enough for every call: each listed file is there at its size.
    let problems = leap_dataset::verify::verify(&args.dir, &m, leap_dataset::verify::Depth::Sizes);
    if !problems.is_empty() {
        let list: Vec<String> = problems.iter().take(5).map(|p| p.to_string()).collect();
        bail!(
            "{} does not match its manifest: {}{}; run `coordinator verify {}` for every check",
            args.dir.display(),
            list.join("; "),
            if problems.len() > 5 { "; ..." } else { "" },
            args.dir.display()
        );
    }
    let c = &m.counts;
    let per_demo = if c.demos > 0 {
        c.bytes as f64 / c.demos as f64
    } else {
        0.0
    };
    let mut failures_by_op: BTreeMap<&str, u64> = BTreeMap::new();
    for f in &m.failures {
        *failures_by_op.entry(f.operation.as_str()).or_default() += 1;
    }
    let model = trained_model(&args.dir)?;
    // Written before anything is printed: a reader that stops early
    // (`| head`) must not cost the file asked for.
    if let Some(path) = &args.contact_sheet {
        let sheet = crate::sheet::contact_sheet(&args.dir, &m)?;
        leap_dataset::atomic::write(path, &sheet)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.json {
        leap_common::say!(
            "{}",
            json!({
                "task": m.task, "mode": m.mode, "demos": c.demos, "failed": c.failed, "shards": c.shards,
                "bytes": c.bytes, "bytes_per_demo": per_demo, "demos_per_operation": m.demos_per_operation,
                "failures_per_operation": failures_by_op, "model": model,
            })
        )?;
    } else {
        leap_common::say!(
            "{} ({}): {} demos, {} failed, {} shards, {:.2} MB ({:.1} kB per demo)",
            m.task,
            m.mode,
            c.demos,
            c.failed,
            c.shards,
            c.bytes as f64 / 1e6,
            per_demo / 1e3
        )?;
        leap_common::say!(
            "{} states, {} operations, {} transitions, {} seeds",
            c.states,
            c.operations,
            c.transitions,
            c.seeds
        )?;
        leap_common::say!("demos per operation:")?;
        for (op, n) in &m.demos_per_operation {
            let failed = failures_by_op.get(op.as_str()).copied().unwrap_or(0);
            leap_common::say!("  {op:<40} {n:>6}  ({failed} failed)")?;
        }
        for f in m.failures.iter().take(10) {
            leap_common::say!(
                "failed: episode {} ({}, seed {}): {}",
                f.episode_index,
                f.operation,
                f.seed,
                f.reason
            )?;
        }
        if let Some(model) = &model {
            say_model(model)?;
        }
    }
    if let Some(path) = args.contact_sheet.as_ref().filter(|_| !args.json) {
        leap_common::say!("wrote contact sheet {}", path.display())?;
    }
    Ok(())
}

/// The model the build's training step left (`[train]`): its evaluation and
/// training history, if there is one.
fn trained_model(dir: &std::path::Path) -> anyhow::Result<Option<serde_json::Value>> {
    let read = |rel: &str| -> anyhow::Result<Option<serde_json::Value>> {
        let path = dir.join(rel);
        match std::fs::read(&path) {
            Ok(bytes) => Ok(Some(serde_json::from_slice(&bytes).with_context(|| {
                format!(
                    "{} is damaged; run the build's submit again to redo its training step",
                    path.display()
                )
            })?)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e).with_context(|| format!("cannot read {}", path.display())),
        }
    };
    let Some(eval) = read(leap_common::jobs::EVAL_JSON)? else {
        return Ok(None);
    };
    let state = read(leap_common::jobs::MODEL_STATE)?;
    Ok(Some(json!({
        "weights": leap_common::jobs::MODEL_WEIGHTS,
        "plot": leap_common::jobs::EVAL_PLOT,
        "steps": state.as_ref().and_then(|s| s.get("step")).cloned(),
        "history": state.as_ref().and_then(|s| s.get("history")).cloned(),
        "eval": eval,
    })))
}

fn say_model(model: &serde_json::Value) -> std::io::Result<()> {
    let eval = &model["eval"];
    let mean = eval["mean_success"]
        .as_f64()
        .map_or("-".into(), |m| format!("{m:.3}"));
    leap_common::say!(
        "model ({} steps): mean success {mean}, {} episodes per operation ({}, {})",
        model["steps"],
        eval["episodes_per_operation"],
        model["weights"].as_str().unwrap_or_default(),
        model["plot"].as_str().unwrap_or_default()
    )?;
    if let Some(ops) = eval["per_operation"].as_object() {
        for (op, r) in ops {
            leap_common::say!("  {op:<40} {}/{}", r["successes"], r["episodes"])?;
        }
    }
    if let Some(r) = eval.get("rollouts").filter(|r| !r.is_null()) {
        leap_common::say!("  whole puzzles solved: {}/{}", r["solved"], r["puzzles"])?;
    }
    Ok(())
}
