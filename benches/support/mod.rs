//! What the build benchmarks share: a build's jobs run in this process on
//! threads through `run_job` (the thread executor), outputs written to a folder.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use leap_common::job_file::JobFile;
use leap_common::jobs::{Job, JobKind};
use leap_sim::profile;
use leap_sim::runner::Simulator;
use leap_worker::run_job::{JobContext, run_job};

/// The repository root (job files are named relative to it).
pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Starts `serve` (a `coordinator serve` command line) with its stderr piped,
/// waits for its `serving:` line, and keeps reading its log meanwhile (so it
/// never blocks on a full pipe); the lines after `serving:` collect in the log.
pub fn serving(
    serve: &mut std::process::Command,
) -> (std::process::Child, Arc<Mutex<Vec<String>>>) {
    use std::io::BufRead;
    let mut child = serve
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("serve starts");
    let stderr = child.stderr.take().expect("piped");
    let mut lines = std::io::BufReader::new(stderr).lines();
    for line in lines.by_ref() {
        if line.expect("stderr").contains("serving:") {
            break;
        }
    }
    let log = Arc::new(Mutex::new(Vec::new()));
    let kept = log.clone();
    std::thread::Builder::new()
        .name("serve-log".into())
        .spawn(move || {
            for l in lines.map_while(Result::ok) {
                if let Ok(mut v) = kept.lock() {
                    v.push(l);
                }
            }
        })
        .expect("a thread");
    (child, log)
}

/// `coordinator submit JOB --json --workers N [--set S]... --out DIR`; its JSON summary.
pub fn submit(job: &str, workers: usize, sets: &[String], dir: &Path) -> serde_json::Value {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_coordinator"));
    cmd.args(["submit", job, "--json", "--workers"])
        .arg(workers.to_string());
    for s in sets {
        cmd.args(["--set", s]);
    }
    let out = cmd
        .arg("--out")
        .arg(dir)
        .current_dir(repo())
        .output()
        .expect("coordinator runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

/// Outputs of finished jobs by path, the inputs of later ones.
pub type Outputs = Mutex<HashMap<String, Arc<Vec<u8>>>>;

/// The jobs of one stage (stage 1: the seeds' walks; stage 2: the shards).
pub fn stage(jobs: &[Job], stage1: bool) -> Vec<&Job> {
    jobs.iter()
        .filter(|j| matches!(j.kind, JobKind::StateConfigs { .. }) == stage1)
        .collect()
}

/// Runs `batch` on `threads` threads, writing outputs under `dir`; with
/// `timed`, returns the time per [`profile::Stage`] summed over the threads.
pub fn run_stage(
    sim: &Simulator,
    job: &JobFile,
    batch: &[&Job],
    threads: usize,
    dir: &Path,
    outputs: &Outputs,
    timed: bool,
) -> [Duration; 7] {
    let tasks = leap_dataset::lerobot::tasks(&sim.machine);
    let next = AtomicUsize::new(0);
    let totals = Mutex::new([Duration::ZERO; 7]);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                profile::enable(timed);
                let on_demo = || {};
                let ctx = JobContext {
                    sim,
                    spec: &job.spec.dataset,
                    tasks: &tasks,
                    on_demo: &on_demo,
                    abandoned: &|| false,
                };
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(j) = batch.get(i) else { break };
                    let inputs = |path: &str| {
                        outputs
                            .lock()
                            .map_err(|_| anyhow::anyhow!("poisoned"))?
                            .get(path)
                            .cloned()
                            .ok_or_else(|| anyhow::anyhow!("no {path}"))
                    };
                    let out = run_job(&ctx, j, &inputs).expect("the job runs");
                    leap_dataset::atomic::write(&dir.join(&j.output), &out.bytes).expect("writes");
                    outputs
                        .lock()
                        .expect("outputs")
                        .insert(j.output.clone(), Arc::new(out.bytes));
                }
                let mine = profile::take();
                let mut totals = totals.lock().expect("totals");
                for (t, d) in totals.iter_mut().zip(mine) {
                    *t += d;
                }
                profile::enable(false);
            });
        }
    });
    totals.into_inner().expect("totals")
}

/// Runs every job (stage 1, then stage 2) on `threads` threads in this process.
pub fn thread_build(sim: &Simulator, job: &JobFile, jobs: &[Job], threads: usize, dir: &Path) {
    let outputs = Outputs::default();
    for stage1 in [true, false] {
        run_stage(
            sim,
            job,
            &stage(jobs, stage1),
            threads,
            dir,
            &outputs,
            false,
        );
    }
}
