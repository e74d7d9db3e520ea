//! Turning a submitted job file into a servable build, off the event loop:
//! everything `coordinator submit` checks (the file, its scene and assets, the
//! plan, the size), the version folder with `job.toml` and `smsl.json`, and
//! the jobs already done: this build's own (a restarted service) and every
//! job an earlier version committed under the same id, hard-linked in.
//!
//! Hard links, not a content-addressed store: each version folder stays a
//! plain, self-contained LeRobot dataset that any tool reads and that can be
//! deleted on its own, while a reused shard costs no space. Links need the
//! versions on one filesystem (they are: all under `--data`); where linking
//! fails the file is copied. Committed outputs are never rewritten in place
//! (every write is a new file renamed over the path), so a link never sees
//! another version's later change.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use leap_common::identity::Identity;
use leap_common::job_file::JobFile;
use leap_common::jobs::JobKind;
use leap_common::smsl::Smsl;
use leap_dataset::shard::sha256_hex;
use leap_protocol::messages::{Asset, JobReport};
use leap_scene::assets::AssetSource;

use crate::hub::build_run::BuildPlan;
use crate::pipeline::expand;
use crate::service::store::{BuildRow, JobRow, Store};

/// A job file checked the way `submit` checks it, before anything is written.
pub struct Checked {
    /// The job file (its path is its name: no file behind it here).
    pub job: JobFile,
    /// Its identity.
    pub identity: Identity,
    /// Its machine.
    pub smsl: Smsl,
    /// The submitted files loading the scene read, by path: what the
    /// service keeps of a submission (anything else sent is dropped).
    pub assets: Vec<Asset>,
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

/// Parses, plans and checks a submitted job file (errors name its lines).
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

/// Plans and checks a loaded job file with the given assets.
pub fn check_job(job: JobFile, assets: &[Asset]) -> anyhow::Result<Checked> {
    let job_name = job.path.display().to_string();
    let sent: BTreeMap<String, Vec<u8>> = assets
        .iter()
        .map(|a| (a.path.clone(), a.bytes.clone()))
        .collect();
    // What loading the scene reads of what was sent (a file it names but the
    // submission lacks is refused here); nothing else counts.
    let bytes = leap_scene::assets::read_assets_in(&job, &AssetSource::Memory(sent))?;
    let identity = Identity::of_assets(&job, &bytes)?;
    let used = bytes
        .iter()
        .map(|(path, bytes)| Asset {
            path: path.clone(),
            bytes: bytes.clone(),
        })
        .collect();
    let task = job.compile()?;
    let smsl = leap_common::smsl::plan(&task).with_context(|| format!("planning {job_name}"))?;
    if job.spec.dataset.mode != leap_common::job_file::DatasetMode::DryRun {
        let model =
            leap_scene::model::SceneModel::with_assets(&job, &task, &AssetSource::Memory(bytes))?;
        leap_scene::model::check_capacity(&job, &model, &smsl)?;
    }
    expand::check_size(&job, &smsl)?;
    Ok(Checked {
        job,
        identity,
        smsl,
        assets: used,
    })
}

/// A build ready for the hub.
pub struct Prepared {
    /// What the hub serves.
    pub plan: BuildPlan,
    /// The checked job file.
    pub checked: Checked,
    /// Its version folder.
    pub dir: PathBuf,
    /// Jobs linked from earlier versions by this preparation.
    pub reused: u64,
    /// Demos in all.
    pub demos: u64,
}

/// Prepares the build of `row` into its folder: plan files, done and reused
/// jobs (recorded in the store before the build is served).
pub fn prepare(
    store: &mut Store,
    row: &BuildRow,
    assets: Vec<Asset>,
    limits: PlanLimits,
) -> anyhow::Result<Prepared> {
    let (build, dir, priority) = (&row.id, row.dir.as_path(), row.priority);
    let (job_name, job_text) = (row.job_name.as_str(), row.job_text.as_str());
    let checked = check_within(job_name, job_text, &assets, limits)?;
    let spec = &checked.job.spec.dataset;
    let jobs = expand::expand(&checked.identity.jobs, &checked.smsl, spec);
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    write_if_changed(&dir.join("job.toml"), job_text.as_bytes())?;
    write_if_changed(&dir.join("smsl.json"), &serde_json::to_vec(&checked.smsl)?)?;

    let own = store.jobs_of(build)?;
    let mut done: Vec<Option<JobReport>> = Vec::with_capacity(jobs.len());
    let mut linked = Vec::new();
    for job in &jobs {
        // This build's own commit (a restart), if its file is intact.
        if let Some(row) = own.get(&job.id)
            && intact(&dir.join(&job.output), &row.report)
        {
            done.push(Some(row.report.clone()));
            continue;
        }
        let mut found = None;
        if !matches!(job.kind, JobKind::Noop { .. }) {
            for (other, row) in store.outputs_of(&job.id, build)? {
                let from = other.join(&row.output);
                if intact(&from, &row.report) && link(&from, &dir.join(&job.output))? {
                    found = Some(row.report);
                    break;
                }
            }
        }
        if let Some(report) = &found {
            linked.push(JobRow {
                job: job.id.clone(),
                output: job.output.clone(),
                report: report.clone(),
                reused: true,
            });
        }
        done.push(found);
    }
    store.append_jobs(build, &linked)?;
    let units: Vec<u64> = jobs.iter().map(expand::units_of).collect();
    let demos = units.iter().sum();
    let plan = BuildPlan {
        build: build.clone(),
        job_name: job_name.to_string(),
        job_text: job_text.to_string(),
        assets,
        units,
        unit: "demos",
        capability: leap_protocol::messages::capability::of_dataset(spec),
        train_inputs: Vec::new(),
        jobs,
        done,
        priority,
    };
    Ok(Prepared {
        plan,
        checked,
        dir: dir.to_path_buf(),
        reused: linked.len() as u64,
        demos,
    })
}

/// Whether the file holds the output `report` vouches for.
fn intact(path: &Path, report: &JobReport) -> bool {
    let Some((sha, size)) = report.expected_output() else {
        return true;
    };
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return false;
    };
    if !meta.is_file() || size.is_some_and(|s| s != meta.len()) {
        return false;
    }
    std::fs::read(path).is_ok_and(|b| sha256_hex(&b) == sha)
}

/// Hard-links `from` to `to` (a copy where links cannot be made); whether it worked.
fn link(from: &Path, to: &Path) -> anyhow::Result<bool> {
    if let Some(parent) = to.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    if std::fs::symlink_metadata(to).is_ok() {
        std::fs::remove_file(to).with_context(|| format!("cannot replace {}", to.display()))?;
    }
    match std::fs::hard_link(from, to) {
        Ok(()) => Ok(true),
        Err(e) => {
            tracing::debug!("cannot link {} ({e}); copying it", from.display());
            let bytes = match std::fs::read(from) {
                Ok(b) => b,
                Err(_) => return Ok(false),
            };
            leap_dataset::atomic::write(to, &bytes)
                .with_context(|| format!("cannot write {}", to.display()))?;
            Ok(true)
        }
    }
}

fn write_if_changed(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    leap_dataset::atomic::write_if_changed(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}
