//! The scene check's part that needs physics, run by the `worker` program
//! (`worker settle -`): the coordinator does not link the simulator, since
//! its workers are processes of their own. The worker leaves a scene of each
//! state that puts an entity somewhere new alone and answers with what does
//! not come to rest where it is placed; [`super::check::scene`] judges that
//! with what the check found without physics.

use std::borrow::Cow;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use anyhow::Context;
use leap_common::job_file::JobFile;
use leap_protocol::messages::{Asset, SceneFiles};
use leap_scene::assets::AssetSource;
use leap_scene::check::Problem;

use crate::pipeline::local_workers::worker_program;
use crate::pipeline::worker_call::{self, Called};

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
    // Files in memory are sent as they are (a build's checks hold only what
    // loading read, and a worker reads only what it needs); a folder's are
    // the ones loading reads.
    let files = match source {
        AssetSource::Memory(files) => Cow::Borrowed(files),
        AssetSource::Dir(_) => Cow::Owned(leap_scene::assets::read_assets_in(job, source)?),
    };
    let assets = files
        .iter()
        .map(|(path, bytes)| Asset {
            path: path.clone(),
            bytes: bytes.clone(),
        })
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
    let called = worker_call::call(
        Command::new(&program).args(["settle", "-", "--json"]),
        Some(input),
        TIMEOUT,
    );
    let answer = match called {
        Ok(Called::Exited(answer)) => answer,
        Ok(Called::TimedOut) => anyhow::bail!(
            "the check that the scene comes to rest (`{} settle`) did not finish within {} s",
            program.display(),
            TIMEOUT.as_secs()
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Settled::NoWorker(program));
        }
        Err(e) => {
            return Err(e).with_context(|| {
                format!(
                    "cannot run {} to check that the scene comes to rest (set LEAP_WORKER to the `worker` program)",
                    program.display()
                )
            });
        }
    };
    // A worker that failed may not have read its input: its own error says why.
    if let Some(why) = answer.failure() {
        anyhow::bail!(
            "the check that the scene comes to rest failed in `{} settle`: {why}",
            program.display()
        );
    }
    if let Some(e) = answer.unread_input {
        return Err(e).context("cannot hand the scene to the worker program");
    }
    let problems = serde_json::from_slice(&answer.stdout)
        .context("the worker program's answer to the settling check is not its JSON")?;
    Ok(Settled::Checked(problems))
}
