//! The embedded default's workers: `worker --connect` processes on this machine,
//! the same program a remote machine runs. A crashed one (a panic in physics, an
//! OOM kill) is restarted while the build runs; its job goes back to the queue.
//! Each dies with the coordinator (`--exit-with-parent`), so none is orphaned.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use crate::hub::server::HubOptions;

/// Restarts allowed per local worker over a build.
const RESTARTS_PER_WORKER: usize = 8;

struct Slot {
    name: String,
    child: Option<Child>,
}

/// The local worker processes of one build.
pub struct LocalWorkers {
    slots: Vec<Slot>,
    command: Vec<String>,
    program: std::path::PathBuf,
    restarts_left: usize,
}

/// The endpoint local workers dial: the first listen endpoint, with an
/// unspecified address replaced by loopback; else the router's.
fn local_endpoint(options: &HubOptions) -> Option<String> {
    options
        .listen
        .first()
        .map(|e| e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]"))
        .or_else(|| options.connect.first().cloned())
}

impl LocalWorkers {
    /// Starts `options.local_workers` processes, serving only `build` if given,
    /// else every build of a long-lived service, one after another (`--stay`).
    pub fn start(options: &HubOptions, build: Option<&str>) -> anyhow::Result<LocalWorkers> {
        let mut workers = LocalWorkers {
            slots: Vec::new(),
            command: Vec::new(),
            program: options.worker_bin.clone(),
            restarts_left: options.local_workers * RESTARTS_PER_WORKER,
        };
        if options.local_workers == 0 {
            return Ok(workers);
        }
        let endpoint = local_endpoint(options).context("local workers need an endpoint")?;
        workers.command = vec![
            "--connect".into(),
            endpoint,
            "--slots".into(),
            options.local_slots.to_string(),
            "--exit-with-parent".into(),
            std::process::id().to_string(),
        ];
        workers.command.extend(options.local_args.iter().cloned());
        match build {
            Some(b) => workers.command.extend(["--build".into(), b.to_string()]),
            None => workers.command.push("--stay".into()),
        }
        for k in 0..options.local_workers {
            let name = format!("local-{k}");
            let child = workers.spawn(&name)?;
            workers.slots.push(Slot {
                name,
                child: Some(child),
            });
        }
        Ok(workers)
    }

    fn spawn(&self, name: &str) -> anyhow::Result<Child> {
        Command::new(&self.program)
            .args(&self.command)
            .args(["--name", name])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .map_err(|e| {
                // Only a missing or unrunnable program is LEAP_WORKER's business.
                let advice = match e.kind() {
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::PermissionDenied => {
                        "set LEAP_WORKER to the `worker` program"
                    }
                    _ => "the machine may be out of processes or memory: give fewer --workers",
                };
                anyhow::anyhow!(
                    "cannot start the local worker {name} ({}): {e}; {advice}",
                    self.program.display()
                )
            })
    }

    /// Restarts workers that died while the build runs.
    pub fn supervise(&mut self, finished: bool) -> anyhow::Result<()> {
        for k in 0..self.slots.len() {
            let Some(child) = self.slots[k].child.as_mut() else {
                continue;
            };
            let Ok(Some(status)) = child.try_wait() else {
                continue;
            };
            self.slots[k].child = None;
            if finished {
                continue;
            }
            let name = self.slots[k].name.clone();
            if self.restarts_left == 0 {
                tracing::error!(worker = %name, "exited ({status}); no restarts left");
                if self.slots.iter().all(|s| s.child.is_none()) {
                    bail!(
                        "every local worker died and none may restart any more; see the errors above"
                    );
                }
                continue;
            }
            self.restarts_left -= 1;
            tracing::warn!(worker = %name, "exited ({status}); starting it again");
            self.slots[k].child = Some(self.spawn(&name)?);
        }
        Ok(())
    }

    /// Whether no local worker runs.
    pub fn all_exited(&mut self) -> bool {
        self.slots.iter_mut().all(|s| match s.child.as_mut() {
            None => true,
            Some(c) => matches!(c.try_wait(), Ok(Some(_))),
        })
    }

    /// Asks the workers still running to stop (SIGTERM), then kills what is left.
    pub fn stop(&mut self) {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        for s in &mut self.slots {
            if let Some(c) = s.child.as_mut()
                && matches!(c.try_wait(), Ok(None))
            {
                let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        while !self.all_exited() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        for s in &mut self.slots {
            if let Some(mut c) = s.child.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

impl Drop for LocalWorkers {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The `worker` program local workers run: `LEAP_WORKER`, else beside this one.
pub fn worker_program() -> anyhow::Result<std::path::PathBuf> {
    if let Some(p) = std::env::var_os("LEAP_WORKER") {
        return Ok(std::path::PathBuf::from(p));
    }
    let me = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot locate the coordinator program: {e}"))?;
    Ok(me.with_file_name("worker"))
}
