//! One module per subcommand.

pub mod render;
pub mod run_one;
pub mod serve;
pub mod settle;

/// Makes `--out` a folder to write into, with messages that name it.
pub fn output_folder(out: &std::path::Path) -> anyhow::Result<()> {
    use anyhow::Context;
    check_output_folder(out)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create --out {}", out.display()))
}

/// Refuses an `--out` that is a file, or a dataset's folder (its files would
/// mix with the dataset's and `verify` would not see them).
pub fn check_output_folder(out: &std::path::Path) -> anyhow::Result<()> {
    if out.exists() && !out.is_dir() {
        anyhow::bail!(
            "--out {} is a file, not a folder; pass a folder (it is created if missing)",
            out.display()
        );
    }
    if out.join("manifest.json").exists() || out.join(".leap").exists() {
        anyhow::bail!(
            "--out {} is a dataset's folder; pass a folder of its own",
            out.display()
        );
    }
    Ok(())
}
