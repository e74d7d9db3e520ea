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
}
