//! The end-to-end tests, one binary over modules (ripgrep's `tests/tests.rs`):
//! each module runs the real programs (`coordinator`, `worker`) with Zenoh on
//! loopback or across network namespaces; [`support`] holds what they share.

mod support;

mod cli_plan;
mod dataset_build;
mod distribution;
mod draft;
mod hardening_cli;
mod mesh_assets;
mod multi_host;
mod protocol_errors;
mod security;
mod service;
mod trajectory;
mod worker_sim;
