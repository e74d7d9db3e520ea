//! The scene check's part that needs physics, run by the `worker` program
//! (`worker settle -`): the coordinator does not link the simulator, since
//! its workers are processes of their own. The worker leaves a scene of each
//! state that puts an entity somewhere new alone and answers with what does
//! not come to rest where it is placed; [`super::check::scene`] judges that
//! with what the check found without physics.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::Context;
use leap_common::job_file::JobFile;
use leap_protocol::messages::{Asset, SceneFiles};
use leap_scene::assets::AssetSource;
use leap_scene::check::Problem;

use crate::pipeline::local_workers::worker_program;

/// How long the worker may take: at most 64 scenes of 2 s of physics each,
/// seconds even for a large scene of meshes.
pub const TIMEOUT: Duration = Duration::from_secs(300);

/// What the worker program found.
pub enum Settled {
    /// Its problems (none: every entity comes to rest).
    Checked(Vec<Problem>),
    /// There is no worker program on this host (a coordinator whose workers
    /// all run elsewhere): nothing was checked.
    NoWorker(PathBuf),
}

/// Has the worker program settle the scenes of `job`, its assets read from
/// `source`.
pub fn settle(job: &JobFile, source: &AssetSource) -> anyhow::Result<Settled> {
    let program = worker_program()?;
    let assets = leap_scene::assets::read_assets_in(job, source)?
        .into_iter()
        .map(|(path, bytes)| Asset { path, bytes })
        .collect();
    let job_name = job.path.file_name().map_or_else(
        || job.path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let input = leap_protocol::codec::encode(&SceneFiles {
        job_name,
        job_text: job.text.clone(),
        assets,
    });
    let mut child = match Command::new(&program)
        .args(["settle", "-", "--json"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(child) => child,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Settled::NoWorker(program));
        }
        Err(e) => {
            return Err(e).with_context(|| {
                format!(
                    "cannot start {} to check that the scene comes to rest (set LEAP_WORKER to the `worker` program)",
                    program.display()
                )
            });
        }
    };
    // Each pipe on a thread of its own: the worker reads all its input
    // before it writes, and a full pipe must never stop either side.
    let mut stdin = child.stdin.take().context("the worker's standard input")?;
    let writer = named("settle-input", move || stdin.write_all(&input))?;
    let mut stderr = child.stderr.take().context("the worker's standard error")?;
    let errors = named("settle-errors", move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    })?;
    let mut stdout = child
        .stdout
        .take()
        .context("the worker's standard output")?;
    let (answered, answer) = std::sync::mpsc::channel();
    named("settle-answer", move || {
        let mut bytes = Vec::new();
        let read = stdout.read_to_end(&mut bytes).map(|_| bytes);
        let _ = answered.send(read);
    })?;
    // Standard output closes when the worker exits.
    let Ok(read) = answer.recv_timeout(TIMEOUT) else {
        let _ = child.kill();
        let _ = child.wait();
        anyhow::bail!(
            "the check that the scene comes to rest (`{} settle`) did not finish within {} s",
            program.display(),
            TIMEOUT.as_secs()
        );
    };
    let status = child.wait().context("cannot wait for the worker program")?;
    let stderr = errors.join().unwrap_or_default();
    // A worker that failed may not have read its input: its own error says why.
    let wrote = writer.join();
    if !status.success() {
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
        anyhow::bail!(
            "the check that the scene comes to rest failed in `{} settle`: {}",
            program.display(),
            last.unwrap_or("it failed without a message")
                .trim_start_matches("error: ")
        );
    }
    if let Ok(Err(e)) = wrote {
        return Err(e).context("cannot hand the scene to the worker program");
    }
    let bytes = read.context("cannot read the worker program's answer")?;
    let problems = serde_json::from_slice(&bytes)
        .context("the worker program's answer to the settling check is not its JSON")?;
    Ok(Settled::Checked(problems))
}

/// A thread named for the pipe it serves.
fn named<T: Send + 'static>(
    name: &str,
    work: impl FnOnce() -> T + Send + 'static,
) -> anyhow::Result<std::thread::JoinHandle<T>> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(work)
        .with_context(|| format!("cannot start the {name} thread"))
}
