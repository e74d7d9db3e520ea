//! What a build being served looks like from outside: its counters (for
//! `status`) and each transition's status (for the status page's drawing).

use std::collections::HashSet;
use std::time::{Duration, Instant};

use leap_common::jobs::{Job, JobId};

use crate::hub::build_run::BuildRun;
use crate::hub::dispatch::JobFailure;
use crate::hub::transitions::{self, TransitionStatus};

/// Counters of a build being served.
#[derive(Clone, Debug, Default)]
pub struct BuildCounters {
    /// Jobs in all.
    pub jobs: u64,
    /// Jobs committed (this run or before).
    pub jobs_done: u64,
    /// Jobs committed by this run.
    pub jobs_run: u64,
    /// Demos in all.
    pub units: u64,
    /// Demos committed.
    pub units_done: u64,
    /// Demos per second over the last 30 s.
    pub rate: f64,
    /// Workers serving it now.
    pub workers: u32,
    /// Jobs failed for good.
    pub failures: Vec<(Job, JobFailure)>,
}

impl<R> BuildRun<R> {
    /// Its counters now.
    pub fn counters(&self) -> BuildCounters {
        let now = Instant::now();
        let window = Duration::from_secs(30);
        let recent: u64 = self
            .recent
            .iter()
            .filter(|(t, _)| now.duration_since(*t) <= window)
            .map(|(_, u)| *u)
            .sum();
        let span = self
            .recent
            .iter()
            .find(|(t, _)| now.duration_since(*t) <= window)
            .map_or(0.0, |(t, _)| now.duration_since(*t).as_secs_f64().max(1.0));
        BuildCounters {
            jobs: self.plan.jobs.len() as u64,
            jobs_done: self.reports.iter().filter(|r| r.is_some()).count() as u64,
            jobs_run: self.jobs_run,
            units: self.plan.units.iter().sum(),
            units_done: self.units_done,
            rate: if span > 0.0 {
                recent as f64 / span
            } else {
                0.0
            },
            workers: self.dispatcher.workers() as u32,
            failures: self.failures.clone(),
        }
    }

    /// Each transition's status now.
    pub fn transitions(&self) -> Vec<TransitionStatus> {
        let failed: HashSet<&JobId> = self.failures.iter().map(|(j, _)| &j.id).collect();
        transitions::statuses(&self.plan.jobs, |i| {
            if failed.contains(&self.plan.jobs[i].id) {
                TransitionStatus::Failed
            } else if self.reports[i].is_some() {
                TransitionStatus::Done
            } else if self.dispatcher.holder(i).is_some() {
                TransitionStatus::Running
            } else {
                TransitionStatus::Pending
            }
        })
    }
}
