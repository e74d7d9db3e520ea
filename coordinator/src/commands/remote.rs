//! The clients of a long-lived `coordinator serve`: `submit --to`, `status`,
//! `cancel`, `logs` and `schedule`. The job file is read and checked here
//! first, so a broken one is refused with its real path and line before
//! anything is sent, and the service checks it again.

use std::time::Duration;

use anyhow::{Context, bail};
use leap_common::job_file::JobFile;
use leap_protocol::build_id::BuildId;
use leap_protocol::control::{
    BuildState, BuildStatus, Control, ControlReply, ServiceStatus, Submission,
};
use leap_protocol::messages::Asset;

use crate::cli::{BuildArgs, JobArgs, ScheduleCommand, StatusArgs, SubmitArgs, ToArgs};
use crate::pipeline::check;
use crate::service::client::{ServiceClient, request};
use crate::service::schedule::Schedule;

/// A line of what the service answered, its names and messages printable
/// (a job named with terminal controls must not drive the terminal).
macro_rules! show {
    ($($arg:tt)*) => {
        leap_common::say!("{}", leap_common::printable::printable(&format!($($arg)*)))
    };
}

/// Reads and checks a job file and its assets into a submission.
fn submission(job: &JobArgs, priority: u32) -> anyhow::Result<(Submission, JobFile)> {
    let file = JobFile::load(&job.job, &job.overrides)?;
    let assets: Vec<Asset> = leap_scene::assets::read_assets(&file)?
        .into_iter()
        .map(|(path, bytes)| Asset { path, bytes })
        .collect();
    let checked = check::check_job(file.clone(), &assets)?;
    // The service checks again but answers only yes or no: what its check
    // warns of is shown here, as a one-shot submit shows it.
    for warning in &checked.warnings {
        leap_common::note!("warning: {warning}");
    }
    Schedule::of_job(&checked.job)?;
    let job_name = job
        .job
        .file_name()
        .map_or_else(|| "job.toml".into(), |n| n.to_string_lossy().into_owned());
    Ok((
        Submission {
            job_name,
            job_text: file.text.clone(),
            assets,
            priority: priority.max(1),
        },
        file,
    ))
}

/// The service `--to` names, asked as `--tls`'s identity.
fn service(to: &ToArgs) -> anyhow::Result<ServiceClient> {
    ServiceClient::new(&to.to, to.tls.as_deref())
}

/// `coordinator submit JOB --to ENDPOINT [--wait]`.
pub fn submit(args: &SubmitArgs) -> anyhow::Result<()> {
    let to = args.to.as_deref().context("--to is missing")?;
    let service = ServiceClient::new(to, args.cluster.tls.as_deref())?;
    let (s, _) = submission(&args.job, args.priority)?;
    let (build, dir) = match request(&service, &Control::Submit(s))? {
        ControlReply::Submitted { build, dir } => (build, dir),
        other => bail!("an unexpected answer from the service: {other:?}"),
    };
    if !args.wait {
        if args.json {
            show!("{}", serde_json::json!({ "build": build, "dir": dir }))?;
        } else {
            show!("{build}")?;
            leap_common::note!(
                "submitted {build} -> {dir}; follow it with `coordinator status {build} --to {to}`"
            );
        }
        return Ok(());
    }
    let mut last = String::new();
    loop {
        let b = one_build(&service, &build)?;
        let line = format!(
            "{}: {} {}/{} demos, {}/{} jobs ({} reused), {:.1} demos/s",
            b.id, b.state, b.demos_done, b.demos, b.jobs_done, b.jobs, b.jobs_reused, b.demos_per_s
        );
        if line != last {
            leap_common::note!("{line}");
            last = line;
        }
        if b.state.has_ended() {
            if args.json {
                show!("{}", serde_json::to_string(&b)?)?;
            } else {
                show!("{build}: {} -> {}", b.state, b.dir)?;
                if let Some(m) = b.mean_success {
                    show!("{build}: trained policy: mean success {m:.3}")?;
                }
            }
            return match b.state {
                BuildState::Done => Ok(()),
                state => bail!(
                    "build {build} {state}: {}; `coordinator logs {build} --to {to}` has the details",
                    b.error.as_deref().unwrap_or("cancelled")
                ),
            };
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn one_build(service: &ServiceClient, build: &str) -> anyhow::Result<BuildStatus> {
    match request(
        service,
        &Control::Status {
            build: Some(BuildId::named(build)),
        },
    )? {
        ControlReply::Status(s) => s
            .builds
            .into_iter()
            .next()
            .with_context(|| format!("the service lost build {build}")),
        other => bail!("an unexpected answer from the service: {other:?}"),
    }
}

/// `coordinator status [BUILD]`.
pub fn status(args: &StatusArgs) -> anyhow::Result<()> {
    let status = match request(
        &service(&args.to)?,
        &Control::Status {
            build: args.build.clone(),
        },
    )? {
        ControlReply::Status(s) => s,
        other => bail!("an unexpected answer from the service: {other:?}"),
    };
    if args.json {
        show!("{}", serde_json::to_string_pretty(&status)?)?;
    } else {
        print_status(&status)?;
    }
    Ok(())
}

fn print_status(s: &ServiceStatus) -> std::io::Result<()> {
    show!("builds:")?;
    if s.builds.is_empty() {
        show!("  none yet")?;
    }
    for b in &s.builds {
        let eta = b
            .eta_s
            .map_or_else(String::new, |e| format!(", eta {e:.0} s"));
        show!(
            "  {:<20} {:<10} {:>7}/{:<7} demos  {:>5}/{:<5} jobs ({} reused)  {:.1} demos/s{eta}  {} workers  {}",
            b.id,
            b.state,
            b.demos_done,
            b.demos,
            b.jobs_done,
            b.jobs,
            b.jobs_reused,
            b.demos_per_s,
            b.workers,
            b.dir
        )?;
        for f in &b.failures {
            show!(
                "      failed: job {} ({}) after {} tries: {}",
                f.job,
                f.output,
                f.tries,
                f.error
            )?;
        }
        if let Some(m) = b.mean_success {
            show!(
                "      trained policy: mean success {m:.3} ({}/model)",
                b.dir
            )?;
        }
        if let Some(e) = &b.error {
            show!("      {e}")?;
        }
    }
    show!("workers:")?;
    if s.workers.is_empty() {
        show!("  none seen")?;
    }
    for w in &s.workers {
        show!(
            "  {:<16} {:<16} {} slots  {:<12} {} running  {} jobs  {} demos  {:.1} demos/s  {}",
            w.name,
            w.host,
            w.slots,
            w.build.as_deref().unwrap_or("-"),
            w.running,
            w.jobs_done,
            w.demos_done,
            w.demos_per_s,
            if w.connected { "connected" } else { "gone" }
        )?;
    }
    if !s.schedules.is_empty() {
        show!("schedules:")?;
        for sc in &s.schedules {
            show!(
                "  {:<16} {:<16} {}  next {}",
                sc.name,
                sc.cron,
                sc.timezone,
                when(sc.next_ms)
            )?;
        }
    }
    Ok(())
}

/// A time as UTC text.
fn when(ms: Option<u64>) -> String {
    ms.and_then(|ms| chrono::DateTime::from_timestamp_millis(ms as i64))
        .map_or_else(
            || "-".into(),
            |t| t.format("%Y-%m-%d %H:%M:%S UTC").to_string(),
        )
}

/// `coordinator cancel BUILD`.
pub fn cancel(args: &BuildArgs) -> anyhow::Result<()> {
    match request(
        &service(&args.to)?,
        &Control::Cancel {
            build: args.build.clone(),
        },
    )? {
        ControlReply::Cancelled { build } => {
            show!("cancelled {build}")?;
            Ok(())
        }
        other => bail!("an unexpected answer from the service: {other:?}"),
    }
}

/// `coordinator logs BUILD`.
pub fn logs(args: &BuildArgs) -> anyhow::Result<()> {
    let events = match request(
        &service(&args.to)?,
        &Control::Logs {
            build: args.build.clone(),
        },
    )? {
        ControlReply::Logs(e) => e,
        other => bail!("an unexpected answer from the service: {other:?}"),
    };
    if args.json {
        show!("{}", serde_json::to_string_pretty(&events)?)?;
    } else {
        for e in &events {
            show!("{}  {:<12} {}", when(Some(e.at_ms)), e.kind, e.message)?;
        }
    }
    Ok(())
}

/// `coordinator schedule add|list|remove`.
pub fn schedule(cmd: &ScheduleCommand) -> anyhow::Result<()> {
    match cmd {
        ScheduleCommand::Add(args) => {
            let (s, file) = submission(&args.job, args.priority)?;
            if file.spec.schedule.is_none() {
                bail!(
                    "{} has no [schedule] section; add one, e.g.\n[schedule]\ncron = \"0 2 * * *\"\ntimezone = \"UTC\"",
                    args.job.job.display()
                );
            }
            let add = Control::ScheduleAdd {
                submission: s,
                replace: args.replace,
            };
            match request(&service(&args.to)?, &add)? {
                ControlReply::ScheduleAdded(sc) => {
                    if args.json {
                        show!("{}", serde_json::to_string(&sc)?)?;
                    } else {
                        show!(
                            "scheduled {} ({} {}), next {}",
                            sc.name,
                            sc.cron,
                            sc.timezone,
                            when(sc.next_ms)
                        )?;
                    }
                    Ok(())
                }
                other => bail!("an unexpected answer from the service: {other:?}"),
            }
        }
        ScheduleCommand::List(args) => {
            match request(&service(&args.to)?, &Control::ScheduleList)? {
                ControlReply::Schedules(list) => {
                    if args.json {
                        show!("{}", serde_json::to_string_pretty(&list)?)?;
                    } else if list.is_empty() {
                        show!("no schedules")?;
                    } else {
                        for sc in &list {
                            show!(
                                "{:<16} {:<16} {:<14} next {}  last {}  by {}",
                                sc.name,
                                sc.cron,
                                sc.timezone,
                                when(sc.next_ms),
                                when(sc.last_fired_ms),
                                if sc.owner.is_empty() { "-" } else { &sc.owner }
                            )?;
                        }
                    }
                    Ok(())
                }
                other => bail!("an unexpected answer from the service: {other:?}"),
            }
        }
        ScheduleCommand::Remove(args) => match request(
            &service(&args.to)?,
            &Control::ScheduleRemove {
                name: args.name.clone(),
            },
        )? {
            ControlReply::ScheduleRemoved { name } => {
                show!("removed schedule {name}")?;
                Ok(())
            }
            other => bail!("an unexpected answer from the service: {other:?}"),
        },
    }
}
