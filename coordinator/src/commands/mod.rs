//! One module per subcommand.

pub mod bench_dispatch;
pub mod inspect;
pub mod plan;
pub mod submit;
pub mod verify;
