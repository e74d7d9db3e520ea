//! The service's control plane: one [`Control`] request in, one
//! [`ControlReply`] out (submit, status, cancel, logs, schedules). A refusal
//! is a [`ControlError`], sent back as its sentence. A submission's job file
//! is parsed and planned away from the loop ([`PendingCheck::run`] on a
//! blocking thread, within the service's [`PlanLimits`]): a large task never
//! stalls the builds being served or another client's `status`.

use leap_protocol::build_id::BuildId;
use leap_protocol::codec;
use leap_protocol::control::{BuildState, Control, ControlReply, EventKind, Submission};
use leap_protocol::keys;

use crate::hub::server::Hub;
use crate::pipeline::check::{self, Checked, PlanLimits};
use crate::service::isolate::isolated;
use crate::service::lifecycle::Service;
use crate::service::schedule::Schedule;
use crate::service::status;
use crate::service::store::{BuildRow, ScheduleRow, now_ms};

/// Who sent a request, by the key it came on ([`keys::CONTROL_READ`] or an
/// operator's own key). Under TLS, Zenoh's access control lets an identity
/// send only on the keys its role allows, so the name is verified; in clear
/// text it is what the client said.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Caller {
    /// On the read key: status, logs, schedule list only.
    Reader,
    /// On an operator's key.
    Operator {
        /// The name in the key.
        name: String,
        /// Whether access control holds the sender to it.
        verified: bool,
    },
    /// On an operator's key of a loopback service, without the credential
    /// of the user who started it ([`super::local_credential`]): reads only.
    Unproven(String),
    /// On a key under the control prefix that means nothing.
    Unknown(String),
}

impl Caller {
    /// The caller of a request on `key`.
    pub fn of_key(key: &str, verified: bool) -> Caller {
        if key == keys::CONTROL_READ {
            return Caller::Reader;
        }
        match keys::operator_of(key) {
            Some(name) => Caller::Operator {
                name: name.to_string(),
                verified,
            },
            None => Caller::Unknown(key.to_string()),
        }
    }

    /// How events name it: `alice`, or `alice (unverified)` in clear text.
    pub fn label(&self) -> String {
        match self {
            Caller::Operator {
                name,
                verified: true,
            } => name.clone(),
            Caller::Operator {
                name,
                verified: false,
            } => format!("{name} (unverified)"),
            Caller::Reader => "a reader".into(),
            Caller::Unproven(name) => format!("{name} (not the service's user)"),
            Caller::Unknown(key) => format!("someone on {key}"),
        }
    }
}

/// Why the service refused a request; the client prints it.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The request does not decode.
    #[error("{0}")]
    Malformed(codec::DecodeError),
    /// A change sent on the read key, or anything on a key of no meaning.
    #[error(
        "{request} changes the service and came from {caller}: send it as an operator (`coordinator certs issue --role operator`)"
    )]
    NotAnOperator {
        /// The request's name.
        request: &'static str,
        /// Who sent it.
        caller: String,
    },
    /// A change on a loopback service from a client without its user's credential.
    #[error(
        "{request} changes this service, which takes changes only from the user who started it (their clients present the credential in {credential}); run the client as that user, or start the service with --tls and a roster for several users"
    )]
    NotTheServicesUser {
        /// The request's name.
        request: &'static str,
        /// Where the credential is.
        credential: String,
    },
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
    /// A schedule that fires more often than the service allows.
    #[error(
        "the schedule `{cron}` fires every {every_s} s; this service runs a schedule at most every {min_s} s (`serve --min-schedule-interval`)"
    )]
    TooFrequent {
        /// The expression.
        cron: String,
        /// Its shortest gap.
        every_s: u64,
        /// The service's limit.
        min_s: u64,
    },
    /// `schedule add` of a job file without `[schedule]`.
    #[error(
        "{0} has no [schedule] section; add one, e.g.\n[schedule]\ncron = \"0 2 * * *\"\ntimezone = \"UTC\""
    )]
    NoSchedule(String),
    /// `schedule add` of a name already scheduled, without `--replace`.
    #[error(
        "a schedule named {0} exists; give --replace to replace it (`coordinator schedule list` shows its owner)"
    )]
    ScheduleExists(String),
    /// Replacing or removing someone else's schedule.
    #[error("the schedule {name} is {owner}'s; only {owner} may replace or remove it")]
    NotOwner {
        /// The schedule.
        name: String,
        /// Who added it.
        owner: String,
    },
    /// The store cannot be written: its disk is full.
    #[error(
        "the service's --state disk is full ({0}): it takes no new work until there is space there; status and logs still answer, and running builds go on once there is space"
    )]
    DiskFull(String),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] anyhow::Error),
}

/// How a request is answered.
pub enum Answer {
    /// Now, with this reply.
    Now(ControlReply),
    /// After its job file is checked ([`PendingCheck::run`]), by [`Service::on_checked`].
    Check(PendingCheck),
}

/// A request whose job file is to be checked before it is answered.
pub struct PendingCheck {
    request: Checking,
    limits: PlanLimits,
    caller: Caller,
}

enum Checking {
    Submit(Submission),
    ScheduleAdd(Submission, bool),
}

/// A [`PendingCheck`] done.
pub struct CheckedRequest {
    request: Checking,
    checked: anyhow::Result<Checked>,
    caller: Caller,
}

/// A plan of more candidate states than this takes every check slot: two
/// 12-ring Hanoi checks at once (531,441 states each) held 1.7 GB.
const LARGE_PLAN_CANDIDATES: f64 = 100_000.0;

impl PendingCheck {
    /// How many of the service's `slots` concurrent check slots this check
    /// takes: all of them for a large plan (its candidate states counted
    /// from the job file before anything is enumerated), else one. Isolated
    /// like the check: a job file that cannot even be read weighs one.
    pub fn weight(&self, slots: u32) -> u32 {
        let s = match &self.request {
            Checking::Submit(s) | Checking::ScheduleAdd(s, _) => s,
        };
        let (name, text) = (s.job_name.clone(), s.job_text.clone());
        let candidates = isolated("weigh", move || {
            let job =
                leap_common::job_file::JobFile::parse(std::path::Path::new(&name), &text, &[])?;
            Ok(leap_common::smsl::candidate_count(&job.compile()?))
        });
        match candidates {
            Ok(n) if n > LARGE_PLAN_CANDIDATES => slots.max(1),
            _ => 1,
        }
    }

    /// Parses and plans the job file: seconds for a large task, so on a
    /// blocking thread, never on the loop.
    /// Isolated ([`isolated`]): a check that fails inside leap refuses this
    /// request and nothing else.
    pub fn run(self) -> CheckedRequest {
        let limits = self.limits;
        let s = match &self.request {
            Checking::Submit(s) | Checking::ScheduleAdd(s, _) => s,
        };
        let (name, text, assets) = (s.job_name.clone(), s.job_text.clone(), s.assets.clone());
        let checked = isolated("check", move || {
            check::check_within(&name, &text, &assets, limits)
        });
        CheckedRequest {
            request: self.request,
            checked,
            caller: self.caller,
        }
    }
}

/// The most bytes of assets one submission may carry: Ravens' largest scene
/// sends under 10 MB, and every build and schedule keeps its files in the store.
pub const MAX_SUBMISSION_BYTES: u64 = 512 << 20;

/// Refuses a submission too large to check and keep, before it is parsed.
fn within_size(s: &Submission) -> Result<(), ControlError> {
    let total: u64 = s.assets.iter().map(|a| a.bytes.len() as u64).sum();
    if total > MAX_SUBMISSION_BYTES {
        return Err(ControlError::Invalid(anyhow::anyhow!(
            "{}: its assets have {:.0} MB, more than the {} MB a submission may carry; send only the files its scene names (`coordinator submit` does)",
            s.job_name,
            total as f64 / 1e6,
            MAX_SUBMISSION_BYTES >> 20
        )));
    }
    Ok(())
}

fn refused(e: ControlError) -> ControlReply {
    let e = match e {
        ControlError::Store(e) if crate::hub::job_table::is_disk_full(&e) => {
            ControlError::DiskFull(format!("{e:#}"))
        }
        e => e,
    };
    ControlReply::Refused(e.to_string())
}

impl Service {
    /// Takes one request from `caller`: answered now, or once its job file is checked.
    pub fn on_control(&mut self, hub: &mut Hub, body: &[u8], caller: Caller) -> Answer {
        let control = match codec::decode::<Control>(body) {
            Ok(c) => c,
            Err(e) => return Answer::Now(refused(ControlError::Malformed(e))),
        };
        let allowed = match &caller {
            Caller::Operator { .. } => true,
            Caller::Reader => !control.changes(),
            Caller::Unproven(_) if control.changes() => {
                return Answer::Now(refused(ControlError::NotTheServicesUser {
                    request: control.name(),
                    credential: self.local_credential.clone().unwrap_or_default(),
                }));
            }
            Caller::Unproven(_) => true,
            Caller::Unknown(_) => false,
        };
        if !allowed {
            return Answer::Now(refused(ControlError::NotAnOperator {
                request: control.name(),
                caller: caller.label(),
            }));
        }
        if let Some(why) = &self.disk_full
            && control.changes()
        {
            return Answer::Now(refused(ControlError::DiskFull(why.clone())));
        }
        self.control(hub, control, &caller)
            .unwrap_or_else(|e| Answer::Now(refused(e)))
    }

    /// Answers a request whose job file was checked.
    pub fn on_checked(&mut self, done: CheckedRequest) -> ControlReply {
        let caller = done.caller;
        let result = done
            .checked
            .map_err(ControlError::Invalid)
            .and_then(|mut checked| {
                // Only what the scene read is kept: files sent beside it would
                // otherwise fill the state store with every build and schedule.
                let used = std::mem::take(&mut checked.assets);
                match done.request {
                    Checking::Submit(mut s) => {
                        s.assets = used;
                        let origin = format!("submit by {}", caller.label());
                        let (build, dir) =
                            self.record_submission(&checked.smsl.task, &s, &origin)?;
                        Ok(ControlReply::Submitted {
                            build,
                            dir: dir.display().to_string(),
                        })
                    }
                    Checking::ScheduleAdd(mut s, replace) => {
                        s.assets = used;
                        self.schedule_add(&s, &checked, &caller, replace)
                    }
                }
            });
        result.unwrap_or_else(refused)
    }

    fn control(
        &mut self,
        hub: &mut Hub,
        control: Control,
        caller: &Caller,
    ) -> Result<Answer, ControlError> {
        let check = |request| {
            Ok(Answer::Check(PendingCheck {
                request,
                limits: self.plan_limits,
                caller: caller.clone(),
            }))
        };
        Ok(Answer::Now(match control {
            Control::Submit(s) => {
                within_size(&s)?;
                return check(Checking::Submit(s));
            }
            Control::ScheduleAdd {
                submission,
                replace,
            } => {
                within_size(&submission)?;
                return check(Checking::ScheduleAdd(submission, replace));
            }
            Control::Status { build } => ControlReply::Status(status::status(
                &self.store,
                hub,
                &self.schedules,
                build.as_deref(),
            )?),
            Control::Cancel { build } => self.cancel(hub, &build, caller)?,
            Control::Logs { build } => {
                self.known(&build)?;
                ControlReply::Logs(self.store.events(&build)?)
            }
            Control::ScheduleList => {
                ControlReply::Schedules(status::schedules(&self.store, &self.schedules)?)
            }
            Control::ScheduleRemove { name } => {
                self.check_owner(&name, caller)?;
                if !self.store.remove_schedule(&name)? {
                    return Err(ControlError::UnknownSchedule(name));
                }

                self.schedules.remove(&name);
                ControlReply::ScheduleRemoved { name }
            }
        }))
    }

    /// A schedule may be replaced or removed by whoever added it (any
    /// operator for one recorded before owners were).
    fn check_owner(&self, name: &str, caller: &Caller) -> Result<(), ControlError> {
        let owner = self
            .store
            .schedules()?
            .into_iter()
            .find(|s| s.name == name)
            .map(|s| s.owner);
        match owner {
            Some(owner) if !owner.is_empty() && owner != caller.label() => {
                Err(ControlError::NotOwner {
                    name: name.to_string(),
                    owner,
                })
            }
            _ => Ok(()),
        }
    }

    fn known(&self, build: &str) -> Result<BuildRow, ControlError> {
        self.store
            .builds()?
            .into_iter()
            .find(|b| b.id == build)
            .ok_or_else(|| ControlError::UnknownBuild(build.to_string()))
    }

    fn cancel(
        &mut self,
        hub: &mut Hub,
        build: &BuildId,
        caller: &Caller,
    ) -> Result<ControlReply, ControlError> {
        let row = self.known(build)?;
        if row.state.has_ended() {
            return Err(ControlError::Ended {
                build: build.clone(),
                state: row.state,
            });
        }
        self.cancelled.insert(build.clone());
        self.store.event(
            Some(build),
            EventKind::Cancelled,
            &format!("cancel asked by {}", caller.label()),
        )?;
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

    fn schedule_add(
        &mut self,
        s: &Submission,
        checked: &Checked,
        caller: &Caller,
        replace: bool,
    ) -> Result<ControlReply, ControlError> {
        let schedule = Schedule::of_job(&checked.job)
            .map_err(|e| ControlError::Invalid(e.into()))?
            .ok_or_else(|| ControlError::NoSchedule(s.job_name.clone()))?;
        let now = now_ms();
        if let Some(every_s) = schedule.shortest_gap_s(now)
            && every_s < self.min_schedule_interval_s
        {
            return Err(ControlError::TooFrequent {
                cron: schedule.expression.clone(),
                every_s,
                min_s: self.min_schedule_interval_s,
            });
        }
        let name = checked.smsl.task.clone();
        if !replace && self.schedules.contains_key(&name) {
            return Err(ControlError::ScheduleExists(name));
        }
        self.check_owner(&name, caller)?;
        let row = ScheduleRow {
            name: name.clone(),
            cron: schedule.expression.clone(),
            timezone: schedule.zone.name().to_string(),
            job_name: s.job_name.clone(),
            job_text: s.job_text.clone(),
            priority: s.priority.max(1),
            created_ms: now,
            last_fired_ms: None,
            owner: caller.label(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use leap_protocol::messages::Asset;

    #[test]
    fn a_large_plan_takes_every_check_slot() {
        let check = |text: String| PendingCheck {
            request: Checking::Submit(Submission {
                job_name: "h.toml".into(),
                job_text: text,
                assets: Vec::new(),
                priority: 1,
            }),
            limits: PlanLimits::default(),
            caller: Caller::Reader,
        };
        assert_eq!(check(leap_fixtures::hanoi::hanoi_job(3)).weight(2), 1);
        assert_eq!(check(leap_fixtures::hanoi::hanoi_job(12)).weight(2), 2);
        assert_eq!(
            check("[task".into()).weight(2),
            1,
            "unreadable: the check says why"
        );
    }

    #[test]
    fn a_submission_over_the_size_limit_is_refused_naming_it() {
        let submission = |bytes: usize| Submission {
            job_name: "big.toml".into(),
            job_text: String::new(),
            assets: vec![Asset {
                path: "big.bin".into(),
                // Zeroed pages are not touched: no memory is spent here.
                bytes: vec![0; bytes],
            }],
            priority: 1,
        };
        assert!(within_size(&submission(MAX_SUBMISSION_BYTES as usize)).is_ok());
        let err = within_size(&submission(MAX_SUBMISSION_BYTES as usize + 1)).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("big.toml") && text.contains("512 MB"),
            "{text}"
        );
    }
}
