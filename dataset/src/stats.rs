//! Per-feature statistics (LeRobot `meta/stats.json`): min, max, mean, std, count,
//! accumulated per shard by workers and merged by the coordinator.

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// Values per block of the image kernels: whole pixels of 1 or 3 channels, so
/// slot `i` of a block always holds channel `i % channels`.
const BLOCK: usize = 48;

/// Exact moments of one slot of a block, over a whole image.
#[derive(Clone, Copy, Debug)]
pub struct SlotMoments {
    sum: u64,
    sum_sq: u64,
    lo: u32,
    hi: u32,
}

/// An integer image sample with a vectorisable moments kernel.
pub trait Sample: Copy + Ord + Into<u32> {
    /// The smallest value (zero: samples are unsigned).
    const LOWEST: Self;
    /// The largest value.
    const HIGHEST: Self;
    /// Per slot of [`BLOCK`], the exact sum, sum of squares, min and max.
    fn moments(values: &[Self]) -> [SlotMoments; BLOCK];
}

// Sums of a chunk of blocks in the narrowest integer that cannot overflow
// (`$acc`: u32 for 8-bit squares up to 4096 blocks), flushed into u64.
macro_rules! sample_kernel {
    ($t:ty, $acc:ty, $chunk_blocks:expr) => {
        impl Sample for $t {
            const LOWEST: $t = <$t>::MIN;
            const HIGHEST: $t = <$t>::MAX;
            fn moments(values: &[$t]) -> [SlotMoments; BLOCK] {
                let mut out = [SlotMoments {
                    sum: 0,
                    sum_sq: 0,
                    lo: u32::MAX,
                    hi: 0,
                }; BLOCK];
                let mut lo = [<$t>::MAX; BLOCK];
                let mut hi = [<$t>::MIN; BLOCK];
                for chunk in values.chunks(BLOCK * $chunk_blocks) {
                    let mut sum = [0 as $acc; BLOCK];
                    let mut sq = [0 as $acc; BLOCK];
                    let mut blocks = chunk.chunks_exact(BLOCK);
                    for block in &mut blocks {
                        for i in 0..BLOCK {
                            let v = block[i];
                            sum[i] += v as $acc;
                            sq[i] += v as $acc * v as $acc;
                            lo[i] = lo[i].min(v);
                            hi[i] = hi[i].max(v);
                        }
                    }
                    for (i, &v) in blocks.remainder().iter().enumerate() {
                        sum[i] += v as $acc;
                        sq[i] += v as $acc * v as $acc;
                        lo[i] = lo[i].min(v);
                        hi[i] = hi[i].max(v);
                    }
                    for i in 0..BLOCK {
                        out[i].sum += sum[i] as u64;
                        out[i].sum_sq += sq[i] as u64;
                    }
                }
                // Slot i holds a value once the image has more than i of them.
                for i in 0..BLOCK.min(values.len()) {
                    out[i].lo = u32::from(lo[i]);
                    out[i].hi = u32::from(hi[i]);
                }
                out
            }
        }
    };
}

sample_kernel!(u8, u32, 4096);
// u64 squares of 16-bit values overflow only past 2^32 blocks: one chunk.
sample_kernel!(u16, u64, usize::MAX / BLOCK);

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

    /// Adds one image of integer samples (8-bit colour, 16-bit millimetres):
    /// `channels` interleaved (1 or 3), each value times `scale`.
    ///
    /// The moments are exact integer sums per image, widened once: a camera
    /// view's 900k values cost a fraction of a millisecond (the sums vectorise),
    /// and the result depends on nothing but the samples. The samples are the
    /// ones the PNGs store, so the statistics describe the decoded dataset.
    pub fn add_image<T: Sample>(&mut self, pixels: &[T], channels: usize, scale: f64) {
        assert!(
            channels > 0 && BLOCK.is_multiple_of(channels),
            "images have 1 or 3 channels, not {channels}"
        );
        self.ensure(channels);
        self.fold(&T::moments(pixels), channels, scale);
        self.count += (pixels.len() / channels) as u64;
        self.frames += 1;
    }

    /// [`Moments::add_image`] of an image that is `backdrop` but for the
    /// pixels `spans[y] = [start, end)` of each row `y`: the same result,
    /// bit for bit, at the cost of those pixels (and a few operations a row).
    pub fn add_image_over<T: Sample>(
        &mut self,
        pixels: &[T],
        spans: &[[usize; 2]],
        backdrop: &Backdrop<T>,
        scale: f64,
    ) {
        let (c, w) = (backdrop.channels, backdrop.width);
        assert!(
            pixels.len() == backdrop.pixels.len() && spans.len() * w * c == pixels.len(),
            "the image and its backdrop differ in size"
        );
        self.ensure(c);
        let mut slots = backdrop.totals;
        let span = |y: usize| {
            let x1 = spans[y][1].min(w);
            [spans[y][0].min(x1), x1]
        };
        // Per channel, the extremes of the backdrop outside the spans: its
        // own where one of the pixels holding them is outside, else from its
        // prefix and suffix extremes per row.
        let outside = |e: &Extreme<T>| {
            e.at.iter().any(|&p| {
                let ([x0, x1], x) = (span(p / w), p % w);
                x < x0 || x >= x1
            })
        };
        let seen = (0..c).all(|ch| outside(&backdrop.lowest[ch]) && outside(&backdrop.highest[ch]));
        let mut lo: Vec<u32> = backdrop.lowest.iter().map(|e| e.value.into()).collect();
        let mut hi: Vec<u32> = backdrop.highest.iter().map(|e| e.value.into()).collect();
        if !seen {
            lo.fill(u32::MAX);
            hi.fill(0);
            for y in 0..spans.len() {
                let [x0, x1] = span(y);
                let at = |x: usize| (y * (w + 1) + x) * c;
                for ch in 0..c {
                    let outside_lo =
                        backdrop.prefix_lo[at(x0) + ch].min(backdrop.suffix_lo[at(x1) + ch]);
                    let outside_hi =
                        backdrop.prefix_hi[at(x0) + ch].max(backdrop.suffix_hi[at(x1) + ch]);
                    lo[ch] = lo[ch].min(outside_lo.into());
                    hi[ch] = hi[ch].max(outside_hi.into());
                }
            }
        }
        // The spans' values gathered at their own slots (value index modulo
        // BLOCK), gaps filled: one kernel pass over the image's values and
        // one over the backdrop's, whatever the number of spans. A gap holds,
        // in both, values of the next span's first pixel, each at a slot of
        // its own channel: they cancel from the sums and are among the
        // image's values of that channel, so they move no extreme either.
        let dirty: usize = spans
            .iter()
            .map(|&[x0, x1]| x1.min(w).saturating_sub(x0))
            .sum();
        let room = dirty * c + spans.len() * BLOCK;
        let (mut drawn, mut under) = (Vec::with_capacity(room), Vec::with_capacity(room));
        for y in 0..spans.len() {
            let [x0, x1] = span(y);
            if x0 == x1 {
                continue;
            }
            let (a, b) = ((y * w + x0) * c, (y * w + x1) * c);
            let gap = (a + BLOCK - drawn.len() % BLOCK) % BLOCK;
            // Whole pixels so far, so the gap starts at channel 0 as `a` does.
            debug_assert!(drawn.len().is_multiple_of(c));
            for &fill in pixels[a..a + c].iter().cycle().take(gap) {
                drawn.push(fill);
                under.push(fill);
            }
            drawn.extend_from_slice(&pixels[a..b]);
            under.extend_from_slice(&backdrop.pixels[a..b]);
        }
        if !drawn.is_empty() {
            let (d, u) = (T::moments(&drawn), T::moments(&under));
            for i in 0..BLOCK.min(drawn.len()) {
                let slot = &mut slots[i];
                // Exact integers: the backdrop's values there out, the image's in.
                slot.sum = slot.sum + d[i].sum - u[i].sum;
                slot.sum_sq = slot.sum_sq + d[i].sum_sq - u[i].sum_sq;
                lo[i % c] = lo[i % c].min(d[i].lo);
                hi[i % c] = hi[i % c].max(d[i].hi);
            }
        }
        for (i, slot) in slots.iter_mut().enumerate() {
            slot.lo = lo[i % c];
            slot.hi = hi[i % c];
        }
        self.fold(&slots, c, scale);
        self.count += (pixels.len() / c) as u64;
        self.frames += 1;
    }

    /// Per-slot moments into the per-channel sums and extremes.
    fn fold(&mut self, slots: &[SlotMoments; BLOCK], channels: usize, scale: f64) {
        for (slot, s) in slots.iter().enumerate() {
            if s.lo > s.hi {
                continue; // a slot the image never reached
            }
            let c = slot % channels;
            self.sum[c] += s.sum as f64 * scale;
            self.sum_sq[c] += s.sum_sq as f64 * scale * scale;
            self.min[c] = self.min[c].min(f64::from(s.lo) * scale);
            self.max[c] = self.max[c].max(f64::from(s.hi) * scale);
        }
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

/// An image that most frames of a feature share (a camera's view of the bare
/// table), prepared for [`Moments::add_image_over`].
pub struct Backdrop<T> {
    channels: usize,
    width: usize,
    pixels: Vec<T>,
    totals: [SlotMoments; BLOCK],
    /// Per channel, the lowest and the highest value.
    lowest: Vec<Extreme<T>>,
    highest: Vec<Extreme<T>>,
    // Per row `y` and pixel boundary `x` (`w + 1` of them), per channel: the
    // extremes of the row's pixels before `x` and from `x` on.
    prefix_lo: Vec<T>,
    prefix_hi: Vec<T>,
    suffix_lo: Vec<T>,
    suffix_hi: Vec<T>,
}

/// A channel's extreme value in a backdrop and a few of the pixels that hold
/// it, spread over the image: a frame that leaves one of them alone has it too.
struct Extreme<T> {
    value: T,
    at: Vec<usize>,
}

impl<T: Sample> Extreme<T> {
    /// Pixels kept per extreme.
    const KEPT: usize = 8;

    /// The extreme of channel `ch` that `better` prefers.
    fn of(pixels: &[T], channels: usize, ch: usize, better: impl Fn(T, T) -> bool) -> Extreme<T> {
        let values = || pixels.iter().skip(ch).step_by(channels);
        let value = values()
            .copied()
            .reduce(|a, b| if better(b, a) { b } else { a })
            .expect("a backdrop has pixels");
        let holding: Vec<usize> = values()
            .enumerate()
            .filter(|&(_, &v)| v == value)
            .map(|(p, _)| p)
            .collect();
        let step = holding.len().div_ceil(Self::KEPT);
        Extreme {
            value,
            at: holding.into_iter().step_by(step).collect(),
        }
    }
}

impl<T: Sample> Backdrop<T> {
    /// `pixels`: rows of `width` pixels of `channels` interleaved values.
    pub fn new(pixels: &[T], width: usize, channels: usize) -> Backdrop<T> {
        assert!(
            channels > 0
                && BLOCK.is_multiple_of(channels)
                && width > 0
                && pixels.len().is_multiple_of(width * channels)
                && pixels.len() >= BLOCK,
            "a backdrop is whole rows of 1 or 3 channels, at least {BLOCK} values"
        );
        let rows = pixels.len() / (width * channels);
        let n = rows * (width + 1) * channels;
        let (mut prefix_lo, mut prefix_hi) = (vec![T::HIGHEST; n], vec![T::LOWEST; n]);
        let (mut suffix_lo, mut suffix_hi) = (vec![T::HIGHEST; n], vec![T::LOWEST; n]);
        for y in 0..rows {
            let row = &pixels[y * width * channels..(y + 1) * width * channels];
            let at = |x: usize, ch: usize| (y * (width + 1) + x) * channels + ch;
            for x in 0..width {
                for ch in 0..channels {
                    let v = row[x * channels + ch];
                    prefix_lo[at(x + 1, ch)] = prefix_lo[at(x, ch)].min(v);
                    prefix_hi[at(x + 1, ch)] = prefix_hi[at(x, ch)].max(v);
                }
            }
            for x in (0..width).rev() {
                for ch in 0..channels {
                    let v = row[x * channels + ch];
                    suffix_lo[at(x, ch)] = suffix_lo[at(x + 1, ch)].min(v);
                    suffix_hi[at(x, ch)] = suffix_hi[at(x + 1, ch)].max(v);
                }
            }
        }
        Backdrop {
            channels,
            width,
            pixels: pixels.to_vec(),
            totals: T::moments(pixels),
            lowest: (0..channels)
                .map(|ch| Extreme::of(pixels, channels, ch, |a, b| a < b))
                .collect(),
            highest: (0..channels)
                .map(|ch| Extreme::of(pixels, channels, ch, |a, b| a > b))
                .collect(),
            prefix_lo,
            prefix_hi,
            suffix_lo,
            suffix_hi,
        }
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

    /// The integer image path gives a plain one-pass sum's moments, with
    /// pixel counts that do not fill the last block.
    #[test]
    fn image_moments_match_a_plain_pass() {
        for (channels, pixels) in [(1usize, 1001usize), (3, 999), (3, 4), (1, 7)] {
            let values: Vec<u16> = (0..channels * pixels)
                .map(|i| ((i * 7919) % 65536) as u16)
                .collect();
            let mut fast = Moments::default();
            fast.add_image(&values, channels, 0.5);
            let (mut sum, mut sq) = (vec![0.0f64; channels], vec![0.0f64; channels]);
            let (mut lo, mut hi) = (vec![f64::MAX; channels], vec![f64::MIN; channels]);
            for (i, &v) in values.iter().enumerate() {
                let (c, v) = (i % channels, f64::from(v) * 0.5);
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
        let mut rgb = Moments::default();
        rgb.add_image(&[0u8, 128, 255, 255, 128, 0], 3, 1.0 / 255.0);
        assert_eq!(rgb.max, vec![1.0, 128.0 / 255.0, 1.0]);
        assert_eq!(rgb.sum[1], 2.0 * 128.0 / 255.0);
    }

    /// A frame given as a backdrop and the spans drawn over it has the
    /// moments of the whole frame, bit for bit, whatever the spans.
    #[test]
    fn moments_over_a_backdrop_equal_the_whole_image() {
        fn check<T: Sample + std::fmt::Debug>(
            table: &[T],
            frame: &[T],
            w: usize,
            c: usize,
            spans: &[[usize; 2]],
        ) {
            let backdrop = Backdrop::new(table, w, c);
            let mut whole = Moments::default();
            let mut over = Moments::default();
            for _ in 0..2 {
                whole.add_image(frame, c, 0.25);
                over.add_image_over(frame, spans, &backdrop, 0.25);
            }
            assert_eq!(whole, over, "spans {spans:?}");
        }
        let (w, h) = (37usize, 5usize);
        for c in [1usize, 3] {
            let table: Vec<u16> = (0..w * h * c)
                .map(|i| ((i * 7919) % 60000) as u16 + 10)
                .collect();
            let table8: Vec<u8> = table.iter().map(|&v| (v % 200) as u8 + 20).collect();
            for spans in [
                vec![[0, 0]; h],
                vec![[3, 9], [0, w], [10, 10], [36, 37], [20, 2]],
                vec![[0, 1], [5, 30], [0, 0], [1, 36], [w, w]],
            ] {
                let (mut frame, mut frame8) = (table.clone(), table8.clone());
                for (y, &[x0, x1]) in spans.iter().enumerate() {
                    for x in x0..x1.max(x0) {
                        for ch in 0..c {
                            let i = (y * w + x) * c + ch;
                            // New extremes and ordinary values alike.
                            frame[i] = [0, 65535, 1234][(x + ch) % 3];
                            frame8[i] = [0, 255, 77][(x + y) % 3];
                        }
                    }
                }
                check(&table, &frame, w, c, &spans);
                check(&table8, &frame8, w, c, &spans);
                // A flat table and each channel drawn in a band of its own,
                // away from the table's value and from the other channels':
                // what fills the gaps between spans must move no channel's
                // extremes.
                let (flat, flat8) = (vec![30000u16; w * h * c], vec![128u8; w * h * c]);
                let (mut banded, mut banded8) = (flat.clone(), flat8.clone());
                for (y, &[x0, x1]) in spans.iter().enumerate() {
                    for x in x0..x1.max(x0) {
                        for ch in 0..c {
                            let i = (y * w + x) * c + ch;
                            let step = (x * 13 % 50) as u16;
                            banded[i] = [40000 + step, 10000 + step, 50000 + step][ch];
                            banded8[i] = [160 + step as u8, 20 + step as u8, 200 + step as u8][ch];
                        }
                    }
                }
                check(&flat, &banded, w, c, &spans);
                check(&flat8, &banded8, w, c, &spans);
                // Only the table's extremes outside the spans count.
                let mut hidden = table8.clone();
                hidden[(w + 5) * c] = 0;
                check(
                    &hidden,
                    &table8,
                    w,
                    c,
                    &[[0, 0], [5, 6], [0, 0], [0, 0], [0, 0]],
                );
            }
        }
    }
}
