//! One module per subcommand.

pub mod render;
pub mod run_one;
pub mod serve;

/// Makes `--out` a folder to write into, with messages that name it.
pub fn output_folder(out: &std::path::Path) -> anyhow::Result<()> {
    use anyhow::Context;
    if out.exists() && !out.is_dir() {
        anyhow::bail!(
            "--out {} is a file, not a folder; pass a folder (it is created if missing)",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create --out {}", out.display()))
}
