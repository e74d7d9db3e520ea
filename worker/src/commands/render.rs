//! `worker render`: PNGs of a state's scene for a person to look at.

use crate::cli::RenderArgs;

/// Renders the state's scene (not yet written).
pub fn run(_args: &RenderArgs) -> anyhow::Result<()> {
    anyhow::bail!("rendering is not written yet")
}
