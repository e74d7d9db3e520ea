//! Progress of a build, in its two stages: stage 1 counts seeds (state
//! configurations), stage 2 demos. On a terminal a bar (done/total, rate,
//! workers, failed jobs, ETA); otherwise plain `progress:` lines, one per
//! seed of stage 1 (up to 20, then per tenth) and one per tenth of stage 2.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

const STAGE1: &str = "stage 1/2: state configurations";
const STAGE2: &str = "stage 2/2:";

/// The progress of one build's pending work.
pub struct Progress {
    bar: ProgressBar,
    plain: bool,
    unit: &'static str,
    seeds: (u64, u64),
    units: (u64, u64),
    workers: usize,
    failed: usize,
}

impl Progress {
    /// `seeds` stage-1 jobs and `total` units (demos) of stage 2 pending.
    pub fn new(seeds: u64, total: u64, unit: &'static str) -> Progress {
        let plain = !std::io::stderr().is_terminal();
        let bar = if plain {
            ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden())
        } else {
            ProgressBar::new(total)
        };
        let p = Progress {
            bar,
            plain,
            unit,
            seeds: (0, seeds),
            units: (0, total),
            workers: 0,
            failed: 0,
        };
        p.restyle();
        if plain && seeds > 0 {
            leap_common::note!("progress: {STAGE1} 0/{seeds} seeds");
        }
        if plain && total > 0 {
            leap_common::note!("progress: {STAGE2} {unit} 0/{total} {unit}");
        }
        p
    }

    /// Counts like [`Progress::new`] but draws and prints nothing (a service's
    /// builds, whose progress `coordinator status` shows).
    pub fn hidden(seeds: u64, total: u64, unit: &'static str) -> Progress {
        Progress {
            bar: ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden()),
            plain: false,
            unit,
            seeds: (0, seeds),
            units: (0, total),
            workers: 0,
            failed: 0,
        }
    }

    /// The bar shows stage 1 until its seeds are done, then stage 2.
    fn restyle(&self) {
        if self.plain {
            return;
        }
        let (label, len, pos, what) = if self.seeds.0 < self.seeds.1 {
            (STAGE1, self.seeds.1, self.seeds.0, "seeds")
        } else {
            (STAGE2, self.units.1, self.units.0, self.unit)
        };
        let template = format!(
            "{label} {{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what} ({{per_sec}}, eta {{eta}}) {{msg}}"
        );
        if let Ok(style) = ProgressStyle::with_template(&template) {
            self.bar.set_style(style.progress_chars("=> "));
        }
        self.bar.set_length(len);
        self.bar.set_position(pos);
    }

    /// A stage-1 job (one seed's state configurations) is committed.
    pub fn seed_done(&mut self) {
        self.seeds.0 += 1;
        let (n, total) = self.seeds;
        if self.plain && (total <= 20 || n * 10 / total != (n - 1) * 10 / total) {
            leap_common::note!("progress: {STAGE1} {n}/{total} seeds");
        }
        if n == total {
            self.restyle();
        } else if !self.plain && self.seeds.0 < self.seeds.1 {
            self.bar.set_position(n);
        }
    }

    /// `n` more units (demos) are committed.
    pub fn add(&mut self, n: u64) {
        let before = self.units.0;
        self.units.0 += n;
        let (done, total) = self.units;
        if self.seeds.0 >= self.seeds.1 {
            self.bar.set_position(done);
        }
        if self.plain && total > 0 && before * 10 / total != done * 10 / total {
            let rate = done as f64 / self.bar.elapsed().as_secs_f64().max(1e-3);
            leap_common::note!(
                "progress: {STAGE2} {unit} {done}/{total} {unit} ({rate:.1}/s, {} workers, {} failed jobs)",
                self.workers,
                self.failed,
                unit = self.unit
            );
        }
    }

    /// Workers connected and jobs failed for good, shown beside the bar.
    pub fn set_workers(&mut self, workers: usize, failed: usize) {
        if (workers, failed) != (self.workers, self.failed) {
            self.workers = workers;
            self.failed = failed;
            self.bar
                .set_message(format!("{workers} workers, {failed} failed jobs"));
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
