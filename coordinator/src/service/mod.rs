//! `coordinator serve`: a long-lived coordinator. It keeps its state in a
//! durable store ([`store`], SQLite), takes builds from clients over Zenoh
//! (the control plane of `leap_protocol::control`), prepares each off the
//! event loop ([`prepare`]: a new dataset version, reusing every unchanged
//! shard of earlier ones), serves all of them on one [`Hub`] that shares the
//! connected workers, finalizes each into `DATA/<task>/v<N>/` and only then
//! points `DATA/<task>/latest` at it. Schedules ([`schedule`]) start builds at
//! their times. A SIGKILL loses nothing: at start every unfinished build is
//! prepared again from the store and resumes.

pub mod client;
pub mod http;
pub mod prepare;
pub mod schedule;
pub mod status;
pub mod store;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use leap_common::jobs::JobId;
use leap_protocol::codec;
use leap_protocol::control::{BuildState, Control, ControlReply, Submission};
use leap_protocol::keys;
use leap_protocol::messages::{Asset, JobReport};
use leap_protocol::rpc;
use leap_protocol::session::{self, Role};
use tokio::sync::mpsc;
use zenoh::query::Query;

use crate::hub::job_table::JobTable;
use crate::hub::local_workers::LocalWorkers;
use crate::hub::server::{Hub, ServeOptions, Served};
use crate::hub::{finalize, training};
use crate::service::prepare::Prepared;
use crate::service::schedule::Schedule;
use crate::service::store::{BuildRow, JobRow, ScheduleRow, Store, WorkerRow, now_ms};

/// How the service runs.
pub struct ServiceOptions {
    /// Endpoints, policy and local workers.
    pub serve: ServeOptions,
    /// The store's folder.
    pub state: PathBuf,
    /// Where dataset versions go.
    pub data: PathBuf,
    /// Serve the status page here (`127.0.0.1:8080`).
    pub http: Option<String>,
}

/// A committed job goes into the store, in the committer's batch transaction.
pub struct StoreTable {
    store: Store,
    build: String,
}

impl StoreTable {
    /// Records `build`'s committed jobs through `store`.
    pub fn new(store: Store, build: &str) -> StoreTable {
        StoreTable {
            store,
            build: build.to_string(),
        }
    }
}

impl JobTable for StoreTable {
    fn append(&mut self, batch: &[(leap_common::jobs::Job, JobReport)]) -> anyhow::Result<()> {
        let rows: Vec<JobRow> = batch
            .iter()
            .map(|(j, r)| JobRow {
                job: j.id.clone(),
                output: j.output.clone(),
                report: r.clone(),
                reused: false,
            })
            .collect();
        self.store.append_jobs(&self.build, &rows)
    }

    fn recorded(&self) -> anyhow::Result<HashMap<JobId, JobReport>> {
        Ok(self
            .store
            .jobs_of(&self.build)?
            .into_iter()
            .map(|(id, row)| (id, row.report))
            .collect())
    }
}

/// A build on the hub: its checked job file and its version's folder.
struct Serving {
    checked: prepare::Checked,
    dir: PathBuf,
    /// The version (the store's build id); on the hub, a training step goes
    /// by [`training::step_id`] of it.
    version: String,
    /// Whether this is the version's training step (`[train]`).
    training: bool,
}

/// A preparation's outcome, back on the loop.
struct PrepareDone {
    build: String,
    result: anyhow::Result<Prepared>,
}

/// What the loop keeps besides the hub.
struct Service {
    store: Store,
    data: PathBuf,
    /// Builds being prepared (a cancel marks them so their result is dropped).
    preparing: HashSet<String>,
    cancelled: HashSet<String>,
    /// Builds on the hub: what finalizing needs besides what the hub returns.
    serving: BTreeMap<String, Serving>,
    prepared_tx: mpsc::UnboundedSender<PrepareDone>,
    schedules: BTreeMap<String, (Schedule, Option<u64>)>,
    /// The last build each schedule started.
    scheduled: BTreeMap<String, String>,
    last_worker_flush: Instant,
    /// What the status page shows, if one is served.
    page: Option<http::Shared>,
    last_page: Instant,
    /// Versions whose dataset is committed and whose `[train]` step is to start.
    to_train: Vec<(Serving, leap_dataset::manifest::Manifest)>,
}

/// Runs the service until SIGTERM or SIGINT.
pub fn run(options: ServiceOptions) -> anyhow::Result<()> {
    let store = Store::open(&options.state)?;
    // One service per state folder.
    let _lock = crate::hub::folder::lock_file(&options.state.join("lock"), || {
        format!(
            "another `coordinator serve` uses --state {}; stop it or give another folder",
            options.state.display()
        )
    })?;
    std::fs::create_dir_all(&options.data)
        .with_context(|| format!("cannot create --data {}", options.data.display()))?;
    let runtime = crate::hub::server::runtime()?;
    runtime.block_on(serve(options, store))
}

async fn serve(options: ServiceOptions, store: Store) -> anyhow::Result<()> {
    let o = &options.serve;
    let session = session::open(Role::Coordinator, &o.listen, &o.connect)
        .await
        .context("cannot open the coordinator's Zenoh session")?;
    let mut hub = Hub::open(&session, o.policy, true).await?;
    let (control_tx, mut control_rx) = mpsc::unbounded_channel::<Query>();
    let _control = session
        .declare_queryable(keys::CONTROL)
        .callback(move |q| {
            let _ = control_tx.send(q);
        })
        .await
        .map_err(|e| anyhow::anyhow!("cannot declare {}: {e}", keys::CONTROL))?;
    let (prepared_tx, mut prepared_rx) = mpsc::unbounded_channel::<PrepareDone>();
    let mut service = Service {
        store,
        data: options.data.clone(),
        preparing: HashSet::new(),
        cancelled: HashSet::new(),
        serving: BTreeMap::new(),
        prepared_tx,
        schedules: BTreeMap::new(),
        scheduled: BTreeMap::new(),
        last_worker_flush: Instant::now(),
        page: None,
        last_page: Instant::now(),
        to_train: Vec::new(),
    };
    if let Some(addr) = &options.http {
        let shared = http::Shared::default();
        let bound = http::start(addr, shared.clone())?;
        eprintln!("status page on http://{bound}/");
        service.page = Some(shared);
    }
    service.resume()?;
    service.load_schedules()?;
    let mut local = LocalWorkers::start(o, None)?;
    // One local training worker for `[train]` steps, waiting between them.
    let mut trainer = {
        let (mut t, missing) = training::local_trainer(o, &options.data.join(".train"));
        if let Some(program) = missing {
            tracing::warn!(
                "no trainer program {}: [train] steps wait for a `worker --train` to connect",
                program.display()
            );
        }
        // Patient: a service may go days without a training step.
        t.local_args
            .extend(["--connect-timeout".into(), "31536000".into()]);
        LocalWorkers::start(&t, None)?
    };
    let endpoints = o
        .listen
        .iter()
        .chain(&o.connect)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    // One line a script (or a test) can wait for.
    eprintln!(
        "serving: endpoints {endpoints}, {} local workers, state {}, data {}",
        o.local_workers,
        options.state.display(),
        options.data.display()
    );
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("cannot watch SIGTERM")?;
    loop {
        tokio::select! {
            event = hub.next_event() => {
                let tick = event.is_tick();
                hub.handle(event).await;
                if tick {
                    local.supervise(false)?;
                    trainer.supervise(false)?;
                    service.on_tick(&mut hub)?;
                    service.start_training(&session, &mut hub).await?;
                }
            }
            Some(q) = control_rx.recv() => {
                let reply = service.on_control(&mut hub, &q);
                rpc::answer(&q, codec::encode(&reply)).await;
            }
            Some(done) = prepared_rx.recv() => service.on_prepared(&session, &mut hub, done).await?,
            _ = term.recv() => break,
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    tracing::info!("stopping; unfinished builds resume at the next start");
    local.stop();
    trainer.stop();
    let _ = session.close().await;
    Ok(())
}

/// Finalizes an ended build's version, or says why it failed (the failed
/// jobs themselves are already in its events).
fn finish(serving: &Serving, served: Served) -> Result<leap_dataset::manifest::Manifest, String> {
    if let Some(fatal) = served.fatal {
        return Err(fatal);
    }
    if !served.failures.is_empty() {
        return Err(format!(
            "{} of {} jobs failed; submit again to retry them (the others are reused)",
            served.failures.len(),
            served.jobs.len()
        ));
    }
    let reports: Vec<JobReport> = served.reports.into_iter().flatten().collect();
    let checked = &serving.checked;
    let manifest = finalize::finalize(
        &serving.dir,
        &checked.job,
        &checked.identity.build,
        &checked.smsl,
        &served.jobs,
        &reports,
    )
    .map_err(|e| format!("cannot finalize: {e:#}"))?;
    let spec = &checked.job.spec.dataset;
    let c = &manifest.counts;
    if c.failed as f64 > spec.max_failed_fraction * c.demos as f64 {
        return Err(format!(
            "{} of {} demos failed, more than dataset.max_failed_fraction = {}; the version is kept but not made latest",
            c.failed, c.demos, spec.max_failed_fraction
        ));
    }
    Ok(manifest)
}

impl Service {
    /// Prepares again every build a previous run left unfinished.
    fn resume(&mut self) -> anyhow::Result<()> {
        for b in self.store.builds()? {
            // A training step starts again from its dataset: every job of
            // that is reused, then the step resumes where it was.
            if !b.state.has_ended() {
                tracing::info!(build = %b.id, "resuming");
                self.store
                    .event(Some(&b.id), "resumed", "the service restarted; resuming")?;
                // A write the killed service left half done: its job runs again.
                if b.dir.is_dir() {
                    crate::hub::folder::remove_temporaries(&b.dir)?;
                }
                let assets = self.store.build_assets(&b.id)?;
                self.start_preparing(&b, assets)?;
            }
        }
        Ok(())
    }

    fn load_schedules(&mut self) -> anyhow::Result<()> {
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
        let tx = self.prepared_tx.clone();
        let b = b.clone();
        tokio::task::spawn_blocking(move || {
            let result = prepare::prepare(
                &mut store,
                &b.id,
                &b.dir,
                &b.job_name,
                &b.job_text,
                assets,
                b.priority,
            );
            let _ = tx.send(PrepareDone {
                build: b.id.clone(),
                result,
            });
        });
        Ok(())
    }

    /// A new build of a submission: checked first (a refusal creates nothing),
    /// then recorded and prepared.
    fn submit(&mut self, s: &Submission, origin: &str) -> Result<(String, PathBuf), String> {
        let checked =
            prepare::check(&s.job_name, &s.job_text, &s.assets).map_err(|e| format!("{e:#}"))?;
        let task = checked.smsl.task.clone();
        let version = self
            .next_version(&task)
            .map_err(|e| format!("cannot number the version: {e:#}"))?;
        let id = format!("{task}-v{version}");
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
        let fail = |e: anyhow::Error| format!("cannot record the build: {e:#}");
        self.store.insert_build(&row, &s.assets).map_err(fail)?;
        self.store
            .event(
                Some(&id),
                "submitted",
                &format!("{} ({origin})", s.job_name),
            )
            .map_err(fail)?;
        self.start_preparing(&row, s.assets.clone()).map_err(fail)?;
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

    async fn on_prepared(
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
                self.store
                    .set_build_state(&build, BuildState::Failed, Some(&why))?;
                self.store.event(Some(&build), "failed", &why)?;
                return Ok(());
            }
        };
        let jobs = prepared.plan.jobs.len() as u64;
        self.store.set_build_size(&build, jobs, prepared.demos)?;
        if prepared.reused > 0 {
            self.store.event(
                Some(&build),
                "reused",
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
            Serving {
                checked: prepared.checked,
                dir: prepared.dir,
                version: build,
                training: false,
            },
        );
        Ok(())
    }

    /// Puts the training steps of versions whose datasets are committed on the hub.
    async fn start_training(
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
            let step_id = training::step_id(&version);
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
                    let why = format!("cannot start the training step: {e:#}");
                    self.store
                        .set_build_state(&version, BuildState::Failed, Some(&why))?;
                    self.store.event(Some(&version), "failed", &why)?;
                    continue;
                }
            };
            let table = StoreTable::new(self.store.reopen()?, &step_id);
            hub.add(session, plan, &serving.dir, Box::new(table), false)
                .await?;
            tracing::info!(build = %version, "training step");
            self.serving.insert(
                step_id,
                Serving {
                    training: true,
                    ..serving
                },
            );
        }
        Ok(())
    }

    fn on_tick(&mut self, hub: &mut Hub) -> anyhow::Result<()> {
        for (build, kind, message) in hub.drain_events() {
            self.store.event(Some(&build), &kind, &message)?;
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
        if let Some(page) = &self.page
            && self.last_page.elapsed() > Duration::from_millis(500)
        {
            self.last_page = Instant::now();
            if let Ok(status) = status::status(&self.store, hub, &self.schedules, None) {
                let transitions = hub
                    .builds()
                    .filter_map(|b| hub.transitions(b).map(|t| (b.to_string(), t)))
                    .collect();
                if let Ok(mut data) = page.lock() {
                    *data = http::PageData {
                        status,
                        transitions,
                    };
                }
            }
        }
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
    fn end(&mut self, serving: Serving, served: Served) -> anyhow::Result<()> {
        let build = serving.version.as_str();
        if self.cancelled.remove(build) {
            self.store
                .set_build_state(build, BuildState::Cancelled, None)?;
            self.store.event(
                Some(build),
                "cancelled",
                "cancelled; its version never becomes latest",
            )?;
            return Ok(());
        }
        let jobs_run = served.jobs_run;
        if serving.training {
            return self.trained(build, &serving, &served);
        }
        let manifest = match finish(&serving, served) {
            Ok(m) => m,
            Err(why) => {
                self.store
                    .set_build_state(build, BuildState::Failed, Some(&why))?;
                self.store.event(Some(build), "failed", &why)?;
                return Ok(());
            }
        };
        let c = &manifest.counts;
        if serving.checked.job.spec.train.is_some() {
            self.store
                .set_build_state(build, BuildState::Training, None)?;
            self.store.event(
                Some(build),
                "training",
                &format!(
                    "dataset committed ({} demos, {jobs_run} jobs run); training and evaluating on a worker with the train capability",
                    c.demos
                ),
            )?;
            self.to_train.push((serving, manifest));
            return Ok(());
        }
        self.complete(build, &manifest.task)?;
        self.store.event(
            Some(build),
            "done",
            &format!(
                "{} demos ({} failed) in {} shards, {jobs_run} jobs run -> {}",
                c.demos,
                c.failed,
                c.shards,
                serving.dir.display()
            ),
        )?;
        tracing::info!(build = %build, demos = c.demos, jobs_run, "done");
        Ok(())
    }

    /// Whether a version is being prepared, built or trained.
    fn in_flight(&self, version: &str) -> bool {
        self.preparing.contains(version)
            || self.serving.values().any(|s| s.version == version)
            || self.to_train.iter().any(|(s, _)| s.version == version)
    }

    /// A version is done: `latest` names the newest complete one, whichever
    /// finished last.
    fn complete(&mut self, build: &str, task: &str) -> anyhow::Result<()> {
        self.store.set_build_state(build, BuildState::Done, None)?;
        if let Some((_, version)) = self.store.latest_done(task)? {
            point_latest(&self.data.join(task), version)?;
        }
        Ok(())
    }

    /// A training step left the hub.
    fn trained(&mut self, build: &str, serving: &Serving, served: &Served) -> anyhow::Result<()> {
        let why = served.fatal.clone().or_else(|| {
            training::failure(served).map(|w| format!("{w}; submit again to retry it"))
        });
        let eval = match why {
            Some(why) => Err(why),
            None => training::evaluation(&serving.dir).map_err(|e| format!("{e:#}")),
        };
        match eval {
            Err(why) => {
                self.store
                    .set_build_state(build, BuildState::Failed, Some(&why))?;
                self.store.event(Some(build), "failed", &why)?;
            }
            Ok(eval) => {
                self.complete(build, &serving.checked.smsl.task)?;
                self.store.event(
                    Some(build),
                    "done",
                    &format!(
                        "trained and evaluated: mean success {} ({} jobs run) -> {}",
                        eval["mean_success"],
                        served.jobs_run,
                        serving.dir.join("model").display()
                    ),
                )?;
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
            match self.submit(&submission, &format!("schedule {name}")) {
                Ok((id, _)) => {
                    tracing::info!(schedule = %name, build = %id, "schedule fired");
                    self.scheduled.insert(name.clone(), id);
                }
                Err(e) => {
                    tracing::error!(schedule = %name, "cannot start its build: {e}");
                    self.store
                        .event(None, "schedule-failed", &format!("{name}: {e}"))?;
                }
            }
            // The next time after now: runs missed meanwhile are not run twice.
            if let Some((s, next)) = self.schedules.get_mut(&name) {
                *next = s.next_after(now.max(at));
            }
        }
        Ok(())
    }

    fn on_control(&mut self, hub: &mut Hub, q: &Query) -> ControlReply {
        let bytes = q
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let control = match codec::decode::<Control>(&bytes) {
            Ok(c) => c,
            Err(e) => return ControlReply::Refused(format!("{e}")),
        };
        let result = match control {
            Control::Submit(s) => {
                self.submit(&s, "submit")
                    .map(|(build, dir)| ControlReply::Submitted {
                        build,
                        dir: dir.display().to_string(),
                    })
            }
            Control::Status { build } => {
                status::status(&self.store, hub, &self.schedules, build.as_deref())
                    .map(ControlReply::Status)
            }
            Control::Cancel { build } => self.cancel(hub, &build),
            Control::Logs { build } => self.logs(&build),
            Control::ScheduleAdd(s) => self.schedule_add(&s),
            Control::ScheduleList => {
                status::schedules(&self.store, &self.schedules).map(ControlReply::Schedules)
            }
            Control::ScheduleRemove { name } => match self.store.remove_schedule(&name) {
                Ok(true) => {
                    self.schedules.remove(&name);
                    Ok(ControlReply::ScheduleRemoved { name })
                }
                Ok(false) => Err(format!(
                    "no schedule named {name}; `coordinator schedule list` shows them"
                )),
                Err(e) => Err(format!("{e:#}")),
            },
        };
        result.unwrap_or_else(ControlReply::Refused)
    }

    fn known(&self, build: &str) -> Result<BuildRow, String> {
        let builds = self.store.builds().map_err(|e| format!("{e:#}"))?;
        builds.into_iter().find(|b| b.id == build).ok_or_else(|| {
            format!("no build {build} on this service; `coordinator status` lists them")
        })
    }

    fn cancel(&mut self, hub: &mut Hub, build: &str) -> Result<ControlReply, String> {
        let row = self.known(build)?;
        if row.state.has_ended() {
            return Err(format!(
                "build {build} is {} already; only a preparing, running or training build can be cancelled",
                row.state
            ));
        }
        self.cancelled.insert(build.to_string());
        // On the hub: it ends at the next tick (its workers move on, late
        // results are dropped) and `end` records it.
        if !hub.cancel(build) && !hub.cancel(&training::step_id(build)) {
            // Not on the hub yet: recorded now, its preparation is dropped on arrival.
            let fail = |e: anyhow::Error| format!("{e:#}");
            self.store
                .set_build_state(build, BuildState::Cancelled, None)
                .map_err(fail)?;
            self.store
                .event(Some(build), "cancelled", "cancelled before it was served")
                .map_err(fail)?;
        }
        Ok(ControlReply::Cancelled {
            build: build.to_string(),
        })
    }

    fn logs(&self, build: &str) -> Result<ControlReply, String> {
        self.known(build)?;
        self.store
            .events(build)
            .map(ControlReply::Logs)
            .map_err(|e| format!("{e:#}"))
    }

    fn schedule_add(&mut self, s: &Submission) -> Result<ControlReply, String> {
        let checked =
            prepare::check(&s.job_name, &s.job_text, &s.assets).map_err(|e| format!("{e:#}"))?;
        let schedule = Schedule::of_job(&checked.job)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| {
                format!(
                    "{} has no [schedule] section; add one, e.g.\n[schedule]\ncron = \"0 2 * * *\"\ntimezone = \"UTC\"",
                    s.job_name
                )
            })?;
        let name = checked.smsl.task.clone();
        let now = now_ms();
        let row = ScheduleRow {
            name: name.clone(),
            cron: schedule.expression.clone(),
            timezone: schedule.zone.name().to_string(),
            job_name: s.job_name.clone(),
            job_text: s.job_text.clone(),
            priority: s.priority.max(1),
            created_ms: now,
            last_fired_ms: None,
        };
        self.store
            .put_schedule(&row, &s.assets)
            .map_err(|e| format!("{e:#}"))?;
        let next = schedule.next_after(now);
        self.schedules.insert(name, (schedule, next));
        status::schedules(&self.store, &self.schedules)
            .map_err(|e| e.to_string())?
            .into_iter()
            .find(|x| x.name == row.name)
            .map(ControlReply::ScheduleAdded)
            .ok_or_else(|| "the schedule vanished".to_string())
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
