//! One module per subcommand.

pub mod inspect;
pub mod plan;
pub mod submit;
pub mod verify;
