//! A job file checked before anything is written, the same way on both
//! hosts: the file, the assets its scene reads, the plan, the scene's
//! capacity and the build's size. What passes is a [`Checked`] job, which
//! knows its jobs and the [`BuildPlan`] a hub serves.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use leap_common::identity::Identity;
use leap_common::job_file::JobFile;
use leap_common::jobs::Job;
use leap_common::smsl::Smsl;
use leap_protocol::build_id::BuildId;
use leap_protocol::messages::{Asset, JobReport};
use leap_scene::assets::AssetSource;

use crate::hub::build_run::BuildPlan;
use crate::pipeline::expand;
use crate::pipeline::settling::{self, Settled};

/// A job file that passed every check.
pub struct Checked {
    /// The job file.
    pub job: JobFile,
    /// Its identity.
    pub identity: Identity,
    /// Its machine.
    pub smsl: Smsl,
    /// The files loading the scene reads, by path: all a build sends its
    /// workers (a service drops anything else a submission sent).
    pub assets: Vec<Asset>,
    /// What the scene check found that does not refuse the build
    /// ([`leap_scene::check`]), to be shown.
    pub warnings: Vec<String>,
}

/// How far a service lets a submitted job file's plan grow, whatever its own
/// `[plan]` says: the states and transitions bound the memory and the time of
/// planning, which runs beside the service's loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanLimits {
    /// Candidate states the enumeration may visit.
    pub max_candidates: u64,
    /// Valid states.
    pub max_states: u64,
    /// Valid transitions.
    pub max_transitions: u64,
}

impl Default for PlanLimits {
    fn default() -> Self {
        // A fifth of what one-off builds allow: a service plans beside other
        // builds (a 12-ring Hanoi, 531,441 states, fits; 13 rings do not).
        PlanLimits {
            max_candidates: 10_000_000,
            max_states: 1_000_000,
            max_transitions: 10_000_000,
        }
    }
}

impl PlanLimits {
    /// Lowers `plan`'s limits to these where it asks for more; whether it did.
    pub fn clamp(&self, plan: &mut leap_common::job_file::PlanSpec) -> bool {
        let capped = plan.max_candidates > self.max_candidates
            || plan.max_states > self.max_states
            || plan.max_transitions > self.max_transitions;
        plan.max_candidates = plan.max_candidates.min(self.max_candidates);
        plan.max_states = plan.max_states.min(self.max_states);
        plan.max_transitions = plan.max_transitions.min(self.max_transitions);
        capped
    }
}

/// Loads and checks the job file at `path` with its `--set` overrides, its
/// assets read from its folder (the one-shot host).
pub fn check_file(path: &Path, overrides: &[String]) -> anyhow::Result<Checked> {
    let job = JobFile::load(path, overrides)?;
    let source = AssetSource::of_job(&job);
    check_from(job, &source)
}

/// Parses and checks a submitted job file (errors name its lines).
pub fn check(job_name: &str, job_text: &str, assets: &[Asset]) -> anyhow::Result<Checked> {
    check_job(JobFile::parse(Path::new(job_name), job_text, &[])?, assets)
}

/// [`check`] within a service's `limits`: a job file may lower its plan's
/// limits, never raise them above these.
pub fn check_within(
    job_name: &str,
    job_text: &str,
    assets: &[Asset],
    limits: PlanLimits,
) -> anyhow::Result<Checked> {
    let mut job = JobFile::parse(Path::new(job_name), job_text, &[])?;
    let capped = limits.clamp(&mut job.spec.plan);
    check_job(job, assets).map_err(|e| {
        let too_large = e
            .chain()
            .any(|c| c.downcast_ref::<leap_common::smsl::PlanError>().is_some());
        if capped && too_large {
            e.context(format!(
                "this service plans at most {} candidates, {} states and {} transitions whatever the job file says (`serve --max-states`, `--max-transitions`, `--max-candidates`)",
                limits.max_candidates, limits.max_states, limits.max_transitions
            ))
        } else {
            e
        }
    })
}

/// Checks a loaded job file with the assets sent with it.
pub fn check_job(job: JobFile, assets: &[Asset]) -> anyhow::Result<Checked> {
    let sent: BTreeMap<String, Vec<u8>> = assets
        .iter()
        .map(|a| (a.path.clone(), a.bytes.clone()))
        .collect();
    check_from(job, &AssetSource::Memory(sent))
}

/// Checks a loaded job file, its assets read from `source`.
fn check_from(job: JobFile, source: &AssetSource) -> anyhow::Result<Checked> {
    // What loading the scene reads (a file it names that `source` lacks is
    // refused here); nothing else counts.
    let bytes = leap_scene::assets::read_assets_in(&job, source)?;
    let identity = Identity::of_assets(&job, &bytes)?;
    let assets = bytes
        .iter()
        .map(|(path, bytes)| Asset {
            path: path.clone(),
            bytes: bytes.clone(),
        })
        .collect();
    let task = job.compile()?;
    let smsl = leap_common::smsl::plan(&task)
        .with_context(|| format!("planning {}", job.path.display()))?;
    let warnings = scene(&job, &task, &smsl, &AssetSource::Memory(bytes))?;
    expand::check_size(&job, &smsl)?;
    Ok(Checked {
        job,
        identity,
        smsl,
        assets,
        warnings,
    })
}

/// The scene checked, its assets read from `source` (workers would refuse it
/// later): the sets' capacity and [`leap_scene::check`] without physics,
/// then, when that refuses nothing, whether every entity comes to rest where
/// it is placed ([`settling`], in the worker program). What does not refuse
/// the build comes back as warnings. A dry run simulates nothing and is not
/// checked.
pub fn scene(
    job: &JobFile,
    task: &leap_common::task::Task,
    smsl: &Smsl,
    source: &AssetSource,
) -> anyhow::Result<Vec<String>> {
    if job.spec.dataset.mode == leap_common::job_file::DatasetMode::DryRun {
        return Ok(Vec::new());
    }
    let model = leap_scene::model::SceneModel::with_assets(job, task, source)?;
    leap_scene::model::check_capacity(job, &model, smsl)?;
    // What refuses without physics refuses first: settling a scene that
    // cannot be built says nothing new.
    let mut found = leap_scene::check::problems(&model, smsl);
    leap_scene::check::judge(job, found.clone())?;
    let mut warnings = Vec::new();
    match settling::settle(job, source)? {
        Settled::Checked(problems) => found.extend(problems),
        Settled::NoWorker(program) => warnings.push(format!(
            "not checked whether the entities come to rest where they are placed: there is no worker program at {} (set LEAP_WORKER to the `worker` program)",
            program.display()
        )),
    }
    let judged = leap_scene::check::judge(job, found)?;
    Ok(judged
        .into_iter()
        .map(|p| p.message)
        .chain(warnings)
        .collect())
}

impl Checked {
    /// Every job of its dataset build, stage 1 first.
    pub fn jobs(&self) -> Vec<Job> {
        expand::expand(&self.identity.jobs, &self.smsl, &self.job.spec.dataset)
    }

    /// Its dataset build as a hub serves it, on either host: `done` holds
    /// the reports of jobs already committed and intact, by job index.
    pub fn build_plan(
        &self,
        build: BuildId,
        job_name: String,
        jobs: Vec<Job>,
        done: Vec<Option<JobReport>>,
        priority: u32,
    ) -> BuildPlan {
        BuildPlan {
            build,
            job_name,
            job_text: self.job.text.clone(),
            assets: self.assets.clone(),
            units: jobs.iter().map(expand::units_of).collect(),
            unit: "demos",
            capability: leap_protocol::messages::capability::of_dataset(&self.job.spec.dataset),
            train_inputs: Vec::new(),
            jobs,
            done,
            priority,
        }
    }
}
