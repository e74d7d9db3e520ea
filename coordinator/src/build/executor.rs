//! Where jobs run. [`Executor`] is the one interface; [`LocalExecutor`] runs them
//! on threads of this process (the embedded default). The Zenoh executor of the
//! distribution issue implements the same trait.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use anyhow::Context;
use leap_common::jobs::Job;
use leap_worker::run_job::{JobContext, JobReport, run_job};

/// Runs independent jobs and hands each report to `done` as it finishes.
pub trait Executor {
    /// Runs `jobs` (whose inputs are all done); calls `done` once per job, on the
    /// calling thread, in completion order.
    fn run(
        &self,
        ctx: &JobContext<'_>,
        jobs: &[Job],
        done: &mut dyn FnMut(&Job, JobReport) -> anyhow::Result<()>,
    ) -> anyhow::Result<()>;
}

/// Threads in this process.
pub struct LocalExecutor {
    /// Worker threads.
    pub workers: usize,
}

impl Executor for LocalExecutor {
    fn run(
        &self,
        ctx: &JobContext<'_>,
        jobs: &[Job],
        done: &mut dyn FnMut(&Job, JobReport) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let next = AtomicUsize::new(0);
        // Bounded: a worker waits rather than piling reports up.
        let (tx, rx) =
            mpsc::sync_channel::<(usize, anyhow::Result<JobReport>)>(self.workers.max(1));
        std::thread::scope(|scope| -> anyhow::Result<()> {
            for w in 0..self.workers.max(1).min(jobs.len().max(1)) {
                let tx = tx.clone();
                let next = &next;
                std::thread::Builder::new()
                    .name(format!("leap-worker-{w}"))
                    .spawn_scoped(scope, move || {
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            let Some(job) = jobs.get(i) else { break };
                            let _span =
                                tracing::debug_span!("job", job_id = %job.id, worker_id = w)
                                    .entered();
                            // A panic in one job (physics, a bug) fails the build with
                            // a message instead of tearing the process down mid-write.
                            let result =
                                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                    run_job(ctx, job)
                                }))
                                .unwrap_or_else(|panic| {
                                    let what = panic
                                        .downcast_ref::<&str>()
                                        .map(|s| s.to_string())
                                        .or_else(|| panic.downcast_ref::<String>().cloned())
                                        .unwrap_or_else(|| "a panic".into());
                                    Err(anyhow::anyhow!("the job panicked: {what}"))
                                })
                                .with_context(|| format!("job {} ({})", job.id, job.output));
                            if tx.send((i, result)).is_err() {
                                break;
                            }
                        }
                    })
                    .context("cannot start a worker thread")?;
            }
            drop(tx);
            let mut first_error = None;
            for (i, result) in rx {
                match result {
                    Ok(report) => {
                        if let Err(e) = done(&jobs[i], report) {
                            first_error.get_or_insert(e);
                        }
                    }
                    Err(e) => {
                        // Stop handing out work; finish what is running.
                        next.store(jobs.len(), Ordering::Relaxed);
                        first_error.get_or_insert(e);
                    }
                }
            }
            first_error.map_or(Ok(()), Err)
        })
    }
}
