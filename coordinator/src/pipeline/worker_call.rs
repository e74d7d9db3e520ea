//! The worker program run for one answer (the settling check before a
//! build, a draft's expert runs): its input written and its output read on
//! threads of their own, so that a full pipe never stops either side, and
//! killed at a deadline.

use std::io::{Read, Write};
use std::process::{Command, ExitStatus, Stdio};
use std::time::Duration;

/// How a call ended.
pub enum Called {
    /// The program exited.
    Exited(Answer),
    /// It was still running at the deadline and was killed.
    TimedOut,
}

/// What a program that exited said.
pub struct Answer {
    /// Its exit status.
    pub status: ExitStatus,
    /// Its standard output, whole.
    pub stdout: Vec<u8>,
    /// Its standard error, whole.
    pub stderr: String,
    /// Writing its input failed (it exited without reading all of it).
    pub unread_input: Option<std::io::Error>,
}

impl Answer {
    /// Why it failed, in its own words (the last line of its standard error,
    /// without `error: `); `None` when it succeeded.
    pub fn failure(&self) -> Option<String> {
        if self.status.success() {
            return None;
        }
        let last = self.stderr.lines().rev().find(|l| !l.trim().is_empty());
        Some(
            last.unwrap_or("it failed without a message")
                .trim_start_matches("error: ")
                .to_string(),
        )
    }
}

/// Runs `command` with `input` on its standard input (none: nothing to
/// read), killing it after `timeout`. An error is one starting it (the
/// caller tells a missing program by [`std::io::ErrorKind::NotFound`]).
pub fn call(
    command: &mut Command,
    input: Option<Vec<u8>>,
    timeout: Duration,
) -> std::io::Result<Called> {
    let stdin = if input.is_some() {
        Stdio::piped()
    } else {
        Stdio::null()
    };
    let mut child = command
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let writer = match (input, child.stdin.take()) {
        (Some(bytes), Some(mut pipe)) => {
            // Dropped when written: the program sees the end of its input.
            Some(named("worker-input", move || pipe.write_all(&bytes))?)
        }
        _ => None,
    };
    let errors = match child.stderr.take() {
        Some(mut pipe) => Some(named("worker-errors", move || {
            let mut text = String::new();
            let _ = pipe.read_to_string(&mut text);
            text
        })?),
        None => None,
    };
    let (answered, answer) = std::sync::mpsc::channel();
    if let Some(mut pipe) = child.stdout.take() {
        named("worker-answer", move || {
            let mut bytes = Vec::new();
            let read = pipe.read_to_end(&mut bytes).map(|_| bytes);
            let _ = answered.send(read);
        })?;
    }
    // Standard output closes when the program exits.
    let Ok(stdout) = answer.recv_timeout(timeout) else {
        let _ = child.kill();
        let _ = child.wait();
        return Ok(Called::TimedOut);
    };
    let status = child.wait()?;
    let stderr = errors.and_then(|e| e.join().ok()).unwrap_or_default();
    let unread_input = writer.and_then(|w| w.join().ok()).and_then(Result::err);
    Ok(Called::Exited(Answer {
        status,
        stdout: stdout?,
        stderr,
        unread_input,
    }))
}

/// A thread named for the pipe it serves.
fn named<T: Send + 'static>(
    name: &str,
    work: impl FnOnce() -> T + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<T>> {
    std::thread::Builder::new().name(name.into()).spawn(work)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Command {
        let mut command = Command::new("sh");
        command.args(["-c", script]);
        command
    }

    #[test]
    fn input_and_output_larger_than_a_pipe_pass_whole() {
        // 1 MB each way: either side would stop at a full 64 kB pipe.
        let input = vec![b'x'; 1 << 20];
        let Called::Exited(answer) =
            call(&mut sh("cat"), Some(input.clone()), Duration::from_secs(60)).unwrap()
        else {
            panic!("timed out")
        };
        assert!(answer.status.success());
        assert_eq!(answer.stdout, input);
        assert!(answer.failure().is_none());
    }

    #[test]
    fn a_failure_is_its_last_line_of_errors() {
        let Called::Exited(answer) = call(
            &mut sh("echo progress >&2; echo 'error: the scene is wrong' >&2; exit 1"),
            None,
            Duration::from_secs(60),
        )
        .unwrap() else {
            panic!("timed out")
        };
        assert_eq!(answer.failure().as_deref(), Some("the scene is wrong"));
    }

    #[test]
    fn a_program_past_its_deadline_is_killed() {
        let called = call(&mut sh("exec sleep 30"), None, Duration::from_millis(200)).unwrap();
        assert!(matches!(called, Called::TimedOut));
    }

    #[test]
    fn a_missing_program_is_not_found() {
        let e = call(
            &mut Command::new("/nonexistent/worker"),
            None,
            Duration::from_secs(1),
        )
        .err()
        .expect("no such program");
        assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
    }
}
