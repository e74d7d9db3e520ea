//! A service build's life: submitted (checked, numbered, recorded), prepared
//! off the event loop, served on the hub, finalized into its version's
//! folder, trained where the job file has `[train]`, and only then made
//! `latest`; or failed or cancelled, with why. Schedules submit on their own.
//! Every step is recorded in the store first, so a restarted service resumes.

use std::collections::{BTreeMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use leap_dataset::manifest::Manifest;
use leap_protocol::build_id::BuildId;
use leap_protocol::control::{BuildState, EventKind, Submission};
use leap_protocol::messages::Asset;
use tokio::sync::mpsc;

use crate::hub::build_run::BuildOutcome;
use crate::hub::server::Hub;
use crate::pipeline::check::{Checked, PlanLimits};
use crate::pipeline::finish::{self, BuildFailure};
use crate::pipeline::training;
use crate::service::control_plane::ControlError;
use crate::service::isolate::isolated;
use crate::service::prepare::{self, Prepared};
use crate::service::schedule::Schedule;
use crate::service::store::{BuildRow, Store, WorkerRow, now_ms};
use crate::service::store_table::StoreTable;
use crate::service::{http, status};

/// A build on the hub: its checked job file and its version's folder.
struct OnHub {
    checked: Checked,
    dir: PathBuf,
    /// The version (the store's build id); on the hub, a training step goes
    /// by its [`BuildId::training_step`].
    version: BuildId,
    /// Whether this is the version's training step (`[train]`).
    training: bool,
}

/// A preparation's outcome, back on the loop.
pub struct PrepareDone {
    build: BuildId,
    result: anyhow::Result<Prepared>,
}

/// What the loop keeps besides the hub.
pub struct Service {
    pub(super) store: Store,
    data: PathBuf,
    /// Builds being prepared (a cancel marks them so their result is dropped).
    preparing: HashSet<BuildId>,
    pub(super) cancelled: HashSet<BuildId>,
    /// Builds on the hub: what finalizing needs besides what the hub returns.
    serving: BTreeMap<BuildId, OnHub>,
    prepared_tx: mpsc::UnboundedSender<PrepareDone>,
    pub(super) schedules: BTreeMap<String, (Schedule, Option<u64>)>,
    /// The last build each schedule started.
    scheduled: BTreeMap<String, BuildId>,
    last_worker_flush: Instant,
    /// What the status page shows, if one is served.
    page: Option<http::Shared>,
    last_page: Instant,
    /// Versions whose dataset is committed and whose `[train]` step is to start.
    to_train: Vec<(OnHub, Manifest)>,
    /// The shortest time between two runs of a schedule it accepts.
    pub(super) min_schedule_interval_s: u64,
    /// How far a submitted job file's plan may grow.
    pub(super) plan_limits: PlanLimits,
    /// Why the store cannot be written (its disk is full), while it cannot:
    /// no new work is taken, status still answers.
    pub(super) disk_full: Option<String>,
    /// Where a loopback service's credential is, for refusals; `None` where
    /// none is asked ([`super::local_credential`]).
    pub(super) local_credential: Option<String>,
    /// Events of the hub not yet in the store (it was full), oldest first.
    unsaved_events: VecDeque<(BuildId, EventKind, String)>,
}

impl Service {
    /// A service over `store`, writing versions under `data`; preparations
    /// report on `prepared_tx`; `page` is the status page's data, if served.
    pub fn new(
        store: Store,
        data: PathBuf,
        prepared_tx: mpsc::UnboundedSender<PrepareDone>,
        page: Option<http::Shared>,
    ) -> Service {
        Service {
            store,
            data,
            preparing: HashSet::new(),
            cancelled: HashSet::new(),
            serving: BTreeMap::new(),
            prepared_tx,
            schedules: BTreeMap::new(),
            scheduled: BTreeMap::new(),
            last_worker_flush: Instant::now(),
            page,
            last_page: Instant::now(),
            to_train: Vec::new(),
            min_schedule_interval_s: 60,
            plan_limits: PlanLimits::default(),
            disk_full: None,
            local_credential: None,
            unsaved_events: VecDeque::new(),
        }
    }

    /// Notes that a store write found the disk full; `Err` for any other error.
    pub fn on_store_error(&mut self, e: anyhow::Error) -> anyhow::Result<()> {
        if !crate::hub::job_table::is_disk_full(&e) {
            return Err(e);
        }
        if self.disk_full.is_none() {
            tracing::error!(
                "the --state disk is full ({e:#}): taking no new work until there is space; status still answers"
            );
        }
        self.disk_full = Some(format!("{e:#}"));
        Ok(())
    }

    /// Records that `build` failed, and why.
    fn fail(&self, build: &str, why: &str) -> anyhow::Result<()> {
        self.store
            .set_build_state(build, BuildState::Failed, Some(why))?;
        self.store.event(Some(build), EventKind::Failed, why)
    }
}

impl Service {
    /// Prepares again every build a previous run left unfinished.
    pub fn resume(&mut self) -> anyhow::Result<()> {
        for b in self.store.builds()? {
            // A training step starts again from its dataset: every job of
            // that is reused, then the step resumes where it was.
            if !b.state.has_ended() {
                tracing::info!(build = %b.id, "resuming");
                self.store.event(
                    Some(&b.id),
                    EventKind::Resumed,
                    "the service restarted; resuming",
                )?;
                // A write the killed service left half done: its job runs again.
                if b.dir.is_dir() {
                    crate::pipeline::folder::remove_temporaries(&b.dir)?;
                }
                let assets = self.store.build_assets(&b.id)?;
                self.start_preparing(&b, assets)?;
            }
        }
        Ok(())
    }

    /// Reads the stored schedules and when each fires next.
    pub fn load_schedules(&mut self) -> anyhow::Result<()> {
        let now = now_ms();
        for row in self.store.schedules()? {
            match Schedule::parse(&row.cron, &row.timezone) {
                Ok(s) => {
                    let since = row.last_fired_ms.unwrap_or(row.created_ms);
                    let next = s.next_after(since);
                    if next.is_some_and(|n| n <= now) {
                        // Missed while the service was down: it runs once, now.
                        tracing::info!(schedule = %row.name, "a run was missed while the service was down; starting it now");
                    }
                    self.schedules.insert(row.name.clone(), (s, next));
                }
                Err(e) => tracing::error!(schedule = %row.name, "ignored: {e}"),
            }
        }
        Ok(())
    }

    /// Starts a preparation on a blocking thread; its result comes back as a [`PrepareDone`].
    fn start_preparing(&mut self, b: &BuildRow, assets: Vec<Asset>) -> anyhow::Result<()> {
        self.preparing.insert(b.id.clone());
        let mut store = self.store.reopen()?;
        let (tx, limits) = (self.prepared_tx.clone(), self.plan_limits);
        let b = b.clone();
        tokio::task::spawn_blocking(move || {
            let row = b.clone();
            let result = isolated("prepare", move || {
                prepare::prepare(&mut store, &row, assets, limits)
            });
            let _ = tx.send(PrepareDone {
                build: b.id.clone(),
                result,
            });
        });
        Ok(())
    }

    /// A new build of a checked submission of `task` (its preparation checks
    /// it again, off the loop, before anything is served).
    pub(super) fn record_submission(
        &mut self,
        task: &str,
        s: &Submission,
        origin: &str,
    ) -> Result<(BuildId, PathBuf), ControlError> {
        let task = task.to_string();
        let version = self
            .next_version(&task)
            .context("cannot number the version")?;
        let id = BuildId::version(&task, version);
        let dir = self.data.join(&task).join(format!("v{version}"));
        let row = BuildRow {
            id: id.clone(),
            seq: 0,
            task,
            version,
            job_name: s.job_name.clone(),
            job_text: s.job_text.clone(),
            priority: s.priority.max(1),
            origin: origin.to_string(),
            state: BuildState::Preparing,
            dir: dir.clone(),
            submitted_ms: now_ms(),
            finished_ms: None,
            jobs: 0,
            demos: 0,
            error: None,
        };
        let mut record = || -> anyhow::Result<()> {
            self.store.insert_build(&row, &s.assets)?;
            self.store.event(
                Some(&id),
                EventKind::Submitted,
                &format!("{} ({origin})", s.job_name),
            )
        };
        record().context("cannot record the build")?;
        self.start_preparing(&row, s.assets.clone())
            .context("cannot record the build")?;
        Ok((id, dir))
    }

    /// One more than any version of `task` in the store or on disk.
    fn next_version(&self, task: &str) -> anyhow::Result<u32> {
        let mut v = self.store.next_version(task)?;
        let dir = self.data.join(task);
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                if let Some(n) = e
                    .file_name()
                    .to_str()
                    .and_then(|n| n.strip_prefix('v'))
                    .and_then(|n| n.parse::<u32>().ok())
                {
                    v = v.max(n + 1);
                }
            }
        }
        Ok(v)
    }

    /// A preparation came back: its build goes on the hub, or fails.
    pub async fn on_prepared(
        &mut self,
        session: &zenoh::Session,
        hub: &mut Hub,
        done: PrepareDone,
    ) -> anyhow::Result<()> {
        let build = done.build;
        self.preparing.remove(&build);
        if self.cancelled.remove(&build) {
            return Ok(());
        }
        let prepared = match done.result {
            Ok(p) => p,
            Err(e) => {
                let why = format!("{e:#}");
                tracing::error!(build = %build, "cannot prepare: {why}");
                self.fail(&build, &why)?;
                return Ok(());
            }
        };
        let jobs = prepared.plan.jobs.len() as u64;
        self.store.set_build_size(&build, jobs, prepared.demos)?;
        if prepared.reused > 0 {
            self.store.event(
                Some(&build),
                EventKind::Reused,
                &format!(
                    "{} of {jobs} jobs reused from earlier versions (hard links)",
                    prepared.reused
                ),
            )?;
        }
        self.store
            .set_build_state(&build, BuildState::Running, None)?;
        let table = StoreTable::new(self.store.reopen()?, &build);
        let open = hub
            .add(
                session,
                prepared.plan,
                &prepared.dir,
                Box::new(table),
                false,
            )
            .await?;
        tracing::info!(build = %build, jobs, to_run = open, reused = prepared.reused, "serving");
        self.serving.insert(
            build.clone(),
            OnHub {
                checked: prepared.checked,
                dir: prepared.dir,
                version: build,
                training: false,
            },
        );
        Ok(())
    }

    /// Puts the training steps of versions whose datasets are committed on the hub.
    pub async fn start_training(
        &mut self,
        session: &zenoh::Session,
        hub: &mut Hub,
    ) -> anyhow::Result<()> {
        for (serving, manifest) in std::mem::take(&mut self.to_train) {
            let version = serving.version.clone();
            let Some(spec) = serving.checked.job.spec.train.clone() else {
                continue;
            };
            if self.cancelled.remove(&version) {
                // Cancelled between its dataset and its step: already recorded.
                continue;
            }
            let step_id = version.training_step();
            let done = self.store.jobs_of(&step_id)?;
            let checked = &serving.checked;
            let plan = training::plan(
                training::Step {
                    build: &version,
                    job_name: checked.job.path.display().to_string(),
                    job_text: &checked.job.text,
                    assets: self.store.build_assets(&version)?,
                    basis: &checked.identity.jobs,
                    spec: &spec,
                },
                &serving.dir,
                &manifest,
                |j| done.get(&j.id).map(|row| row.report.clone()),
            );
            let plan = match plan {
                Ok(p) => p,
                Err(e) => {
                    self.fail(&version, &format!("cannot start the training step: {e:#}"))?;
                    continue;
                }
            };
            let table = StoreTable::new(self.store.reopen()?, &step_id);
            hub.add(session, plan, &serving.dir, Box::new(table), false)
                .await?;
            tracing::info!(build = %version, "training step");
            self.serving.insert(
                step_id,
                OnHub {
                    training: true,
                    ..serving
                },
            );
        }
        Ok(())
    }

    /// Periodic work: events stored, ended builds finished, schedules
    /// fired, the status page and the workers' rows refreshed.
    pub fn on_tick(&mut self, hub: &mut Hub) -> anyhow::Result<()> {
        for (build, event) in hub.drain_events() {
            self.unsaved_events
                .push_back((build, event.kind(), event.message()));
        }
        match self.save(hub) {
            Ok(()) => {
                if self.disk_full.take().is_some() {
                    leap_common::note!("the --state disk has space again: taking new work");
                }
            }
            Err(e) => self.on_store_error(e)?,
        }
        self.refresh_page(hub);
        Ok(())
    }

    /// What a tick writes: the hub's events, ended builds finished, schedules
    /// fired, the workers' rows. Events go first and stay queued while the
    /// disk is full, so nothing after them runs on a store that cannot write.
    fn save(&mut self, hub: &mut Hub) -> anyhow::Result<()> {
        while let Some((build, kind, message)) = self.unsaved_events.front() {
            self.store.event(Some(build), *kind, message)?;
            self.unsaved_events.pop_front();
        }
        if self.disk_full.is_some() {
            // Written above: the store takes writes again.
            self.store
                .event(None, EventKind::Resumed, "the --state disk has space again")?;
        }
        for build in hub.ended() {
            let Some(served) = hub.take(&build) else {
                continue;
            };
            let Some(serving) = self.serving.remove(&build) else {
                continue;
            };
            self.end(serving, served)?;
        }
        self.fire_schedules()?;
        self.flush_workers(hub)
    }

    /// The status page's data, at most twice a second (reads only).
    fn refresh_page(&mut self, hub: &Hub) {
        if let Some(page) = &self.page
            && self.last_page.elapsed() > Duration::from_millis(500)
        {
            self.last_page = Instant::now();
            if let Ok(status) = status::status(&self.store, hub, &self.schedules, None) {
                let transitions = hub
                    .builds()
                    .filter_map(|b| hub.transitions(b).map(|t| (b.clone(), t)))
                    .collect();
                if let Ok(mut data) = page.lock() {
                    *data = http::PageData {
                        status,
                        transitions,
                    };
                }
            }
        }
    }

    /// The workers' rows that changed, once a second.
    fn flush_workers(&mut self, hub: &mut Hub) -> anyhow::Result<()> {
        if self.last_worker_flush.elapsed() > Duration::from_secs(1) {
            self.last_worker_flush = Instant::now();
            let dirty: Vec<WorkerRow> = hub
                .roster
                .take_changed()
                .into_iter()
                .map(|w| WorkerRow {
                    name: w.name.clone(),
                    host: w.host.clone(),
                    slots: w.slots,
                    first_seen_ms: w.first_seen_ms,
                    last_seen_ms: w.last_seen_ms,
                    jobs_done: w.jobs_done,
                    demos_done: w.demos_done,
                })
                .collect();
            if !dirty.is_empty() {
                self.store.put_workers(&dirty)?;
            }
        }
        Ok(())
    }

    /// A build left the hub: cancelled, failed, or finalized and made `latest`
    /// (after its training step, if it has `[train]`).
    fn end(&mut self, serving: OnHub, served: BuildOutcome) -> anyhow::Result<()> {
        let build = serving.version.as_str();
        if self.cancelled.remove(build) {
            self.store
                .set_build_state(build, BuildState::Cancelled, None)?;
            self.store.event(
                Some(build),
                EventKind::Cancelled,
                "cancelled; its version never becomes latest",
            )?;
            return Ok(());
        }
        let jobs_run = served.jobs_run;
        if serving.training {
            return self.trained(build, &serving, &served);
        }
        let finished = finish::finish(&serving.dir, &serving.checked, served)
            .and_then(|m| finish::within_bar(&m, &serving.checked).map(|()| m));
        let manifest = match finished {
            Ok(m) => m,
            Err(why) => {
                self.fail(build, &why.to_string())?;
                return Ok(());
            }
        };
        let c = &manifest.counts;
        if serving.checked.job.spec.train.is_some() {
            self.store
                .set_build_state(build, BuildState::Training, None)?;
            self.store.event(
                Some(build),
                EventKind::Training,
                &format!(
                    "dataset committed ({} demos, {jobs_run} jobs run); training and evaluating on a worker with the train capability",
                    c.demos
                ),
            )?;
            self.to_train.push((serving, manifest));
            return Ok(());
        }
        self.store.event(
            Some(build),
            EventKind::Done,
            &format!(
                "{} demos ({} failed) in {} shards, {jobs_run} jobs run -> {}",
                c.demos,
                c.failed,
                c.shards,
                serving.dir.display()
            ),
        )?;
        tracing::info!(build = %build, demos = c.demos, jobs_run, "done");
        self.complete(&serving)
    }

    /// Whether a version is being prepared, built or trained.
    fn in_flight(&self, version: &str) -> bool {
        self.preparing.contains(version)
            || self.serving.values().any(|s| s.version == version)
            || self.to_train.iter().any(|(s, _)| s.version == version)
    }

    /// A version is done: `latest` names the newest complete one, whichever
    /// finished last; with its job file's `[schedule] keep_last`, older
    /// versions of the same origin (its submitter, or its schedule and that
    /// schedule's owner) beyond it are deleted.
    fn complete(&mut self, serving: &OnHub) -> anyhow::Result<()> {
        let task = &serving.checked.smsl.task;
        self.store
            .set_build_state(&serving.version, BuildState::Done, None)?;
        if let Some((_, version)) = self.store.latest_done(task)? {
            point_latest(&self.data.join(task), version)?;
        }
        if let Some(keep) = serving
            .checked
            .job
            .spec
            .schedule
            .as_ref()
            .and_then(|s| s.keep_last)
        {
            let origin = self.store.origin(&serving.version)?;
            self.remove_beyond(task, &origin, keep)?;
        }
        Ok(())
    }

    /// Deletes the folders of `task`'s ended versions from `origin` older
    /// than its `keep` newest done ones (`[schedule] keep_last`); later
    /// builds reuse shards by hard links, so none depends on an old folder.
    fn remove_beyond(&mut self, task: &str, origin: &str, keep: u32) -> anyhow::Result<()> {
        for (old, dir) in self.store.beyond_the_last(task, origin, keep)? {
            if self.in_flight(&old) {
                continue;
            }
            match std::fs::remove_dir_all(&dir) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    // Kept as it was: the next completed version tries again.
                    tracing::warn!(build = %old, "cannot remove {}: {e}", dir.display());
                    continue;
                }
            }
            self.store.set_removed(&old)?;
            self.store.event(
                Some(&old),
                EventKind::Removed,
                &format!(
                    "{} deleted: its job file keeps the last {keep} done versions of {origin} ([schedule] keep_last)",
                    dir.display()
                ),
            )?;
            tracing::info!(build = %old, keep, "old version removed");
        }
        Ok(())
    }

    /// A training step left the hub.
    fn trained(
        &mut self,
        build: &str,
        serving: &OnHub,
        served: &BuildOutcome,
    ) -> anyhow::Result<()> {
        let why = served.fatal.clone().map(BuildFailure::Commit).or_else(|| {
            training::failure(served)
                .map(|w| BuildFailure::Training(format!("{w}; submit again to retry it")))
        });
        let eval = match why {
            Some(why) => Err(why),
            None => training::evaluation(&serving.dir)
                .map_err(|e| BuildFailure::Training(format!("{e:#}"))),
        };
        match eval {
            Err(why) => self.fail(build, &why.to_string())?,
            Ok(eval) => {
                self.store.event(
                    Some(build),
                    EventKind::Done,
                    &format!(
                        "trained and evaluated: mean success {} ({} jobs run) -> {}",
                        eval["mean_success"],
                        served.jobs_run,
                        serving.dir.join("model").display()
                    ),
                )?;
                self.complete(serving)?;
            }
        }
        Ok(())
    }

    fn fire_schedules(&mut self) -> anyhow::Result<()> {
        let now = now_ms();
        let due: Vec<(String, u64)> = self
            .schedules
            .iter()
            .filter_map(|(name, (_, next))| next.filter(|n| *n <= now).map(|n| (name.clone(), n)))
            .collect();
        for (name, at) in due {
            // One build of a schedule at a time: a time that comes while the
            // last one still runs waits for it, then runs once.
            if self.scheduled.get(&name).is_some_and(|b| self.in_flight(b)) {
                continue;
            }
            let Some(row) = self.store.schedules()?.into_iter().find(|r| r.name == name) else {
                self.schedules.remove(&name);
                continue;
            };
            let assets = self.store.schedule_assets(&name)?;
            let submission = Submission {
                job_name: row.job_name.clone(),
                job_text: row.job_text.clone(),
                assets,
                priority: row.priority,
            };
            self.store.schedule_fired(&name, at)?;
            let origin = match row.owner.as_str() {
                "" => format!("schedule {name}"),
                owner => format!("schedule {name} of {owner}"),
            };
            // Checked when it was added; its preparation checks it again, off the loop.
            match self.record_submission(&name, &submission, &origin) {
                Ok((id, _)) => {
                    tracing::info!(schedule = %name, build = %id, "schedule fired");
                    self.scheduled.insert(name.clone(), id);
                }
                Err(e) => {
                    tracing::error!(schedule = %name, "cannot start its build: {e}");
                    self.store
                        .event(None, EventKind::ScheduleFailed, &format!("{name}: {e}"))?;
                }
            }
            // The next time after now: runs missed meanwhile are not run twice.
            if let Some((s, next)) = self.schedules.get_mut(&name) {
                *next = s.next_after(now.max(at));
            }
        }
        Ok(())
    }
}

/// Points `TASK_DIR/latest` at `v<version>` atomically (a new link renamed over it).
fn point_latest(task_dir: &Path, version: u32) -> anyhow::Result<()> {
    let link = task_dir.join("latest");
    let tmp = task_dir.join(format!(".latest.leap-tmp-{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(format!("v{version}"), &tmp)
        .with_context(|| format!("cannot make {}", tmp.display()))?;
    std::fs::rename(&tmp, &link).with_context(|| format!("cannot move {}", link.display()))?;
    Ok(())
}
