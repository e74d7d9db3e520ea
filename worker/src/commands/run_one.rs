//! `worker run-one`: one transition from a random scene of its source state.

use anyhow::Context;
use leap_common::ids::TransitionId;
use leap_common::job_file::JobFile;
use leap_sim::runner::Simulator;
use serde_json::json;

use crate::cli::RunOneArgs;

/// Spawns the source state, executes the transition, prints the outcome.
pub fn run(args: &RunOneArgs) -> anyhow::Result<()> {
    let job = JobFile::load(&args.job.job, &args.job.overrides)?;
    if let Some(out) = &args.out {
        // Before the simulation, so a wrong --out costs nothing.
        super::check_output_folder(out)?;
    }
    let sim = Simulator::new(&job)?;
    // The scene checked as a build checks it, before anything is simulated.
    for problem in leap_sim::check::check_scene(&job, &sim.model, &sim.machine)? {
        leap_common::note!("warning: {}", problem.message);
    }
    let t = TransitionId(args.transition);
    let transition = sim
        .machine
        .transitions
        .get(t.0 as usize)
        .with_context(|| {
            format!(
                "transition {t} does not exist (the task has {})",
                sim.machine.transitions.len()
            )
        })?
        .clone();
    let dict = sim.spawn(transition.from, args.seed)?;
    // What needs physics: the scene stays where it was placed.
    let unsettled = leap_sim::settling::unsettled(&sim, transition.from, &dict)
        .into_iter()
        .map(|mut p| {
            p.message.push_str(&format!(" (seed {})", args.seed));
            p
        })
        .collect();
    for problem in leap_sim::check::judge(&job, unsettled)? {
        leap_common::note!("warning: {}", problem.message);
    }
    let world = sim.world(&dict);
    let observation = leap_sim::render::observe(
        &sim.model,
        &world.poses(&sim.model),
        &world.joints,
        args.cameras,
    );
    let outcome = sim.execute(t, world)?;
    let observed = outcome.observed.as_ref().and_then(|o| {
        sim.machine.states.iter().find(|s| {
            leap_sim::classify::normalize(&sim.model, sim.stacks(s.id))
                == leap_sim::classify::normalize(&sim.model, o)
        })
    });
    let summary = json!({
        "success": outcome.success,
        "failure": outcome.failure,
        "transition": t,
        "from": transition.from,
        "to": transition.to,
        "observed": observed.map(|s| s.id),
        "observed_name": observed.map(|s| s.name.clone()),
        "goal": transition.goal,
        "pick": outcome.pick,
        "place": outcome.place,
        "sim_steps": outcome.sim_steps,
        "seed": args.seed,
        "poses": outcome.poses,
    });
    if let Some(out) = &args.out {
        super::output_folder(out)?;
        for (name, bytes) in observation.pngs() {
            std::fs::write(out.join(&name), bytes)
                .with_context(|| format!("cannot write {name} in {}", out.display()))?;
        }
        std::fs::write(
            out.join("outcome.json"),
            serde_json::to_vec_pretty(&summary)?,
        )
        .with_context(|| format!("cannot write {}", out.display()))?;
    }
    if args.json {
        leap_common::say!("{summary}")?;
    } else {
        leap_common::say!(
            "transition {t} ({}): {} -> {}: {} in {} steps",
            transition.goal,
            sim.machine.states[transition.from.0 as usize].name,
            sim.machine.states[transition.to.0 as usize].name,
            if outcome.success { "success" } else { "FAILED" },
            outcome.sim_steps
        )?;
        if let Some(why) = &outcome.failure {
            leap_common::say!("  {why}")?;
        }
    }
    Ok(())
}
