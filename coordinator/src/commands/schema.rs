//! `coordinator schema`: the job file's JSON Schema (`leap_common::schema`).

use anyhow::Context;

use crate::cli::SchemaArgs;

/// Prints the schema, or writes it (atomically) to `--out`.
pub fn run(args: &SchemaArgs) -> anyhow::Result<()> {
    let text = leap_common::schema::job_schema_text();
    match &args.out {
        Some(out) => leap_dataset::atomic::write(out, text.as_bytes())
            .with_context(|| format!("cannot write {}", out.display())),
        None => Ok(leap_common::say!("{}", text.trim_end())?),
    }
}
