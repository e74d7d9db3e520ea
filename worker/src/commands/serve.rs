//! `worker --connect ENDPOINT` (no subcommand): checks the serve flags and
//! starts the long-lived worker ([`crate::serve`]).

use std::path::PathBuf;

use crate::cli::ServeArgs;

/// `worker --connect ENDPOINT`: the flags checked, then [`crate::serve::run`].
pub fn run(args: &ServeArgs) -> anyhow::Result<()> {
    let Some(connect) = &args.connect else {
        anyhow::bail!(
            "give --connect ENDPOINT to serve a coordinator's builds, or a subcommand (run-one, render, assets); see worker --help"
        );
    };
    if let Some(parent) = args.exit_with_parent {
        crate::serve::exit_with_parent(parent)?;
    }
    // Training uses every core itself: one job at a time by default.
    let slots = args.slots.unwrap_or_else(|| {
        if args.train {
            1
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    });
    let trainer = args.train.then(|| trainer(args)).transpose()?;
    if slots == 0 {
        anyhow::bail!("--slots 0 would run nothing; give 1 or more");
    }
    let security = leap_protocol::security::Security::connecting(args.tls.as_deref())?;
    refuse_other_roles(&security)?;
    let host = crate::serve::host_name();
    crate::serve::run(&crate::serve::ServeOptions {
        connect: connect.clone(),
        security,
        slots,
        name: args
            .name
            .clone()
            .unwrap_or_else(|| format!("{host}-{}", std::process::id())),
        build: args.build.clone(),
        connect_timeout: std::time::Duration::from_secs(args.connect_timeout),
        stay: args.stay,
        trainer,
    })
}

/// An identity issued for a client or an operator cannot be a worker: the
/// coordinator's access control would drop every message it sends, and it
/// would wait out --connect-timeout. Said at once instead.
fn refuse_other_roles(security: &leap_protocol::security::Security) -> anyhow::Result<()> {
    use leap_protocol::security::{Role, Security};
    if let Security::Tls { identity, .. } = security
        && let Some(role) = identity.role()
        && !matches!(role, Role::Worker | Role::Coordinator)
    {
        anyhow::bail!(
            "{}: {} was issued as a {} (its certificate says so), and a coordinator lets only workers join; issue one for workers (`coordinator certs issue CA NAME --role worker`) and pass that folder to --tls",
            identity.folder().display(),
            identity.name(),
            role.name()
        );
    }
    Ok(())
}

/// The trainer a `--train` worker drives, and its work folder.
fn trainer(args: &ServeArgs) -> anyhow::Result<crate::train_job::Trainer> {
    let program = match (&args.trainer, std::env::var_os("LEAP_TRAINER")) {
        (Some(p), _) => p.clone(),
        (None, Some(p)) => PathBuf::from(p),
        (None, None) => std::env::current_exe()
            .map_err(|e| anyhow::anyhow!("cannot locate this program: {e}"))?
            .with_file_name("trainer"),
    };
    if !program.exists() {
        anyhow::bail!(
            "the trainer {} does not exist: build it (cargo build -p leap-trainer), or give --trainer PATH",
            program.display()
        );
    }
    let dir = match &args.train_dir {
        Some(d) => d.clone(),
        None => {
            let home = std::env::var_os("HOME")
                .map(PathBuf::from)
                .ok_or_else(|| anyhow::anyhow!("HOME is not set: give --train-dir DIR"))?;
            home.join(".cache/leap/train")
        }
    };
    Ok(crate::train_job::Trainer { program, dir })
}
