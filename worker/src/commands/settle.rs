//! `worker settle`: the scene check's part that needs physics. The scenes of
//! the states that put an entity somewhere new are left alone, and what does
//! not come to rest where it is placed is reported. A coordinator, which does
//! not link the simulator, runs this program for `plan` and `submit`.

use std::io::Read;
use std::path::Path;

use anyhow::Context;
use leap_common::job_file::JobFile;
use leap_protocol::messages::SceneFiles;
use leap_sim::assets::AssetSource;
use leap_sim::runner::Simulator;
use leap_sim::settling::{SAMPLED_STATES, SETTLE_S, covering_states, unsettled_sample};

use crate::cli::SettleArgs;

/// Settles the sampled scenes; prints the problems (JSON) or judges them.
pub fn run(args: &SettleArgs) -> anyhow::Result<()> {
    let (job, assets) = if args.job.job == Path::new("-") {
        from_stdin(&args.job.overrides)?
    } else {
        let job = JobFile::load(&args.job.job, &args.job.overrides)?;
        let assets = AssetSource::of_job(&job);
        (job, assets)
    };
    let sim = Simulator::with_assets(&job, &assets)?;
    let seed = args.seed.unwrap_or(job.spec.dataset.seed);
    let problems = unsettled_sample(&sim, seed);
    if args.json {
        leap_common::say!("{}", serde_json::to_string(&problems)?)?;
        return Ok(());
    }
    let found = leap_sim::check::judge(&job, problems)?;
    for problem in &found {
        leap_common::note!("warning: {}", problem.message);
    }
    let scenes = covering_states(&sim, SAMPLED_STATES).len();
    if found.is_empty() {
        leap_common::say!(
            "{scenes} scenes left alone for {SETTLE_S} s (seed {seed}): every entity comes to rest where it is placed"
        )?;
    } else {
        leap_common::say!(
            "{scenes} scenes left alone for {SETTLE_S} s (seed {seed}): {} warnings",
            found.len()
        )?;
    }
    Ok(())
}

/// A coordinator's job file and assets ([`SceneFiles`]), read whole from
/// standard input.
fn from_stdin(overrides: &[String]) -> anyhow::Result<(JobFile, AssetSource)> {
    let mut bytes = Vec::new();
    std::io::stdin()
        .read_to_end(&mut bytes)
        .context("cannot read the job file and assets from standard input")?;
    let files: SceneFiles = leap_protocol::codec::decode(&bytes).map_err(|e| {
        anyhow::anyhow!("standard input is not a job file and its assets from a coordinator: {e}")
    })?;
    let job = JobFile::parse(Path::new(&files.job_name), &files.job_text, overrides)?;
    let assets = AssetSource::Memory(
        files
            .assets
            .into_iter()
            .map(|a| (a.path, a.bytes))
            .collect(),
    );
    Ok((job, assets))
}
