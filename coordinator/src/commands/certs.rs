//! `coordinator certs init|issue|deny|list`: the cluster's CA ([`crate::certs`]).

use crate::certs::{self, IssueRequest};
use crate::cli::CertsCommand;

/// Runs one `certs` subcommand.
pub fn run(cmd: &CertsCommand) -> anyhow::Result<()> {
    match cmd {
        CertsCommand::Init(a) => {
            certs::init(&a.dir, a.days)?;
            leap_common::say!(
                "a CA in {}; issue identities with `coordinator certs issue {} NAME --role ROLE`",
                a.dir.display(),
                a.dir.display()
            )?;
        }
        CertsCommand::Issue(a) => {
            let folder = certs::issue(
                &a.dir,
                &IssueRequest {
                    name: a.name.clone(),
                    role: a.role,
                    hosts: a.hosts.clone(),
                    from_days: 0,
                    days: i64::from(a.days),
                },
            )?;
            leap_common::say!("{}", folder.display())?;
            leap_common::note!(
                "issued {} ({}, {} days): mount {} on its machine and pass --tls {} (or set LEAP_TLS)",
                a.name,
                a.role,
                a.days,
                folder.display(),
                folder.display()
            );
        }
        CertsCommand::Deny(a) => {
            certs::deny(&a.dir, &a.name)?;
            leap_common::say!(
                "denied {}; coordinators refuse it from their next start (copy {}/<coordinator>/roster.toml where they run)",
                a.name,
                a.dir.display()
            )?;
        }
        CertsCommand::List(a) => {
            let roster = certs::list(&a.dir)?;
            if a.json {
                leap_common::say!("{}", serde_json::to_string_pretty(&roster)?)?;
            } else if roster.identities.is_empty() {
                leap_common::say!("no identities issued")?;
            } else {
                for (name, issued) in &roster.identities {
                    let denied = if roster.denied.contains(name) {
                        "  denied"
                    } else {
                        ""
                    };
                    leap_common::say!(
                        "{name:<24} {:<12} expires {}{denied}",
                        issued.role,
                        issued.expires
                    )?;
                }
            }
        }
    }
    Ok(())
}
