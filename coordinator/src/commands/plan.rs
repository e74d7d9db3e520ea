//! `coordinator plan`: job file -> SMSL JSON, with a summary.

use std::time::Instant;

use anyhow::Context;
use leap_common::job_file::JobFile;
use leap_common::smsl::{self, Smsl};
use serde_json::json;

use crate::cli::PlanArgs;
use crate::graph;
use crate::hub::transitions::TransitionStatus;
use crate::pipeline::check;

/// Loads, compiles and plans the job; writes `--out` and `--svg` only when
/// everything succeeded.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    if let Some(out) = &args.out {
        refuse_overwriting_the_job(&OUT, out, &args.job.job)?;
    }
    if let Some(svg) = &args.svg {
        refuse_overwriting_the_job(&SVG, svg, &args.job.job)?;
        if let Some(out) = &args.out {
            refuse_one_file_for_both(out, svg)?;
        }
    }
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    let task = job.compile()?;
    let machine =
        smsl::plan(&task).with_context(|| format!("planning {}", args.job.job.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    check_scene(&job, &task, &machine)?;
    if let Some(out) = &args.out {
        let bytes = serde_json::to_vec(&machine).context("serializing the SMSL")?;
        leap_dataset::atomic::write(out, &bytes)
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    if let Some(svg) = &args.svg {
        // Nothing is recorded at plan time: every transition is still pending.
        let picture = graph::svg(&machine, &|_| TransitionStatus::Pending);
        leap_dataset::atomic::write(svg, picture.as_bytes())
            .with_context(|| format!("cannot write {}", svg.display()))?;
    }
    report_unreachable(&machine);
    if args.json {
        leap_common::say!("{}", summary(&machine, seconds, args))?;
    } else {
        print_text(&machine, seconds, args)?;
    }
    Ok(())
}

/// The scene checked as a build checks it ([`check::scene`]), where the
/// job has one: what would refuse a build refuses the plan, what would only
/// be warned of is warned of.
fn check_scene(
    job: &JobFile,
    task: &leap_common::task::Task,
    machine: &Smsl,
) -> anyhow::Result<()> {
    if job.spec.scene.is_none() {
        return Ok(());
    }
    let source = leap_scene::assets::AssetSource::of_job(job);
    for warning in check::scene(job, task, machine, &source)? {
        leap_common::note!("warning: {warning}");
    }
    Ok(())
}

/// A flag of `plan` that names an output file, for its messages.
struct Output {
    flag: &'static str,
    what: &'static str,
    example: &'static str,
}

const OUT: Output = Output {
    flag: "--out",
    what: "the SMSL JSON",
    example: "smsl.json",
};

const SVG: Output = Output {
    flag: "--svg",
    what: "the SVG drawing",
    example: "smsl.svg",
};

/// An output flag names where a file goes; never over the job file it was read
/// from, and never a folder.
fn refuse_overwriting_the_job(
    output: &Output,
    out: &std::path::Path,
    job: &std::path::Path,
) -> anyhow::Result<()> {
    let Output {
        flag,
        what,
        example,
    } = output;
    if same_file(out, job) {
        anyhow::bail!(
            "{flag} {} is the job file itself; writing {what} there would destroy it: pass another file, e.g. {flag} {example}",
            out.display()
        );
    }
    if out.is_dir() {
        anyhow::bail!(
            "{flag} {} is a folder; pass a file name, e.g. {flag} {}/{example}",
            out.display(),
            out.display()
        );
    }
    Ok(())
}

/// `--out` and `--svg` on one file would leave only the one written last.
fn refuse_one_file_for_both(out: &std::path::Path, svg: &std::path::Path) -> anyhow::Result<()> {
    if out == svg || same_file(out, svg) {
        anyhow::bail!(
            "--out and --svg both name {}; the SVG would replace the SMSL JSON: pass two files, e.g. --out smsl.json --svg smsl.svg",
            svg.display()
        );
    }
    Ok(())
}

/// Whether both paths exist and are one file (hard links and symlinks included).
fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    matches!(
        (std::fs::metadata(a), std::fs::metadata(b)),
        (Ok(a), Ok(b)) if (a.dev(), a.ino()) == (b.dev(), b.ino())
    )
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
        "goal_state": m.goal_state,
        "solution_steps": m.goal_state.map(|_| m.whole_puzzle().len()),
        "seconds": seconds,
        "out": args.out,
        "svg": args.svg,
    })
}

fn print_text(m: &Smsl, seconds: f64, args: &PlanArgs) -> std::io::Result<()> {
    leap_common::say!(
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
    leap_common::say!(
        "coverage: {how}, {} steps, covers {} states; {} unreachable",
        m.path_steps(),
        m.coverage.covered_states,
        m.coverage.unreachable_states.len()
    )?;
    match m.goal_state {
        Some(goal) => leap_common::say!(
            "goal: {}, solved in {} steps at the shortest",
            m.states[goal.0 as usize].name,
            m.whole_puzzle().len()
        )?,
        None => leap_common::say!(
            "goal: none named ([goal]); a whole puzzle runs to the farthest state"
        )?,
    }
    for written in [&args.out, &args.svg].into_iter().flatten() {
        leap_common::say!("wrote {}", written.display())?;
    }
    Ok(())
}

/// Unreachable states are legal but usually a modelling surprise: name a few.
fn report_unreachable(m: &Smsl) {
    if let Some(report) = m.unreachable_report() {
        tracing::warn!("{report}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::JobArgs;

    fn river_args(svg: &std::path::Path) -> PlanArgs {
        PlanArgs {
            job: JobArgs {
                job: std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml"),
                overrides: Vec::new(),
            },
            out: None,
            svg: Some(svg.to_path_buf()),
            json: true,
        }
    }

    #[test]
    fn plan_svg_writes_the_drawing_all_pending() {
        let dir = tempfile::tempdir().expect("temp dir");
        let svg = dir.path().join("nested/river.svg");
        run(&river_args(&svg)).expect("plans");
        let text = std::fs::read_to_string(&svg).expect("written");
        assert_eq!(text.matches("class=\"state").count(), 40);
        assert_eq!(text.matches("class=\"edge pending\"").count(), 92);
        assert!(text.contains("class=\"legend-item pending\" data-count=\"92\""));
        assert!(text.contains("class=\"legend-item done\" data-count=\"0\""));
    }

    #[test]
    fn plan_svg_never_writes_over_its_job_file() {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = dir.path().join("river.toml");
        let source = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/river.toml");
        std::fs::copy(&source, &job).expect("copy");
        let before = std::fs::read(&job).expect("read");
        let mut args = river_args(&job);
        args.job.job = job.clone();
        let refused = run(&args).expect_err("refused").to_string();
        assert!(refused.contains("is the job file itself"), "{refused}");
        assert_eq!(std::fs::read(&job).expect("read"), before, "intact");
    }

    #[test]
    fn svg_is_refused_over_the_job_file_a_folder_or_the_json() {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = dir.path().join("river.toml");
        std::fs::write(&job, "[task]\n").expect("write");
        let message = |r: anyhow::Result<()>| r.expect_err("refused").to_string();
        let refused = message(refuse_overwriting_the_job(&SVG, &job, &job));
        assert!(refused.contains("--svg") && refused.contains("is the job file itself"));
        // The same file under another name.
        let alias = dir.path().join(".").join("river.toml");
        let refused = message(refuse_overwriting_the_job(&SVG, &alias, &job));
        assert!(refused.contains("is the job file itself"), "{refused}");
        let refused = message(refuse_overwriting_the_job(&SVG, dir.path(), &job));
        assert!(refused.contains("--svg") && refused.contains("is a folder"));
        let svg = dir.path().join("river.svg");
        refuse_overwriting_the_job(&SVG, &svg, &job).expect("a new file is fine");
        let refused = message(refuse_one_file_for_both(&svg, &svg));
        assert!(refused.contains("--out and --svg both name"), "{refused}");
        refuse_one_file_for_both(&dir.path().join("smsl.json"), &svg).expect("two files");
    }
}
