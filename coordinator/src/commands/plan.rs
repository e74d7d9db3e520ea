//! `coordinator plan`: job file -> SMSL JSON, with a summary.

use std::time::Instant;

use anyhow::Context;
use leap_common::job::JobFile;
use leap_common::smsl::{self, Smsl};
use serde_json::json;

use crate::cli::PlanArgs;

/// Loads, compiles and plans the job; writes `--out` only when everything succeeded.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    if let Some(out) = &args.out {
        refuse_overwriting_the_job(out, &args.job.job)?;
    }
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    let task = job.compile()?;
    let machine =
        smsl::plan(&task).with_context(|| format!("planning {}", args.job.job.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    if let Some(out) = &args.out {
        let bytes = serde_json::to_vec(&machine).context("serializing the SMSL")?;
        leap_dataset::atomic::write(out, &bytes)
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    report_unreachable(&machine);
    if args.json {
        crate::say!("{}", summary(&machine, seconds, args))?;
    } else {
        print_text(&machine, seconds, args)?;
    }
    Ok(())
}

/// `--out` names where the SMSL JSON goes; never over the job file it was read from.
fn refuse_overwriting_the_job(out: &std::path::Path, job: &std::path::Path) -> anyhow::Result<()> {
    use std::os::unix::fs::MetadataExt;
    if let (Ok(a), Ok(b)) = (std::fs::metadata(out), std::fs::metadata(job))
        && (a.dev(), a.ino()) == (b.dev(), b.ino())
    {
        anyhow::bail!(
            "--out {} is the job file itself; writing the SMSL JSON there would destroy it: pass another file, e.g. --out smsl.json",
            out.display()
        );
    }
    if out.is_dir() {
        anyhow::bail!(
            "--out {} is a folder; pass a file name, e.g. --out {}/smsl.json",
            out.display(),
            out.display()
        );
    }
    Ok(())
}

fn summary(m: &Smsl, seconds: f64, args: &PlanArgs) -> serde_json::Value {
    json!({
        "task": m.task,
        "states": m.states.len(),
        "operations": m.operations.len(),
        "transitions": m.transitions.len(),
        "initial_state": m.initial_state,
        "coverage_method": m.coverage.method,
        "paths": m.coverage.paths.len(),
        "path_steps": m.path_steps(),
        "covered_states": m.coverage.covered_states,
        "unreachable_states": m.coverage.unreachable_states.len(),
        "seconds": seconds,
        "out": args.out,
    })
}

fn print_text(m: &Smsl, seconds: f64, args: &PlanArgs) -> std::io::Result<()> {
    crate::say!(
        "{}: {} states, {} operations, {} transitions ({seconds:.3} s)",
        m.task,
        m.states.len(),
        m.operations.len(),
        m.transitions.len()
    )?;
    let how = match m.coverage.method {
        leap_common::coverage::CoverageMethod::SinglePath => "one path".to_string(),
        leap_common::coverage::CoverageMethod::CoveringWalk => match m.coverage.paths.len() {
            1 => "a covering walk".to_string(),
            n => format!("a covering walk in {n} paths"),
        },
    };
    crate::say!(
        "coverage: {how}, {} steps, covers {} states; {} unreachable",
        m.path_steps(),
        m.coverage.covered_states,
        m.coverage.unreachable_states.len()
    )?;
    if let Some(out) = &args.out {
        crate::say!("wrote {}", out.display())?;
    }
    Ok(())
}

/// Unreachable states are legal but usually a modelling surprise: name a few.
fn report_unreachable(m: &Smsl) {
    let unreachable = &m.coverage.unreachable_states;
    if unreachable.is_empty() {
        return;
    }
    let names: Vec<&str> = unreachable
        .iter()
        .take(5)
        .map(|s| m.states[s.0 as usize].name.as_str())
        .collect();
    let more = if unreachable.len() > names.len() {
        format!(" and {} more", unreachable.len() - names.len())
    } else {
        String::new()
    };
    tracing::warn!(
        "{} of {} states are unreachable from the initial state: {}{more}",
        unreachable.len(),
        m.states.len(),
        names.join("; ")
    );
}
