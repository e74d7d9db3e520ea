//! The trainer's end-to-end tests, one binary over modules (as the root
//! package's `tests/tests.rs`): each would otherwise link libtorch, zenoh and
//! rapier again. `memory.rs` stays a binary of its own (no harness: it must
//! run on the main thread).

mod support;

mod learns;
mod train_eval;
mod training_step;
