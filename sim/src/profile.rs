//! Where a demo's time goes: an opt-in, per-thread split of wall time into the
//! stages of a build (rebuild, settle, render, execute, classify, encode, write).
//!
//! Off by default (one thread-local flag read per timed call). A profiler turns
//! it on for its thread, runs real jobs, and [`take`]s the totals. Nested timings
//! are exclusive: classification inside an execution counts as classify only.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

/// A stage of producing a demo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Building the physics world from a pose dictionary.
    Rebuild,
    /// Letting it come to rest before the operation.
    Settle,
    /// The heightmap, colour map and camera views.
    Render,
    /// The expert's pick and place (physics and motion).
    Execute,
    /// Reading the symbolic state back from poses.
    Classify,
    /// PNG encoding and per-feature statistics.
    Encode,
    /// The Parquet shard (and stage-1 JSON).
    Write,
}

impl Stage {
    /// Every stage, in the order of a demo.
    pub const ALL: [Stage; 7] = [
        Stage::Rebuild,
        Stage::Settle,
        Stage::Render,
        Stage::Execute,
        Stage::Classify,
        Stage::Encode,
        Stage::Write,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Rebuild => "rebuild",
            Stage::Settle => "settle",
            Stage::Render => "render",
            Stage::Execute => "execute",
            Stage::Classify => "classify",
            Stage::Encode => "encode",
            Stage::Write => "write",
        }
    }
}

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static TOTALS: RefCell<[Duration; 7]> = const { RefCell::new([Duration::ZERO; 7]) };
    // Time spent in nested timed calls, per open call.
    static NESTED: RefCell<Vec<Duration>> = const { RefCell::new(Vec::new()) };
}

/// Turns timing on or off for this thread.
pub fn enable(on: bool) {
    ON.with(|o| o.set(on));
}

/// Runs `f`, adding its time (less nested timed calls) to `stage` when on.
pub fn time<T>(stage: Stage, f: impl FnOnce() -> T) -> T {
    if !ON.with(Cell::get) {
        return f();
    }
    NESTED.with(|n| n.borrow_mut().push(Duration::ZERO));
    let started = Instant::now();
    let out = f();
    let elapsed = started.elapsed();
    let nested = NESTED.with(|n| {
        let mut n = n.borrow_mut();
        let inner = n.pop().unwrap_or_default();
        if let Some(parent) = n.last_mut() {
            *parent += elapsed;
        }
        inner
    });
    TOTALS.with(|t| t.borrow_mut()[stage as usize] += elapsed.saturating_sub(nested));
    out
}

/// Whether timing is on for this thread (a helper thread inherits it).
pub fn enabled() -> bool {
    ON.with(Cell::get)
}

/// Adds another thread's totals (from [`take`]) to this thread's.
pub fn add(totals: [Duration; 7]) {
    TOTALS.with(|t| {
        for (mine, theirs) in t.borrow_mut().iter_mut().zip(totals) {
            *mine += theirs;
        }
    });
}

/// This thread's totals per stage since the last call, in [`Stage::ALL`] order.
pub fn take() -> [Duration; 7] {
    TOTALS.with(|t| std::mem::take(&mut *t.borrow_mut()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spin(d: Duration) {
        let started = Instant::now();
        while started.elapsed() < d {}
    }

    #[test]
    fn nested_time_counts_once_and_off_records_nothing() {
        time(Stage::Render, || spin(Duration::from_millis(2)));
        assert_eq!(take(), [Duration::ZERO; 7]);
        enable(true);
        let started = Instant::now();
        time(Stage::Execute, || {
            spin(Duration::from_millis(4));
            time(Stage::Classify, || spin(Duration::from_millis(3)));
        });
        let whole = started.elapsed();
        enable(false);
        let t = take();
        let (execute, classify) = (t[Stage::Execute as usize], t[Stage::Classify as usize]);
        assert!(classify >= Duration::from_millis(3), "{classify:?}");
        assert!(execute >= Duration::from_millis(4), "{execute:?}");
        // Exclusive: the two shares add up to no more than the whole call.
        assert!(
            execute + classify <= whole,
            "{execute:?} + {classify:?} > {whole:?}"
        );
        assert_eq!(take(), [Duration::ZERO; 7]);
    }
}
