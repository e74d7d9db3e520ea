//! What `coordinator status` shows (and `/api/status` serves): the store's
//! history of builds and workers, with the live counters of what the hub
//! serves now.

use std::collections::BTreeMap;

use leap_protocol::control::{
    BuildState, BuildStatus, JobFailureStatus, ScheduleStatus, ServiceStatus, WorkerStatus,
};

use crate::hub::server::Hub;
use crate::service::control_plane::ControlError;
use crate::service::schedule::Schedule;
use crate::service::store::Store;

/// The service's status; one build only when `only` names it.
pub fn status(
    store: &Store,
    hub: &Hub,
    next_times: &BTreeMap<String, (Schedule, Option<u64>)>,
    only: Option<&str>,
) -> Result<ServiceStatus, ControlError> {
    let mut builds = Vec::new();
    let counts = store.job_counts()?;
    for row in store.builds()?.into_iter().rev() {
        if only.is_some_and(|b| row.id != b) {
            continue;
        }
        let (reused, run) = counts.get(row.id.as_str()).copied().unwrap_or((0, 0));
        let mut b = BuildStatus {
            id: row.id.clone(),
            task: row.task.clone(),
            version: row.version,
            state: row.state,
            priority: row.priority,
            origin: row.origin.clone(),
            dir: row.dir.display().to_string(),
            submitted_ms: row.submitted_ms,
            finished_ms: row.finished_ms,
            jobs: row.jobs,
            jobs_done: reused + run,
            jobs_reused: reused,
            jobs_run: run,
            demos: row.demos,
            // A training build's dataset is committed: all its demos are done.
            demos_done: if matches!(row.state, BuildState::Done | BuildState::Training) {
                row.demos
            } else {
                0
            },
            demos_per_s: 0.0,
            eta_s: None,
            workers: 0,
            failures: Vec::new(),
            error: row.error.clone(),
            mean_success: evaluated(&row.dir),
        };
        if let Some(c) = hub.counters(&row.id) {
            b.jobs_done = c.jobs_done;
            b.demos_done = c.units_done;
            b.demos_per_s = c.rate;
            b.eta_s = (c.rate > 0.0).then(|| c.units.saturating_sub(c.units_done) as f64 / c.rate);
            b.workers = c.workers;
            b.failures = c
                .failures
                .iter()
                .map(|(j, f)| JobFailureStatus {
                    job: j.id.to_string(),
                    output: j.output.clone(),
                    tries: f.tries,
                    error: f.error.clone(),
                })
                .collect();
        }
        builds.push(b);
    }
    if let Some(b) = only
        && builds.is_empty()
    {
        return Err(ControlError::UnknownBuild(b.to_string()));
    }
    let mut workers: Vec<WorkerStatus> = Vec::new();
    let live = &hub.roster;
    for row in store.workers()? {
        let w = live.get(&row.name, &row.host);
        let serving = w.and_then(|w| w.serving.clone());
        workers.push(WorkerStatus {
            name: row.name,
            host: row.host,
            slots: w.map_or(row.slots, |w| w.slots),
            running: serving
                .as_ref()
                .map_or(0, |(b, id)| hub.held(b, *id) as u32),
            build: serving.map(|(b, _)| b),
            jobs_done: w.map_or(row.jobs_done, |w| w.jobs_done),
            demos_done: w.map_or(row.demos_done, |w| w.demos_done),
            demos_per_s: w.and_then(|w| w.connected).map_or(0.0, |(since, demos)| {
                demos as f64 / since.elapsed().as_secs_f64().max(1.0)
            }),
            last_seen_ms: w.map_or(row.last_seen_ms, |w| w.last_seen_ms),
            connected: w.is_some_and(|w| w.connected.is_some()),
        });
    }
    // Workers that joined since the last flush to the store.
    for w in live.iter() {
        let (name, host) = (&w.name, &w.host);
        if !workers.iter().any(|x| &x.name == name && &x.host == host) {
            workers.push(WorkerStatus {
                name: name.clone(),
                host: host.clone(),
                slots: w.slots,
                running: w
                    .serving
                    .as_ref()
                    .map_or(0, |(b, id)| hub.held(b, *id) as u32),
                build: w.serving.as_ref().map(|(b, _)| b.clone()),
                jobs_done: w.jobs_done,
                demos_done: w.demos_done,
                demos_per_s: 0.0,
                last_seen_ms: w.last_seen_ms,
                connected: w.connected.is_some(),
            });
        }
    }
    workers.sort_by(|a, b| {
        b.connected
            .cmp(&a.connected)
            .then_with(|| (&a.name, &a.host).cmp(&(&b.name, &b.host)))
    });
    Ok(ServiceStatus {
        builds,
        workers,
        schedules: schedules(store, next_times)?,
    })
}

/// Every schedule with its next time.
pub fn schedules(
    store: &Store,
    live: &BTreeMap<String, (Schedule, Option<u64>)>,
) -> anyhow::Result<Vec<ScheduleStatus>> {
    Ok(store
        .schedules()?
        .into_iter()
        .map(|r| ScheduleStatus {
            next_ms: live.get(&r.name).and_then(|(_, n)| *n),
            name: r.name,
            cron: r.cron,
            timezone: r.timezone,
            job_name: r.job_name,
            last_fired_ms: r.last_fired_ms,
            owner: r.owner,
        })
        .collect())
}

/// The mean success a version's training step recorded, if it has one.
fn evaluated(dir: &std::path::Path) -> Option<f64> {
    let bytes = std::fs::read(dir.join(leap_common::jobs::EVAL_JSON)).ok()?;
    let eval: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    eval.get("mean_success")?.as_f64()
}
