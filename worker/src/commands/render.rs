//! `worker render`: PNGs of a state's scene for a person to look at.

use anyhow::Context;
use leap_common::ids::StateId;
use leap_common::job_file::JobFile;
use leap_sim::render;
use leap_sim::runner::Simulator;

use crate::cli::RenderArgs;

/// Spawns the state from the seed, settles it and writes heightmap, colour map and
/// the three camera views.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    let sim = Simulator::new(&job)?;
    let state = args.state.map_or(sim.machine.initial_state, StateId);
    let dict = sim.spawn(state, args.seed)?;
    let world = sim.world(&dict);
    let poses = world.poses(&sim.model);
    let observation = render::observe(&sim.model, &poses, &world.joints, true);
    super::output_folder(&args.out)?;
    let files = observation.pngs();
    for (name, bytes) in &files {
        let path = args.out.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let dict_path = args.out.join("poses.json");
    std::fs::write(&dict_path, serde_json::to_vec_pretty(&poses)?)
        .with_context(|| format!("cannot write {}", dict_path.display()))?;
    leap_common::say!(
        "state {} ({}), seed {}: wrote {} images and poses.json to {}",
        state,
        sim.machine.states[state.0 as usize].name,
        args.seed,
        files.len(),
        args.out.display()
    )?;
    Ok(())
}
