//! One module per subcommand (`remote`: the clients of a `serve`).

pub mod bench_dispatch;
pub mod certs;
pub mod cluster;
pub mod export;
pub mod inspect;
pub mod plan;
pub mod remote;
pub mod schema;
pub mod serve;
pub mod submit;
pub mod verify;
