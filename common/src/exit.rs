//! How the binaries end: one rule for `coordinator`, `worker` and `trainer`.

use std::process::ExitCode;

/// Success, or the error with its causes printed on stderr (terminal control
/// characters escaped: errors may quote a job file's or a service's text) and
/// exit status 1. A closed stdout (`| head`) is not a failure.
pub fn exit_code<E>(result: Result<(), E>) -> ExitCode
where
    E: std::fmt::Display + AsRef<dyn std::error::Error + Send + Sync + 'static>,
{
    let Err(e) = result else {
        return ExitCode::SUCCESS;
    };
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e.as_ref());
    while let Some(c) = cause {
        if c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
        {
            return ExitCode::SUCCESS;
        }
        cause = c.source();
    }
    let text = format!("{e:#}");
    crate::note!("error: {}", crate::printable::printable(&text));
    ExitCode::FAILURE
}
