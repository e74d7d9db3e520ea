//! One module per subcommand.

pub mod render;
pub mod run_one;
