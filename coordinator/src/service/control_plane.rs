//! The service's control plane: one [`Control`] request in, one
//! [`ControlReply`] out (submit, status, cancel, logs, schedules). A refusal
//! is a [`ControlError`], sent back as its sentence.

use leap_protocol::build_id::BuildId;
use leap_protocol::codec;
use leap_protocol::control::{BuildState, Control, ControlReply, EventKind, Submission};

use crate::hub::server::Hub;
use crate::service::lifecycle::Service;
use crate::service::prepare;
use crate::service::schedule::Schedule;
use crate::service::status;
use crate::service::store::{BuildRow, ScheduleRow, now_ms};

/// Why the service refused a request; the client prints it.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The request does not decode.
    #[error("{0}")]
    Malformed(codec::DecodeError),
    /// The job file does not check (the error names its line).
    #[error("{0:#}")]
    Invalid(anyhow::Error),
    /// No such build.
    #[error("no build {0} on this service; `coordinator status` lists them")]
    UnknownBuild(String),
    /// Only a preparing, running or training build can be cancelled.
    #[error(
        "build {build} is {state} already; only a preparing, running or training build can be cancelled"
    )]
    Ended {
        /// The build.
        build: BuildId,
        /// Its state.
        state: BuildState,
    },
    /// No such schedule.
    #[error("no schedule named {0}; `coordinator schedule list` shows them")]
    UnknownSchedule(String),
    /// `schedule add` of a job file without `[schedule]`.
    #[error(
        "{0} has no [schedule] section; add one, e.g.\n[schedule]\ncron = \"0 2 * * *\"\ntimezone = \"UTC\""
    )]
    NoSchedule(String),
    /// The store failed.
    #[error("{0:#}")]
    Store(#[from] anyhow::Error),
}

impl Service {
    /// Answers one request.
    pub fn on_control(&mut self, hub: &mut Hub, body: &[u8]) -> ControlReply {
        let result = match codec::decode::<Control>(body) {
            Ok(control) => self.control(hub, control),
            Err(e) => Err(ControlError::Malformed(e)),
        };
        result.unwrap_or_else(|e| ControlReply::Refused(e.to_string()))
    }

    fn control(&mut self, hub: &mut Hub, control: Control) -> Result<ControlReply, ControlError> {
        Ok(match control {
            Control::Submit(s) => {
                let (build, dir) = self.submit(&s, "submit")?;
                ControlReply::Submitted {
                    build,
                    dir: dir.display().to_string(),
                }
            }
            Control::Status { build } => ControlReply::Status(status::status(
                &self.store,
                hub,
                &self.schedules,
                build.as_deref(),
            )?),
            Control::Cancel { build } => self.cancel(hub, &build)?,
            Control::Logs { build } => {
                self.known(&build)?;
                ControlReply::Logs(self.store.events(&build)?)
            }
            Control::ScheduleAdd(s) => self.schedule_add(&s)?,
            Control::ScheduleList => {
                ControlReply::Schedules(status::schedules(&self.store, &self.schedules)?)
            }
            Control::ScheduleRemove { name } => {
                if !self.store.remove_schedule(&name)? {
                    return Err(ControlError::UnknownSchedule(name));
                }
                self.schedules.remove(&name);
                ControlReply::ScheduleRemoved { name }
            }
        })
    }

    fn known(&self, build: &str) -> Result<BuildRow, ControlError> {
        self.store
            .builds()?
            .into_iter()
            .find(|b| b.id == build)
            .ok_or_else(|| ControlError::UnknownBuild(build.to_string()))
    }

    fn cancel(&mut self, hub: &mut Hub, build: &BuildId) -> Result<ControlReply, ControlError> {
        let row = self.known(build)?;
        if row.state.has_ended() {
            return Err(ControlError::Ended {
                build: build.clone(),
                state: row.state,
            });
        }
        self.cancelled.insert(build.clone());
        // On the hub: it ends at the next tick (its workers move on, late
        // results are dropped) and `end` records it.
        if !hub.cancel(build) && !hub.cancel(&build.training_step()) {
            // Not on the hub yet: recorded now, its preparation is dropped on arrival.
            self.store
                .set_build_state(build, BuildState::Cancelled, None)?;
            self.store.event(
                Some(build),
                EventKind::Cancelled,
                "cancelled before it was served",
            )?;
        }
        Ok(ControlReply::Cancelled {
            build: build.clone(),
        })
    }

    fn schedule_add(&mut self, s: &Submission) -> Result<ControlReply, ControlError> {
        let checked =
            prepare::check(&s.job_name, &s.job_text, &s.assets).map_err(ControlError::Invalid)?;
        let schedule = Schedule::of_job(&checked.job)
            .map_err(|e| ControlError::Invalid(e.into()))?
            .ok_or_else(|| ControlError::NoSchedule(s.job_name.clone()))?;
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
        self.store.put_schedule(&row, &s.assets)?;
        let next = schedule.next_after(now);
        self.schedules.insert(name, (schedule, next));
        status::schedules(&self.store, &self.schedules)?
            .into_iter()
            .find(|x| x.name == row.name)
            .map(ControlReply::ScheduleAdded)
            .ok_or_else(|| ControlError::UnknownSchedule(row.name.clone()))
    }
}
