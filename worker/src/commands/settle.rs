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
use leap_sim::settling::{SAMPLED_STATES, SETTLE_S, covering_states, unsettled_in};

use crate::cli::SettleArgs;

/// Settles the sampled scenes; prints the problems (JSON) or judges them.
pub fn run(args: &SettleArgs) -> anyhow::Result<()> {
    let (job, seed, problems, scenes) = if args.job.job == Path::new("-") {
        // A coordinator's: the same inputs are settled once (cached).
        let mut input = Vec::new();
        std::io::stdin()
            .read_to_end(&mut input)
            .context("cannot read the job file and assets from standard input")?;
        let (job, assets) = scene_files(&input, &args.job.overrides)?;
        let seed = args.seed.unwrap_or(job.spec.dataset.seed);
        let mut key = input;
        for o in &args.job.overrides {
            key.extend_from_slice(format!("\n{o}").as_bytes());
        }
        let problems = leap_sim::settling::unsettled_sample_cached(&key, seed, || {
            Simulator::with_assets(&job, &assets)
        })?;
        (job, seed, problems, None)
    } else {
        let job = JobFile::load(&args.job.job, &args.job.overrides)?;
        let seed = args.seed.unwrap_or(job.spec.dataset.seed);
        let sim = Simulator::with_assets(&job, &AssetSource::of_job(&job))?;
        let states = covering_states(&sim, SAMPLED_STATES);
        let problems = unsettled_in(&sim, &states, seed);
        (job, seed, problems, Some(states.len()))
    };
    if args.json {
        leap_common::say!("{}", serde_json::to_string(&problems)?)?;
        return Ok(());
    }
    let found = leap_sim::check::judge(&job, problems)?;
    for problem in &found {
        leap_common::note!("warning: {}", problem.message);
    }
    let scenes = match scenes {
        Some(n) => format!("{n} scenes left alone for {SETTLE_S} s (seed {seed})"),
        None => format!("the scenes left alone for {SETTLE_S} s (seed {seed})"),
    };
    if found.is_empty() {
        leap_common::say!("{scenes}: every entity comes to rest where it is placed")?;
    } else {
        leap_common::say!("{scenes}: {} warnings", found.len())?;
    }
    Ok(())
}

/// A coordinator's job file and assets ([`SceneFiles`]) from the bytes it
/// wrote on standard input.
fn scene_files(input: &[u8], overrides: &[String]) -> anyhow::Result<(JobFile, AssetSource)> {
    let files: SceneFiles = leap_protocol::codec::decode(input).map_err(|e| {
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
