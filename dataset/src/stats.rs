//! Per-feature statistics (LeRobot `meta/stats.json`): min, max, mean, std, count,
//! accumulated per shard by workers and merged by the coordinator.

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// Running moments of a vector feature (one entry per channel or component).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    /// Samples seen (frames for vectors, pixels for images).
    pub count: u64,
    /// Frames seen (what LeRobot reports as `count`).
    pub frames: u64,
    /// Per-channel sums.
    pub sum: Vec<f64>,
    /// Per-channel sums of squares.
    pub sum_sq: Vec<f64>,
    /// Per-channel minima.
    pub min: Vec<f64>,
    /// Per-channel maxima.
    pub max: Vec<f64>,
}

impl Moments {
    fn ensure(&mut self, channels: usize) {
        if self.sum.len() < channels {
            self.sum.resize(channels, 0.0);
            self.sum_sq.resize(channels, 0.0);
            self.min.resize(channels, f64::INFINITY);
            self.max.resize(channels, f64::NEG_INFINITY);
        }
    }

    /// Adds one frame of a vector feature.
    pub fn add_vector(&mut self, values: &[f64]) {
        self.ensure(values.len());
        for (i, &v) in values.iter().enumerate() {
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
        }
        self.count += 1;
        self.frames += 1;
    }

    /// Adds one image: interleaved channels, each value scaled by `scale`.
    pub fn add_image<T: Copy + Into<f64>>(&mut self, pixels: &[T], channels: usize, scale: f64) {
        match channels {
            1 => return self.add_image_of::<T, 1>(pixels, scale),
            3 => return self.add_image_of::<T, 3>(pixels, scale),
            _ => {}
        }
        self.ensure(channels);
        for px in pixels.chunks_exact(channels) {
            for (c, &v) in px.iter().enumerate() {
                let v = v.into() * scale;
                self.sum[c] += v;
                self.sum_sq[c] += v * v;
                self.min[c] = self.min[c].min(v);
                self.max[c] = self.max[c].max(v);
            }
        }
        self.count += (pixels.len() / channels.max(1)) as u64;
        self.frames += 1;
    }

    /// [`Moments::add_image`] for `N` channels, in registers and in four
    /// independent lanes (folded in a fixed order, so results do not depend on
    /// anything but the pixels): a camera view's 900k values cost a fraction
    /// of a millisecond instead of the 3 ms of one dependent chain.
    fn add_image_of<T: Copy + Into<f64>, const N: usize>(&mut self, pixels: &[T], scale: f64) {
        const LANES: usize = 4;
        self.ensure(N);
        let mut sum = [[0.0f64; N]; LANES];
        let mut sq = [[0.0f64; N]; LANES];
        let mut lo = [[f64::INFINITY; N]; LANES];
        let mut hi = [[f64::NEG_INFINITY; N]; LANES];
        let mut add = |lane: usize, c: usize, v: T| {
            let v = v.into() * scale;
            sum[lane][c] += v;
            sq[lane][c] += v * v;
            lo[lane][c] = lo[lane][c].min(v);
            hi[lane][c] = hi[lane][c].max(v);
        };
        let mut blocks = pixels.chunks_exact(N * LANES);
        for block in &mut blocks {
            for lane in 0..LANES {
                for c in 0..N {
                    add(lane, c, block[lane * N + c]);
                }
            }
        }
        for px in blocks.remainder().chunks_exact(N) {
            for (c, &v) in px.iter().enumerate() {
                add(0, c, v);
            }
        }
        for lane in 0..LANES {
            for c in 0..N {
                self.sum[c] += sum[lane][c];
                self.sum_sq[c] += sq[lane][c];
                self.min[c] = self.min[c].min(lo[lane][c]);
                self.max[c] = self.max[c].max(hi[lane][c]);
            }
        }
        self.count += (pixels.len() / N) as u64;
        self.frames += 1;
    }

    /// Merges another accumulator into this one.
    pub fn merge(&mut self, other: &Moments) {
        self.ensure(other.sum.len());
        for i in 0..other.sum.len() {
            self.sum[i] += other.sum[i];
            self.sum_sq[i] += other.sum_sq[i];
            self.min[i] = self.min[i].min(other.min[i]);
            self.max[i] = self.max[i].max(other.max[i]);
        }
        self.count += other.count;
        self.frames += other.frames;
    }

    /// LeRobot's stats entry; images (`image = true`) nest each value as `[[v]]`.
    pub fn to_json(&self, image: bool) -> Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| -> Value {
            if image {
                Value::Array(v.iter().map(|x| json!([[x]])).collect())
            } else {
                json!(v)
            }
        };
        json!({
            "min": shape(&self.min),
            "max": shape(&self.max),
            "mean": shape(&mean),
            "std": shape(&std),
            "count": [self.frames],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_moments_equal_one_pass() {
        let mut a = Moments::default();
        let mut b = Moments::default();
        let mut all = Moments::default();
        for (i, v) in [1.0, 2.0, 4.0, 8.0].iter().enumerate() {
            if i % 2 == 0 {
                a.add_vector(&[*v])
            } else {
                b.add_vector(&[*v])
            }
            all.add_vector(&[*v]);
        }
        a.merge(&b);
        assert_eq!(a, all);
        let j = a.to_json(false);
        assert_eq!(j["mean"][0], 3.75);
        assert_eq!(j["count"][0], 4);
        assert_eq!(j["min"][0], 1.0);
    }

    /// The lane-parallel image path gives a one-pass sum's moments, with pixel
    /// counts that do not fill the last block of lanes.
    #[test]
    fn image_moments_match_a_plain_pass() {
        for (channels, pixels) in [(1usize, 1001usize), (3, 999), (3, 4), (2, 7)] {
            let values: Vec<f32> = (0..channels * pixels)
                .map(|i| ((i * 7919) % 1000) as f32 * 0.37 - 11.0)
                .collect();
            let mut fast = Moments::default();
            fast.add_image(&values, channels, 0.5);
            let mut n = vec![0u64; channels];
            let (mut sum, mut sq) = (vec![0.0f64; channels], vec![0.0f64; channels]);
            let (mut lo, mut hi) = (vec![f64::MAX; channels], vec![f64::MIN; channels]);
            for (i, &v) in values.iter().enumerate() {
                let (c, v) = (i % channels, f64::from(v) * 0.5);
                n[c] += 1;
                sum[c] += v;
                sq[c] += v * v;
                lo[c] = lo[c].min(v);
                hi[c] = hi[c].max(v);
            }
            assert_eq!((fast.count, fast.frames), (pixels as u64, 1));
            for c in 0..channels {
                assert!((fast.sum[c] - sum[c]).abs() <= 1e-9 * sum[c].abs().max(1.0));
                assert!((fast.sum_sq[c] - sq[c]).abs() <= 1e-9 * sq[c].abs().max(1.0));
                assert_eq!((fast.min[c], fast.max[c]), (lo[c], hi[c]), "channel {c}");
            }
        }
    }
}
