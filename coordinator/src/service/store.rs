//! The service's durable state in `--state DIR/leap.sqlite` (SQLite, WAL):
//! builds and their job files and assets, every committed job with its report,
//! events, workers seen and schedules. A SIGKILL loses nothing committed: a
//! job's output file is written and synced before its row, and rows of a batch
//! go in one transaction.
//!
//! Reuse across versions reads the `jobs` table by job id: a job id hashes
//! everything that determines the output, so an earlier version's row of the
//! same id names a file this build can link instead of running the job.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use leap_common::jobs::JobId;
use leap_protocol::build_id::BuildId;
use leap_protocol::control::{BuildState, Event, EventKind};
use leap_protocol::messages::{Asset, JobReport};
use rusqlite::{Connection, OptionalExtension, params};

const SCHEMA: &str = r#"
CREATE TABLE IF NOT EXISTS builds (
    id TEXT PRIMARY KEY,
    seq INTEGER NOT NULL UNIQUE,
    task TEXT NOT NULL,
    version INTEGER NOT NULL,
    job_name TEXT NOT NULL,
    job_text TEXT NOT NULL,
    priority INTEGER NOT NULL,
    origin TEXT NOT NULL,
    state TEXT NOT NULL,
    dir TEXT NOT NULL,
    submitted_ms INTEGER NOT NULL,
    finished_ms INTEGER,
    jobs INTEGER NOT NULL DEFAULT 0,
    demos INTEGER NOT NULL DEFAULT 0,
    error TEXT,
    jobs_reused INTEGER NOT NULL DEFAULT 0,
    jobs_run INTEGER NOT NULL DEFAULT 0,
    UNIQUE (task, version)
);
CREATE TABLE IF NOT EXISTS blobs (
    sha256 TEXT PRIMARY KEY,
    bytes BLOB NOT NULL
);
CREATE TABLE IF NOT EXISTS assets (
    owner TEXT NOT NULL,
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL REFERENCES blobs (sha256),
    PRIMARY KEY (owner, path)
);
CREATE TABLE IF NOT EXISTS jobs (
    build TEXT NOT NULL,
    job TEXT NOT NULL,
    output TEXT NOT NULL,
    report TEXT NOT NULL,
    reused INTEGER NOT NULL,
    PRIMARY KEY (build, job)
);
CREATE INDEX IF NOT EXISTS jobs_by_id ON jobs (job);
CREATE TABLE IF NOT EXISTS events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    build TEXT,
    at_ms INTEGER NOT NULL,
    kind TEXT NOT NULL,
    message TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS events_by_build ON events (build, seq);
CREATE TABLE IF NOT EXISTS workers (
    name TEXT NOT NULL,
    host TEXT NOT NULL,
    slots INTEGER NOT NULL,
    first_seen_ms INTEGER NOT NULL,
    last_seen_ms INTEGER NOT NULL,
    jobs_done INTEGER NOT NULL,
    demos_done INTEGER NOT NULL,
    PRIMARY KEY (name, host)
);
CREATE TABLE IF NOT EXISTS schedules (
    name TEXT PRIMARY KEY,
    cron TEXT NOT NULL,
    timezone TEXT NOT NULL,
    job_name TEXT NOT NULL,
    job_text TEXT NOT NULL,
    priority INTEGER NOT NULL,
    created_ms INTEGER NOT NULL,
    last_fired_ms INTEGER,
    owner TEXT NOT NULL DEFAULT ''
);
"#;

/// One build's row.
#[derive(Clone, Debug, PartialEq)]
pub struct BuildRow {
    /// `<task>-v<version>`.
    pub id: BuildId,
    /// Submission order.
    pub seq: i64,
    /// The task.
    pub task: String,
    /// Its dataset version.
    pub version: u32,
    /// The job file's name.
    pub job_name: String,
    /// The effective job file text.
    pub job_text: String,
    /// Share of the workers.
    pub priority: u32,
    /// `submit` or `schedule <name>`.
    pub origin: String,
    /// Where it is in its life (stored as its name).
    pub state: BuildState,
    /// Its version's folder.
    pub dir: PathBuf,
    /// Milliseconds since the Unix epoch.
    pub submitted_ms: u64,
    /// When it ended.
    pub finished_ms: Option<u64>,
    /// Jobs in all (0 until prepared).
    pub jobs: u64,
    /// Demos in all.
    pub demos: u64,
    /// Why it failed.
    pub error: Option<String>,
}

/// A worker's row.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkerRow {
    /// Its name.
    pub name: String,
    /// Its host.
    pub host: String,
    /// Its slots.
    pub slots: u32,
    /// First hello.
    pub first_seen_ms: u64,
    /// Last message.
    pub last_seen_ms: u64,
    /// Jobs finished.
    pub jobs_done: u64,
    /// Demos recorded.
    pub demos_done: u64,
}

/// A schedule's row.
#[derive(Clone, Debug, PartialEq)]
pub struct ScheduleRow {
    /// Its name (the task's).
    pub name: String,
    /// The cron expression.
    pub cron: String,
    /// Its time zone.
    pub timezone: String,
    /// The job file's name.
    pub job_name: String,
    /// The effective job file text.
    pub job_text: String,
    /// Priority of its builds.
    pub priority: u32,
    /// When it was added.
    pub created_ms: u64,
    /// When it last fired.
    pub last_fired_ms: Option<u64>,
    /// Who added it (empty: a store older than owners).
    pub owner: String,
}

/// A committed job's row, as this build (or an earlier one) recorded it.
#[derive(Clone, Debug)]
pub struct JobRow {
    /// The job.
    pub job: JobId,
    /// Its output path inside the build's folder.
    pub output: String,
    /// Its report.
    pub report: JobReport,
    /// Whether it was linked from an earlier version instead of run.
    pub reused: bool,
}

/// A connection to the store.
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

/// Milliseconds since the Unix epoch, now.
pub fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

impl Store {
    /// Opens (or creates) the store in `state_dir`.
    pub fn open(state_dir: &Path) -> anyhow::Result<Store> {
        std::fs::create_dir_all(state_dir)
            .with_context(|| format!("cannot create --state {}", state_dir.display()))?;
        // SQLite says only "unable to open database file (code 14)" when it
        // cannot write its journal beside the store: say which folder and why.
        tempfile::tempfile_in(state_dir).map_err(|e| {
            anyhow::anyhow!(
                "--state {} is not writable ({e}); the service keeps its store there: give a folder this user can write to",
                state_dir.display()
            )
        })?;
        let path = state_dir.join("leap.sqlite");
        let store = Store::connect(&path)?;
        store
            .conn
            .execute_batch(SCHEMA)
            .with_context(|| format!("cannot set up {}", path.display()))?;
        store
            .migrate()
            .with_context(|| format!("cannot update {}", path.display()))?;
        Ok(store)
    }

    /// Columns added since a store was first made (an older service's state).
    fn migrate(&self) -> anyhow::Result<()> {
        let has_owner: bool = self.conn.query_row(
            "SELECT COUNT(*) > 0 FROM pragma_table_info('schedules') WHERE name = 'owner'",
            [],
            |r| r.get(0),
        )?;
        if !has_owner {
            self.conn.execute(
                "ALTER TABLE schedules ADD COLUMN owner TEXT NOT NULL DEFAULT ''",
                [],
            )?;
        }
        // Committed-job counts kept per build (status read them with a scan
        // of every job row, which slowed dispatch under polling clients).
        let has_counts: bool = self.conn.query_row(
            "SELECT COUNT(*) > 0 FROM pragma_table_info('builds') WHERE name = 'jobs_run'",
            [],
            |r| r.get(0),
        )?;
        if !has_counts {
            self.conn.execute_batch(
                "ALTER TABLE builds ADD COLUMN jobs_reused INTEGER NOT NULL DEFAULT 0;
                 ALTER TABLE builds ADD COLUMN jobs_run INTEGER NOT NULL DEFAULT 0;
                 UPDATE builds SET
                   jobs_reused = (SELECT COALESCE(SUM(reused), 0) FROM jobs WHERE jobs.build = builds.id),
                   jobs_run = (SELECT COALESCE(SUM(1 - reused), 0) FROM jobs WHERE jobs.build = builds.id);",
            )?;
        }
        Ok(())
    }

    /// Another connection to the same store (for a committer thread).
    pub fn reopen(&self) -> anyhow::Result<Store> {
        Store::connect(&self.path)
    }

    fn connect(path: &Path) -> anyhow::Result<Store> {
        let conn = Connection::open(path)
            .with_context(|| format!("cannot open the state store {}", path.display()))?;
        // WAL: readers never block the writer; NORMAL sync survives a killed
        // process (what a SIGKILL test checks), and a power cut only loses
        // rows whose jobs then run again.
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.busy_timeout(Duration::from_secs(30))?;
        Ok(Store {
            conn,
            path: path.to_path_buf(),
        })
    }

    /// The next dataset version of `task`: one more than any recorded.
    pub fn next_version(&self, task: &str) -> anyhow::Result<u32> {
        let max: Option<u32> = self.conn.query_row(
            "SELECT MAX(version) FROM builds WHERE task = ?1",
            params![task],
            |r| r.get(0),
        )?;
        Ok(max.unwrap_or(0) + 1)
    }

    /// Records a new build with its assets (one transaction); its `seq` is assigned.
    pub fn insert_build(&mut self, build: &BuildRow, assets: &[Asset]) -> anyhow::Result<i64> {
        let tx = self.conn.transaction()?;
        let seq: i64 = tx.query_row("SELECT COALESCE(MAX(seq), 0) + 1 FROM builds", [], |r| {
            r.get(0)
        })?;
        tx.execute(
            "INSERT INTO builds (id, seq, task, version, job_name, job_text, priority, origin, state, dir, submitted_ms)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            params![
                build.id.as_str(),
                seq,
                build.task,
                build.version,
                build.job_name,
                build.job_text,
                build.priority,
                build.origin,
                build.state.name(),
                build.dir.to_string_lossy(),
                build.submitted_ms as i64,
            ],
        )?;
        put_assets(&tx, &format!("build:{}", build.id), assets)?;
        tx.commit()?;
        Ok(seq)
    }

    /// Every build, oldest first.
    pub fn builds(&self) -> anyhow::Result<Vec<BuildRow>> {
        let mut stmt = self.conn.prepare(
            "SELECT id, seq, task, version, job_name, job_text, priority, origin, state, dir,
                    submitted_ms, finished_ms, jobs, demos, error FROM builds ORDER BY seq",
        )?;
        let rows = stmt.query_map([], |r| {
            Ok(BuildRow {
                id: BuildId::named(&r.get::<_, String>(0)?),
                seq: r.get(1)?,
                task: r.get(2)?,
                version: r.get(3)?,
                job_name: r.get(4)?,
                job_text: r.get(5)?,
                priority: r.get(6)?,
                origin: r.get(7)?,
                state: {
                    let name: String = r.get(8)?;
                    BuildState::parse(&name).ok_or_else(|| {
                        rusqlite::Error::FromSqlConversionFailure(
                            8,
                            rusqlite::types::Type::Text,
                            format!("an unknown build state {name:?} in the store").into(),
                        )
                    })?
                },
                dir: PathBuf::from(r.get::<_, String>(9)?),
                submitted_ms: r.get::<_, i64>(10)? as u64,
                finished_ms: r.get::<_, Option<i64>>(11)?.map(|v| v as u64),
                jobs: r.get::<_, i64>(12)? as u64,
                demos: r.get::<_, i64>(13)? as u64,
                error: r.get(14)?,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// A build's assets.
    pub fn build_assets(&self, build: &str) -> anyhow::Result<Vec<Asset>> {
        assets(&self.conn, &format!("build:{build}"))
    }

    /// A build's size, once prepared.
    pub fn set_build_size(&self, build: &str, jobs: u64, demos: u64) -> anyhow::Result<()> {
        self.conn.execute(
            "UPDATE builds SET jobs = ?2, demos = ?3 WHERE id = ?1",
            params![build, jobs as i64, demos as i64],
        )?;
        Ok(())
    }

    /// A build's state; an ended one gets its end time and error.
    pub fn set_build_state(
        &self,
        build: &str,
        state: BuildState,
        error: Option<&str>,
    ) -> anyhow::Result<()> {
        let (ended, state) = (state.has_ended(), state.name());
        self.conn.execute(
            "UPDATE builds SET state = ?2, error = ?3, finished_ms = CASE WHEN ?4 THEN ?5 ELSE NULL END WHERE id = ?1",
            params![build, state, error, ended, now_ms() as i64],
        )?;
        Ok(())
    }

    /// Ended versions of `task` from `origin` (one submitter, or one
    /// schedule of one owner) older than that origin's `keep` newest done
    /// ones (what `[schedule] keep_last` deletes), oldest first: (build,
    /// folder). Versions others built are never among them.
    pub fn beyond_the_last(
        &self,
        task: &str,
        origin: &str,
        keep: u32,
    ) -> anyhow::Result<Vec<(BuildId, PathBuf)>> {
        let mut stmt = self.conn.prepare(
            "SELECT id, dir FROM builds WHERE task = ?1 AND origin = ?3
               AND state IN ('done', 'failed', 'cancelled')
               AND version < (SELECT version FROM builds WHERE task = ?1 AND origin = ?3 AND state = 'done'
                              ORDER BY version DESC LIMIT 1 OFFSET ?2)
             ORDER BY version",
        )?;
        let rows = stmt.query_map(params![task, i64::from(keep.max(1)) - 1, origin], |r| {
            Ok((
                BuildId::named(&r.get::<_, String>(0)?),
                PathBuf::from(r.get::<_, String>(1)?),
            ))
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Where `build` came from (`submit by ...`, `schedule ... of ...`).
    pub fn origin(&self, build: &str) -> anyhow::Result<String> {
        Ok(self.conn.query_row(
            "SELECT origin FROM builds WHERE id = ?1",
            params![build],
            |r| r.get(0),
        )?)
    }

    /// An ended build whose folder is deleted; its end time stays.
    pub fn set_removed(&self, build: &str) -> anyhow::Result<()> {
        self.conn.execute(
            "UPDATE builds SET state = ?2 WHERE id = ?1",
            params![build, BuildState::Removed.name()],
        )?;
        Ok(())
    }

    /// Records committed jobs of `build`, in one transaction.
    pub fn append_jobs(&mut self, build: &str, rows: &[JobRow]) -> anyhow::Result<()> {
        if rows.is_empty() {
            return Ok(());
        }
        let tx = self.conn.transaction()?;
        // (reused, run) added; a job recorded again keeps its last report.
        let mut added = [0i64; 2];
        {
            let mut insert = tx.prepare_cached(
                "INSERT OR IGNORE INTO jobs (build, job, output, report, reused) VALUES (?1, ?2, ?3, ?4, ?5)",
            )?;
            let mut was =
                tx.prepare_cached("SELECT reused FROM jobs WHERE build = ?1 AND job = ?2")?;
            let mut update = tx.prepare_cached(
                "UPDATE jobs SET output = ?3, report = ?4, reused = ?5 WHERE build = ?1 AND job = ?2",
            )?;
            for row in rows {
                let report = serde_json::to_string(&row.report)?;
                let values = params![build, row.job.0, row.output, report, row.reused];
                if insert.execute(values)? == 0 {
                    let before: bool = was.query_row(params![build, row.job.0], |r| r.get(0))?;
                    added[usize::from(!before)] -= 1;
                    update.execute(values)?;
                }
                added[usize::from(!row.reused)] += 1;
            }
        }
        tx.execute(
            "UPDATE builds SET jobs_reused = jobs_reused + ?2, jobs_run = jobs_run + ?3 WHERE id = ?1",
            params![build, added[0], added[1]],
        )?;
        tx.commit()?;
        Ok(())
    }

    /// The jobs `build` committed.
    pub fn jobs_of(&self, build: &str) -> anyhow::Result<HashMap<JobId, JobRow>> {
        let mut stmt = self
            .conn
            .prepare("SELECT job, output, report, reused FROM jobs WHERE build = ?1")?;
        let rows = stmt.query_map(params![build], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, bool>(3)?,
            ))
        })?;
        let mut out = HashMap::new();
        for row in rows {
            let (job, output, report, reused) = row?;
            let report: JobReport = serde_json::from_str(&report)
                .with_context(|| format!("a damaged report of job {job} in the store"))?;
            let job = JobId(job);
            out.insert(
                job.clone(),
                JobRow {
                    job,
                    output,
                    report,
                    reused,
                },
            );
        }
        Ok(out)
    }

    /// Where other builds committed job `job`: (their folder, the row), newest first.
    pub fn outputs_of(&self, job: &JobId, except: &str) -> anyhow::Result<Vec<(PathBuf, JobRow)>> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT b.dir, j.output, j.report FROM jobs j JOIN builds b ON b.id = j.build
             WHERE j.job = ?1 AND j.build != ?2 ORDER BY b.seq DESC LIMIT 4",
        )?;
        let rows = stmt.query_map(params![job.0, except], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
            ))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (dir, output, report) = row?;
            if let Ok(report) = serde_json::from_str(&report) {
                out.push((
                    PathBuf::from(dir),
                    JobRow {
                        job: job.clone(),
                        output,
                        report,
                        reused: false,
                    },
                ));
            }
        }
        Ok(out)
    }

    /// (reused, run) jobs of every build that committed any, in one query
    /// (`status` and the page ask for all builds at once, twice a second).
    pub fn job_counts(&self) -> anyhow::Result<HashMap<String, (u64, u64)>> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT id, jobs_reused, jobs_run FROM builds WHERE jobs_reused + jobs_run > 0",
        )?;
        let rows = stmt.query_map([], |r| {
            Ok((
                r.get::<_, String>(0)?,
                (r.get::<_, i64>(1)? as u64, r.get::<_, i64>(2)? as u64),
            ))
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Records an event (of a build, or of the service when `build` is `None`).
    pub fn event(&self, build: Option<&str>, kind: EventKind, message: &str) -> anyhow::Result<()> {
        self.conn.execute(
            "INSERT INTO events (build, at_ms, kind, message) VALUES (?1, ?2, ?3, ?4)",
            params![build, now_ms() as i64, kind.name(), message],
        )?;
        Ok(())
    }

    /// A build's events, oldest first.
    pub fn events(&self, build: &str) -> anyhow::Result<Vec<Event>> {
        let mut stmt = self
            .conn
            .prepare("SELECT at_ms, kind, message FROM events WHERE build = ?1 ORDER BY seq")?;
        let rows = stmt.query_map(params![build], |r| {
            Ok(Event {
                at_ms: r.get::<_, i64>(0)? as u64,
                kind: r.get(1)?,
                message: r.get(2)?,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Records workers' state (one transaction).
    pub fn put_workers(&mut self, workers: &[WorkerRow]) -> anyhow::Result<()> {
        let tx = self.conn.transaction()?;
        {
            let mut stmt = tx.prepare_cached(
                "INSERT INTO workers (name, host, slots, first_seen_ms, last_seen_ms, jobs_done, demos_done)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
                 ON CONFLICT (name, host) DO UPDATE SET slots = ?3, last_seen_ms = ?5, jobs_done = ?6, demos_done = ?7",
            )?;
            for w in workers {
                stmt.execute(params![
                    w.name,
                    w.host,
                    w.slots,
                    w.first_seen_ms as i64,
                    w.last_seen_ms as i64,
                    w.jobs_done as i64,
                    w.demos_done as i64
                ])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Every worker seen.
    pub fn workers(&self) -> anyhow::Result<Vec<WorkerRow>> {
        let mut stmt = self.conn.prepare(
            "SELECT name, host, slots, first_seen_ms, last_seen_ms, jobs_done, demos_done FROM workers ORDER BY name, host",
        )?;
        let rows = stmt.query_map([], |r| {
            Ok(WorkerRow {
                name: r.get(0)?,
                host: r.get(1)?,
                slots: r.get(2)?,
                first_seen_ms: r.get::<_, i64>(3)? as u64,
                last_seen_ms: r.get::<_, i64>(4)? as u64,
                jobs_done: r.get::<_, i64>(5)? as u64,
                demos_done: r.get::<_, i64>(6)? as u64,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Adds or replaces a schedule with its assets.
    pub fn put_schedule(&mut self, s: &ScheduleRow, assets: &[Asset]) -> anyhow::Result<()> {
        let tx = self.conn.transaction()?;
        tx.execute(
            "INSERT OR REPLACE INTO schedules (name, cron, timezone, job_name, job_text, priority, created_ms, last_fired_ms, owner)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            params![
                s.name,
                s.cron,
                s.timezone,
                s.job_name,
                s.job_text,
                s.priority,
                s.created_ms as i64,
                s.last_fired_ms.map(|v| v as i64),
                s.owner
            ],
        )?;
        let owner = format!("schedule:{}", s.name);
        tx.execute("DELETE FROM assets WHERE owner = ?1", params![owner])?;
        put_assets(&tx, &owner, assets)?;
        tx.commit()?;
        Ok(())
    }

    /// Every schedule, by name.
    pub fn schedules(&self) -> anyhow::Result<Vec<ScheduleRow>> {
        let mut stmt = self.conn.prepare(
            "SELECT name, cron, timezone, job_name, job_text, priority, created_ms, last_fired_ms, owner FROM schedules ORDER BY name",
        )?;
        let rows = stmt.query_map([], |r| {
            Ok(ScheduleRow {
                name: r.get(0)?,
                cron: r.get(1)?,
                timezone: r.get(2)?,
                job_name: r.get(3)?,
                job_text: r.get(4)?,
                priority: r.get(5)?,
                created_ms: r.get::<_, i64>(6)? as u64,
                last_fired_ms: r.get::<_, Option<i64>>(7)?.map(|v| v as u64),
                owner: r.get(8)?,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// A schedule's assets.
    pub fn schedule_assets(&self, name: &str) -> anyhow::Result<Vec<Asset>> {
        assets(&self.conn, &format!("schedule:{name}"))
    }

    /// Records that a schedule fired at `at_ms`.
    pub fn schedule_fired(&self, name: &str, at_ms: u64) -> anyhow::Result<()> {
        self.conn.execute(
            "UPDATE schedules SET last_fired_ms = ?2 WHERE name = ?1",
            params![name, at_ms as i64],
        )?;
        Ok(())
    }

    /// Forgets a schedule; whether it existed.
    pub fn remove_schedule(&mut self, name: &str) -> anyhow::Result<bool> {
        let tx = self.conn.transaction()?;
        let n = tx.execute("DELETE FROM schedules WHERE name = ?1", params![name])?;
        tx.execute(
            "DELETE FROM assets WHERE owner = ?1",
            params![format!("schedule:{name}")],
        )?;
        tx.commit()?;
        Ok(n > 0)
    }

    /// The id of the newest done build of `task`, if any.
    pub fn latest_done(&self, task: &str) -> anyhow::Result<Option<(String, u32)>> {
        Ok(self
            .conn
            .query_row(
                "SELECT id, version FROM builds WHERE task = ?1 AND state = 'done' ORDER BY version DESC LIMIT 1",
                params![task],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?)
    }
}

fn put_assets(tx: &rusqlite::Transaction<'_>, owner: &str, assets: &[Asset]) -> anyhow::Result<()> {
    for a in assets {
        let sha = leap_dataset::shard::sha256_hex(&a.bytes);
        tx.execute(
            "INSERT OR IGNORE INTO blobs (sha256, bytes) VALUES (?1, ?2)",
            params![sha, a.bytes],
        )?;
        tx.execute(
            "INSERT OR REPLACE INTO assets (owner, path, sha256) VALUES (?1, ?2, ?3)",
            params![owner, a.path, sha],
        )?;
    }
    Ok(())
}

fn assets(conn: &Connection, owner: &str) -> anyhow::Result<Vec<Asset>> {
    let mut stmt = conn.prepare(
        "SELECT a.path, b.bytes FROM assets a JOIN blobs b ON b.sha256 = a.sha256 WHERE a.owner = ?1 ORDER BY a.path",
    )?;
    let rows = stmt.query_map(params![owner], |r| {
        Ok(Asset {
            path: r.get(0)?,
            bytes: r.get(1)?,
        })
    })?;
    Ok(rows.collect::<Result<_, _>>()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build(id: &str, task: &str, version: u32) -> BuildRow {
        BuildRow {
            id: BuildId::named(id),
            seq: 0,
            task: task.into(),
            version,
            job_name: "river.toml".into(),
            job_text: "[task]".into(),
            priority: 1,
            origin: "submit".into(),
            state: BuildState::Running,
            dir: PathBuf::from(format!("/data/{task}/v{version}")),
            submitted_ms: 1,
            finished_ms: None,
            jobs: 0,
            demos: 0,
            error: None,
        }
    }

    /// Status reads each build's committed-job counts from its row; they
    /// follow every append, a job recorded again counting once.
    #[test]
    fn job_counts_follow_appends_and_count_a_job_once() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut store = Store::open(dir.path()).expect("opens");
        store
            .insert_build(&build("river-v1", "river", 1), &[])
            .expect("inserts");
        let row = |job: &str, reused: bool| JobRow {
            job: JobId(job.into()),
            output: format!("data/{job}.parquet"),
            report: JobReport::empty(&JobId(job.into())),
            reused,
        };
        store
            .append_jobs("river-v1", &[row("a", true), row("b", false)])
            .expect("appends");
        assert_eq!(store.job_counts().expect("counts")["river-v1"], (1, 1));
        // Recorded again (a restart), once run instead of reused.
        store
            .append_jobs("river-v1", &[row("a", false), row("c", false)])
            .expect("appends");
        assert_eq!(store.job_counts().expect("counts")["river-v1"], (0, 3));
        assert_eq!(store.jobs_of("river-v1").expect("jobs").len(), 3);
    }

    #[test]
    fn a_store_from_before_schedule_owners_gains_the_column() {
        let dir = tempfile::tempdir().expect("temp dir");
        {
            let conn = Connection::open(dir.path().join("leap.sqlite")).expect("opens");
            conn.execute_batch(
                "CREATE TABLE schedules (name TEXT PRIMARY KEY, cron TEXT NOT NULL, timezone TEXT NOT NULL,
                 job_name TEXT NOT NULL, job_text TEXT NOT NULL, priority INTEGER NOT NULL,
                 created_ms INTEGER NOT NULL, last_fired_ms INTEGER);
                 INSERT INTO schedules VALUES ('river', '0 2 * * *', 'UTC', 'river.toml', '', 1, 5, NULL);",
            )
            .expect("an old store");
        }
        let store = Store::open(dir.path()).expect("migrates");
        let rows = store.schedules().expect("schedules");
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].owner, "");
        assert!(
            Store::open(dir.path()).is_ok(),
            "a second open migrates nothing"
        );
    }

    #[test]
    fn builds_jobs_events_and_schedules_survive_reopening() {
        let dir = tempfile::tempdir().expect("temp dir");
        let asset = Asset {
            path: "ur5.urdf".into(),
            bytes: b"<robot/>".to_vec(),
        };
        {
            let mut store = Store::open(dir.path()).expect("opens");
            assert_eq!(store.next_version("river").expect("version"), 1);
            store
                .insert_build(&build("river-v1", "river", 1), std::slice::from_ref(&asset))
                .expect("inserts");
            assert_eq!(store.next_version("river").expect("version"), 2);
            let report = JobReport::empty(&JobId("j1".into()));
            store
                .append_jobs(
                    "river-v1",
                    &[JobRow {
                        job: JobId("j1".into()),
                        output: "data/x.parquet".into(),
                        report,
                        reused: false,
                    }],
                )
                .expect("appends");
            store
                .event(Some("river-v1"), EventKind::Submitted, "hello")
                .expect("event");
            store
                .set_build_state("river-v1", BuildState::Done, None)
                .expect("state");
            store
                .put_schedule(
                    &ScheduleRow {
                        name: "river".into(),
                        cron: "0 2 * * *".into(),
                        timezone: "UTC".into(),
                        job_name: "river.toml".into(),
                        job_text: "[task]".into(),
                        priority: 1,
                        created_ms: 5,
                        last_fired_ms: None,
                        owner: "alice".into(),
                    },
                    std::slice::from_ref(&asset),
                )
                .expect("schedule");
        }
        let mut store = Store::open(dir.path()).expect("reopens");
        let builds = store.builds().expect("builds");
        assert_eq!(builds.len(), 1);
        assert_eq!(builds[0].state, BuildState::Done);
        assert!(builds[0].finished_ms.is_some());
        assert_eq!(
            store.build_assets("river-v1").expect("assets"),
            std::slice::from_ref(&asset)
        );
        assert_eq!(store.jobs_of("river-v1").expect("jobs").len(), 1);
        assert_eq!(store.job_counts().expect("counts")["river-v1"], (0, 1));
        let found = store
            .outputs_of(&JobId("j1".into()), "river-v2")
            .expect("outputs");
        assert_eq!(found[0].0, PathBuf::from("/data/river/v1"));
        assert!(
            store
                .outputs_of(&JobId("j1".into()), "river-v1")
                .expect("outputs")
                .is_empty()
        );
        assert_eq!(
            store.events("river-v1").expect("events")[0].kind,
            "submitted"
        );
        assert_eq!(store.schedule_assets("river").expect("assets"), [asset]);
        assert_eq!(
            store.latest_done("river").expect("latest"),
            Some(("river-v1".into(), 1))
        );
        assert!(store.remove_schedule("river").expect("removes"));
        assert!(store.schedules().expect("list").is_empty());
    }
}
