//! `[schedule]` of a job file: a cron expression (croner: 5 fields, or 6 with
//! seconds first) read in a named time zone (chrono-tz). Checked where the job
//! file is read, so a bad expression is named with the file's line.

use chrono::{DateTime, TimeZone, Utc};
use chrono_tz::Tz;
use croner::Cron;
use croner::parser::{CronParser, Seconds};
use leap_common::job_file::{JobError, JobFile};

/// A parsed schedule.
#[derive(Clone, Debug)]
pub struct Schedule {
    /// The expression as written.
    pub expression: String,
    /// The parsed expression.
    pub cron: Cron,
    /// Its time zone.
    pub zone: Tz,
}

/// Why a schedule does not parse.
#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    /// The cron expression.
    #[error(
        "cron expression `{expression}` does not parse ({why}); write 5 fields (minute hour day month weekday, e.g. \"0 2 * * *\") or 6 with seconds first"
    )]
    Cron {
        /// The expression.
        expression: String,
        /// The parser's words.
        why: String,
    },
    /// The time zone.
    #[error("`{0}` is not a time zone; use an IANA name such as UTC or Europe/Berlin")]
    Zone(String),
}

impl ScheduleError {
    /// The job file's key it is about.
    pub fn key(&self) -> &'static str {
        match self {
            ScheduleError::Cron { .. } => "schedule.cron",
            ScheduleError::Zone(_) => "schedule.timezone",
        }
    }
}

impl Schedule {
    /// Parses `expression` in `timezone`; the error says what is wrong.
    pub fn parse(expression: &str, timezone: &str) -> Result<Schedule, ScheduleError> {
        let cron = CronParser::builder()
            .seconds(Seconds::Optional)
            .build()
            .parse(expression)
            .map_err(|e| ScheduleError::Cron {
                expression: expression.to_string(),
                why: e.to_string(),
            })?;
        let zone: Tz = timezone
            .parse()
            .map_err(|_| ScheduleError::Zone(timezone.to_string()))?;
        Ok(Schedule {
            expression: expression.to_string(),
            cron,
            zone,
        })
    }

    /// The job file's `[schedule]`, if it has one; errors point at its line.
    pub fn of_job(job: &JobFile) -> Result<Option<Schedule>, JobError> {
        let Some(spec) = &job.spec.schedule else {
            return Ok(None);
        };
        Schedule::parse(&spec.cron, &spec.timezone)
            .map(Some)
            .map_err(|e| job.error_at_key(e.key(), e.to_string()))
    }

    /// The first time after `after_ms` (ms since the Unix epoch) it fires.
    pub fn next_after(&self, after_ms: u64) -> Option<u64> {
        let after: DateTime<Utc> = Utc.timestamp_millis_opt(after_ms as i64).single()?;
        let local = after.with_timezone(&self.zone);
        let next = self.cron.find_next_occurrence(&local, false).ok()?;
        Some(next.with_timezone(&Utc).timestamp_millis() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn five_and_six_fields_parse_and_fire_in_their_zone() {
        let nightly = Schedule::parse("0 2 * * *", "UTC").expect("parses");
        // 2026-12-15 01:00 UTC -> 02:00 the same day.
        let at = Utc
            .with_ymd_and_hms(2026, 12, 15, 1, 0, 0)
            .single()
            .expect("time")
            .timestamp_millis() as u64;
        let next = nightly.next_after(at).expect("next");
        assert_eq!(next - at, 3_600_000);
        let berlin = Schedule::parse("0 2 * * *", "Europe/Berlin").expect("parses");
        // 01:00 UTC is 02:00 in Berlin: `at` itself is excluded, so the next is a day on.
        assert_eq!(berlin.next_after(at).expect("next") - at, 86_400_000);
        let every_two_seconds = Schedule::parse("*/2 * * * * *", "UTC").expect("parses");
        let n = every_two_seconds.next_after(at + 500).expect("next");
        assert_eq!(n, at + 2000);
    }

    #[test]
    fn bad_expressions_and_zones_say_why() {
        let e = Schedule::parse("0 25 * * *", "UTC").expect_err("hour 25");
        assert!(e.to_string().contains("does not parse"), "{e}");
        assert_eq!(e.key(), "schedule.cron");
        let e = Schedule::parse("0 2 * * *", "Mars/Olympus").expect_err("zone");
        assert!(e.to_string().contains("not a time zone"), "{e}");
        assert_eq!(e.key(), "schedule.timezone");
    }
}
