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
    /// An expression no person writes (a tester sent 40 KB).
    #[error("the cron expression is {0} characters long; write at most {MAX_CRON_LEN}")]
    TooLong(usize),
    /// An expression that matches no time (31 February).
    #[error(
        "cron expression `{0}` never fires (no such date, e.g. 31 February); give a time that comes"
    )]
    Never(String),
}

/// The longest cron expression accepted.
pub const MAX_CRON_LEN: usize = 256;

impl ScheduleError {
    /// The job file's key it is about.
    pub fn key(&self) -> &'static str {
        match self {
            ScheduleError::Cron { .. } | ScheduleError::TooLong(_) | ScheduleError::Never(_) => {
                "schedule.cron"
            }
            ScheduleError::Zone(_) => "schedule.timezone",
        }
    }
}

impl Schedule {
    /// Parses `expression` in `timezone`; the error says what is wrong.
    pub fn parse(expression: &str, timezone: &str) -> Result<Schedule, ScheduleError> {
        if expression.len() > MAX_CRON_LEN {
            return Err(ScheduleError::TooLong(expression.len()));
        }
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
        let schedule = Schedule {
            expression: expression.to_string(),
            cron,
            zone,
        };
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        if schedule.next_after(now).is_none() {
            return Err(ScheduleError::Never(expression.to_string()));
        }
        Ok(schedule)
    }

    /// The shortest gap between its next few runs after `after_ms`, in whole
    /// seconds (`None` if it fires at most once more).
    pub fn shortest_gap_s(&self, after_ms: u64) -> Option<u64> {
        let mut at = self.next_after(after_ms)?;
        let mut shortest: Option<u64> = None;
        // Enough runs to see a pattern's short gaps (`*/5 9-17 * * *` bursts).
        for _ in 0..32 {
            let Some(next) = self.next_after(at) else {
                break;
            };
            let gap = (next - at) / 1000;
            shortest = Some(shortest.map_or(gap, |s| s.min(gap)));
            at = next;
        }
        shortest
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

    /// What a tester got accepted: 40 KB of cron, and 31 February (`next -`).
    #[test]
    fn long_and_impossible_expressions_are_refused() {
        let long = format!("0 2 * * * {}", " ".repeat(40_000));
        let e = Schedule::parse(&long, "UTC").expect_err("40 KB");
        assert!(e.to_string().contains("at most 256"), "{e}");
        let e = Schedule::parse("0 0 31 2 *", "UTC").expect_err("31 February");
        assert!(e.to_string().contains("never fires"), "{e}");
        assert_eq!(e.key(), "schedule.cron");
    }

    /// The gap the service's minimum interval is checked against.
    #[test]
    fn the_shortest_gap_is_found() {
        let at = Utc
            .with_ymd_and_hms(2026, 12, 15, 1, 0, 0)
            .single()
            .expect("time")
            .timestamp_millis() as u64;
        let gap = |cron: &str| {
            Schedule::parse(cron, "UTC")
                .expect("parses")
                .shortest_gap_s(at)
        };
        assert_eq!(gap("* * * * * *"), Some(1));
        assert_eq!(gap("*/2 * * * * *"), Some(2));
        assert_eq!(gap("0 2 * * *"), Some(86_400));
        // Short gaps inside a daily burst count.
        assert_eq!(gap("0,1 2 * * *"), Some(60));
    }
}
