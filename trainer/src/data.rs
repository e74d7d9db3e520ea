//! The training data, straight from a dataset's shards: the successful demos'
//! colour map and heightmap PNGs, goals and actions, read with the arrow/parquet
//! readers. Labels are the recorded pick and place suction poses projected to
//! heightmap pixels; the place's yaw bin is the tip's turn between them. PNGs
//! are decoded, downscaled, normalised as Ravens does and augmented (SE(2):
//! image and labels together) on loader threads, never on the training thread.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

use anyhow::{Context, bail};
use arrow_array::{
    Array, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, StringArray,
    StructArray,
};
use leap_dataset::manifest::Manifest;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

use crate::config::{ModelConfig, TrainConfig};
use crate::vocab::Vocabulary;

/// Heightmap rows at full resolution.
pub const ROWS: usize = leap_common::training::HEIGHTMAP_ROWS;
/// Its columns.
pub const COLS: usize = leap_common::training::HEIGHTMAP_COLS;
/// Metres per heightmap pixel.
pub const PIXEL_M: f64 = leap_sim::render::PIXEL_M;
const X0: f64 = leap_sim::render::BOUNDS[0][0];
const Y0: f64 = leap_sim::render::BOUNDS[1][0];

/// Ravens' normalisation of the colour (0..1) and height (metres) channels.
const COLOR_MEAN: f32 = 0.188_776_31;
const COLOR_STD: f32 = 0.072_764_66;
const HEIGHT_MEAN: f32 = 0.005_092_61;
const HEIGHT_STD: f32 = 0.009_039_67;

/// Input channels: RGB and the height three times, as Ravens feeds them.
pub const CHANNELS: i64 = 6;

/// One successful demo, as stored.
#[derive(Clone, Debug)]
pub struct Demo {
    /// Colour map PNG (320 x 160 RGB).
    pub colormap_png: Vec<u8>,
    /// Heightmap PNG (16-bit, millimetres).
    pub heightmap_png: Vec<u8>,
    /// The language goal.
    pub goal: String,
    /// Pick suction pose: x, y (metres), yaw (radians).
    pub pick: [f64; 3],
    /// Place suction pose.
    pub place: [f64; 3],
    /// Scene seed.
    pub seed: i64,
}

/// A dataset's demos and what the trainer needs of its task.
pub struct Dataset {
    /// Its folder.
    pub dir: PathBuf,
    /// Task name.
    pub task: String,
    /// Operation names, by id.
    pub operations: Vec<String>,
    /// Every transition's goal (the vocabulary comes from these).
    pub goals: Vec<String>,
    /// Successful demos, in shard order.
    pub demos: Vec<Demo>,
}

fn yaw_of(q: &[f32]) -> f64 {
    // The tip points down: its x axis, turned, gives the yaw.
    let (x, y, z, w) = (
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
        f64::from(q[3]),
    );
    let xx = 1.0 - 2.0 * (y * y + z * z);
    let xy = 2.0 * (x * y + z * w);
    xy.atan2(xx)
}

fn column<'a, T: 'static>(
    batch: &'a arrow_array::RecordBatch,
    name: &str,
    shard: &Path,
) -> anyhow::Result<&'a T> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .with_context(|| {
            format!(
                "{}: no usable `{name}` column; is it a leap dataset?",
                shard.display()
            )
        })
}

fn image_bytes<'a>(
    batch: &'a arrow_array::RecordBatch,
    name: &str,
    shard: &Path,
) -> anyhow::Result<&'a BinaryArray> {
    column::<StructArray>(batch, name, shard)?
        .column(0)
        .as_any()
        .downcast_ref::<BinaryArray>()
        .with_context(|| format!("{}: `{name}` holds no PNG bytes", shard.display()))
}

/// Reads the successful demos of the dataset in `dir`.
pub fn load(dir: &Path) -> anyhow::Result<Dataset> {
    let Some(manifest) = Manifest::read(dir)? else {
        bail!(
            "{} has no manifest.json: it is not a finished leap dataset (build one with `coordinator submit`)",
            dir.display()
        );
    };
    manifest.require_primitive(dir, "trainer")?;
    let smsl_path = dir.join(&manifest.smsl);
    let smsl: leap_common::smsl::Smsl = serde_json::from_slice(
        &std::fs::read(&smsl_path)
            .with_context(|| format!("cannot read {}", smsl_path.display()))?,
    )
    .with_context(|| format!("{} is not an SMSL file", smsl_path.display()))?;
    let mut demos = Vec::new();
    const WANTED: [&str; 6] = [
        "observation.image",
        "observation.heightmap",
        "action",
        "goal",
        "success",
        "seed",
    ];
    for shard in &manifest.shards {
        let path = dir.join(&shard.path);
        let file = File::open(&path).with_context(|| format!("cannot open {}", path.display()))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).with_context(|| {
            format!(
                "{} is not a readable shard; run `coordinator verify`",
                path.display()
            )
        })?;
        // Only the columns the trainer reads: camera views stay on disk.
        let mask = leap_dataset::shard::only_columns(&builder, &WANTED);
        for batch in builder.with_projection(mask).build()? {
            let batch = batch.with_context(|| format!("cannot read {}", path.display()))?;
            let colour = image_bytes(&batch, "observation.image", &path)?;
            let height = image_bytes(&batch, "observation.heightmap", &path)?;
            let action = column::<FixedSizeListArray>(&batch, "action", &path)?;
            let values = action
                .values()
                .as_any()
                .downcast_ref::<Float32Array>()
                .with_context(|| format!("{}: the action is not float32", path.display()))?;
            let goal = column::<StringArray>(&batch, "goal", &path)?;
            let success = column::<BooleanArray>(&batch, "success", &path)?;
            let seed = column::<Int64Array>(&batch, "seed", &path)?;
            for i in 0..batch.num_rows() {
                if !success.value(i) {
                    continue;
                }
                let a = &values.values()[i * 14..(i + 1) * 14];
                demos.push(Demo {
                    colormap_png: colour.value(i).to_vec(),
                    heightmap_png: height.value(i).to_vec(),
                    goal: goal.value(i).to_string(),
                    pick: [f64::from(a[0]), f64::from(a[1]), yaw_of(&a[3..7])],
                    place: [f64::from(a[7]), f64::from(a[8]), yaw_of(&a[10..14])],
                    seed: seed.value(i),
                });
            }
        }
    }
    if demos.is_empty() {
        bail!("{} holds no successful demo to train on", dir.display());
    }
    Ok(Dataset {
        dir: dir.to_path_buf(),
        task: smsl.task.clone(),
        operations: smsl.operations.iter().map(|o| o.name.clone()).collect(),
        goals: smsl.transitions.iter().map(|t| t.goal.clone()).collect(),
        demos,
    })
}

/// A decoded observation at full resolution: RGB and heights in millimetres.
pub struct Decoded {
    /// Row-major RGB.
    pub rgb: Vec<u8>,
    /// Row-major heights, millimetres.
    pub height_mm: Vec<u16>,
}

fn decode_png(bytes: &[u8]) -> anyhow::Result<(png::OutputInfo, Vec<u8>)> {
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes)).read_info()?;
    let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader.next_frame(&mut buf)?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}

/// Decodes a demo's two PNGs.
pub fn decode(demo: &Demo) -> anyhow::Result<Decoded> {
    let (info, rgb) = decode_png(&demo.colormap_png).context("the colour map")?;
    anyhow::ensure!(
        (info.width as usize, info.height as usize) == (COLS, ROWS),
        "a colour map of {}x{}, not {COLS}x{ROWS}",
        info.width,
        info.height
    );
    let (_, raw) = decode_png(&demo.heightmap_png).context("the heightmap")?;
    let height_mm = raw
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    Ok(Decoded { rgb, height_mm })
}

/// Heights in metres (as the simulator renders them) to the PNG's millimetres.
pub fn to_mm(metres: &[f32]) -> Vec<u16> {
    metres
        .iter()
        .map(|&m| (f64::from(m) / 1e-3).round().clamp(0.0, 65535.0) as u16)
        .collect()
}

/// The network input of an observation at model scale, channels first:
/// normalised RGB, then the normalised height three times. Colour is averaged
/// over each `scale` x `scale` block, height is its maximum (thin rods survive).
pub fn input(d: &Decoded, scale: usize) -> Vec<f32> {
    let (rows, cols) = (ROWS / scale, COLS / scale);
    let plane = rows * cols;
    let mut out = vec![0f32; CHANNELS as usize * plane];
    for r in 0..rows {
        for c in 0..cols {
            let mut sum = [0u32; 3];
            let mut top = 0u16;
            for dr in 0..scale {
                for dc in 0..scale {
                    let i = (r * scale + dr) * COLS + c * scale + dc;
                    for (k, s) in sum.iter_mut().enumerate() {
                        *s += u32::from(d.rgb[i * 3 + k]);
                    }
                    top = top.max(d.height_mm[i]);
                }
            }
            let n = (scale * scale) as f32;
            let o = r * cols + c;
            for k in 0..3 {
                out[k * plane + o] = (sum[k] as f32 / n / 255.0 - COLOR_MEAN) / COLOR_STD;
            }
            let h = (f32::from(top) / 1000.0 - HEIGHT_MEAN) / HEIGHT_STD;
            for k in 3..6 {
                out[k * plane + o] = h;
            }
        }
    }
    out
}

/// The model pixel (row, col) of a table point.
pub fn pixel_of(x: f64, y: f64, scale: usize) -> (i64, i64) {
    let s = PIXEL_M * scale as f64;
    (((y - Y0) / s).floor() as i64, ((x - X0) / s).floor() as i64)
}

/// The table point at the centre of model pixel (row, col).
pub fn point_of(row: i64, col: i64, scale: usize) -> (f64, f64) {
    let s = PIXEL_M * scale as f64;
    (X0 + (col as f64 + 0.5) * s, Y0 + (row as f64 + 0.5) * s)
}

/// The yaw bin of a turn of `delta` radians among `rotations` bins.
pub fn rotation_bin(delta: f64, rotations: i64) -> i64 {
    let turn = delta.rem_euclid(std::f64::consts::TAU);
    ((turn / (std::f64::consts::TAU / rotations as f64)).round() as i64).rem_euclid(rotations)
}

/// One training example at model scale.
pub struct Example {
    /// Network input, channels first.
    pub input: Vec<f32>,
    /// Goal word ids, padded.
    pub tokens: Vec<i64>,
    /// Pick pixel.
    pub pick: (i64, i64),
    /// Place pixel.
    pub place: (i64, i64),
    /// Place yaw bin.
    pub rotation: i64,
}

/// Builds an example from a demo, applying an SE(2) transform of the image and
/// labels together (`angle` radians about the image centre, then `shift`
/// pixels), or `None` if the transform would move a label off the image.
pub fn example(
    demo: &Demo,
    decoded: &Decoded,
    vocab: &Vocabulary,
    model: &ModelConfig,
    angle: f64,
    shift: (i64, i64),
) -> Option<Example> {
    let scale = model.scale;
    let (rows, cols) = model.image_size();
    let base = input(decoded, scale);
    let (cy, cx) = ((rows as f64 - 1.0) / 2.0, (cols as f64 - 1.0) / 2.0);
    let (sin, cos) = angle.sin_cos();
    // Forward: where a pixel of the original lands.
    let forward = |(r, c): (i64, i64)| -> (i64, i64) {
        let (dy, dx) = (r as f64 - cy, c as f64 - cx);
        let (ny, nx) = (sin * dx + cos * dy + cy, cos * dx - sin * dy + cx);
        (ny.round() as i64 + shift.0, nx.round() as i64 + shift.1)
    };
    let inside = |(r, c): (i64, i64)| r >= 0 && r < rows && c >= 0 && c < cols;
    let pick = forward(pixel_of(demo.pick[0], demo.pick[1], scale));
    let place = forward(pixel_of(demo.place[0], demo.place[1], scale));
    if !inside(pick) || !inside(place) {
        return None;
    }
    let image = if angle == 0.0 && shift == (0, 0) {
        base
    } else {
        // Inverse mapping, nearest neighbour: heights stay exact.
        let plane = (rows * cols) as usize;
        let mut out = vec![0f32; base.len()];
        // Outside the original, the empty table: the colour and height of 0.
        let empty = [
            -COLOR_MEAN / COLOR_STD,
            -COLOR_MEAN / COLOR_STD,
            -COLOR_MEAN / COLOR_STD,
            -HEIGHT_MEAN / HEIGHT_STD,
            -HEIGHT_MEAN / HEIGHT_STD,
            -HEIGHT_MEAN / HEIGHT_STD,
        ];
        for r in 0..rows {
            for c in 0..cols {
                let (dy, dx) = ((r - shift.0) as f64 - cy, (c - shift.1) as f64 - cx);
                let (sy, sx) = (-sin * dx + cos * dy + cy, cos * dx + sin * dy + cx);
                let (sr, sc) = (sy.round() as i64, sx.round() as i64);
                let o = (r * cols + c) as usize;
                for k in 0..CHANNELS as usize {
                    out[k * plane + o] = if inside((sr, sc)) {
                        base[k * plane + (sr * cols + sc) as usize]
                    } else {
                        empty[k]
                    };
                }
            }
        }
        out
    };
    Some(Example {
        input: image,
        tokens: vocab.encode(&demo.goal, model.max_words as usize),
        pick,
        place,
        rotation: rotation_bin(demo.place[2] - demo.pick[2], model.rotations),
    })
}

/// A batch, as flat arrays the model turns into tensors.
pub struct Batch {
    /// `[B, 6, H, W]`.
    pub inputs: Vec<f32>,
    /// `[B, L]`.
    pub tokens: Vec<i64>,
    /// Pick pixels (row, col).
    pub picks: Vec<(i64, i64)>,
    /// Place targets: `rotation * H * W + row * W + col`.
    pub places: Vec<i64>,
    /// Samples.
    pub len: usize,
}

impl Batch {
    fn of(examples: &[Example], model: &ModelConfig) -> Batch {
        let (rows, cols) = model.image_size();
        let mut b = Batch {
            inputs: Vec::with_capacity(
                examples.len() * examples.first().map_or(0, |e| e.input.len()),
            ),
            tokens: Vec::new(),
            picks: Vec::new(),
            places: Vec::new(),
            len: examples.len(),
        };
        for e in examples {
            b.inputs.extend_from_slice(&e.input);
            b.tokens.extend_from_slice(&e.tokens);
            b.picks.push(e.pick);
            b.places
                .push(e.rotation * rows * cols + e.place.0 * cols + e.place.1);
        }
        b
    }
}

/// The RNG of step `step`: batches depend on (seed, step) alone, so a resumed
/// run sees exactly the batches an uninterrupted one would.
fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(17))
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller.
    let u = ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let v = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// The batch of `step`: samples drawn from `pool`, each augmented.
pub fn batch_of(
    step: u64,
    demos: &[Demo],
    pool: &[usize],
    vocab: &Vocabulary,
    model: &ModelConfig,
    train: &TrainConfig,
) -> anyhow::Result<Batch> {
    let mut rng = step_rng(train.seed, step);
    let mut examples = Vec::with_capacity(train.batch);
    while examples.len() < train.batch {
        let demo = &demos[pool[(rng.next_u64() % pool.len() as u64) as usize]];
        let decoded = decode(demo)?;
        let mut made = None;
        for _ in 0..10 {
            let angle = (normal(&mut rng) * train.rotate_deg).to_radians();
            let span = (2 * train.shift_px + 1) as u64;
            let shift = (
                (rng.next_u64() % span) as i64 - train.shift_px,
                (rng.next_u64() % span) as i64 - train.shift_px,
            );
            made = example(demo, &decoded, vocab, model, angle, shift);
            if made.is_some() {
                break;
            }
        }
        let e = match made {
            Some(e) => e,
            None => example(demo, &decoded, vocab, model, 0.0, (0, 0)).with_context(|| {
                format!(
                    "a demo of `{}` has its pick or place off the image",
                    demo.goal
                )
            })?,
        };
        examples.push(e);
    }
    Ok(Batch::of(&examples, model))
}

/// The examples of `indices`, unaugmented, in batches (validation).
pub fn plain_batches(
    demos: &[Demo],
    indices: &[usize],
    vocab: &Vocabulary,
    model: &ModelConfig,
    size: usize,
) -> anyhow::Result<Vec<Batch>> {
    let mut out = Vec::new();
    for chunk in indices.chunks(size.max(1)) {
        let mut examples = Vec::new();
        for &i in chunk {
            let d = &demos[i];
            if let Some(e) = example(d, &decode(d)?, vocab, model, 0.0, (0, 0)) {
                examples.push(e);
            }
        }
        if !examples.is_empty() {
            out.push(Batch::of(&examples, model));
        }
    }
    Ok(out)
}

/// Loader threads: thread `k` of `n` makes the batches of steps `first + k`,
/// `first + k + n`, ..., a few ahead; `next` hands them out in step order.
pub struct Loader {
    channels: Vec<Receiver<anyhow::Result<Batch>>>,
    next: usize,
}

impl Loader {
    /// Starts `train.loaders` threads for steps `first..`.
    pub fn start(
        first: u64,
        demos: Arc<Vec<Demo>>,
        pool: Arc<Vec<usize>>,
        vocab: Arc<Vocabulary>,
        model: ModelConfig,
        train: TrainConfig,
    ) -> anyhow::Result<Loader> {
        let n = train.loaders.max(1);
        let mut channels = Vec::new();
        for k in 0..n {
            let (tx, rx): (SyncSender<anyhow::Result<Batch>>, _) = sync_channel(2);
            let (demos, pool, vocab, model, train) = (
                demos.clone(),
                pool.clone(),
                vocab.clone(),
                model.clone(),
                train.clone(),
            );
            std::thread::Builder::new()
                .name(format!("leap-loader-{k}"))
                .spawn(move || {
                    let mut step = first + k as u64;
                    while step < train.steps {
                        let b = batch_of(step, &demos, &pool, &vocab, &model, &train);
                        if tx.send(b).is_err() {
                            return;
                        }
                        step += n as u64;
                    }
                })
                .context("cannot start a loader thread")?;
            channels.push(rx);
        }
        Ok(Loader { channels, next: 0 })
    }

    /// The next step's batch.
    pub fn next_batch(&mut self) -> anyhow::Result<Batch> {
        let k = self.next % self.channels.len();
        self.next += 1;
        self.channels[k]
            .recv()
            .map_err(|_| anyhow::anyhow!("a loader thread stopped"))?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixels_and_points_agree() {
        for scale in [1, 2] {
            let (r, c) = pixel_of(0.5, 0.1, scale);
            let (x, y) = point_of(r, c, scale);
            assert!(
                (x - 0.5).abs() <= PIXEL_M * scale as f64
                    && (y - 0.1).abs() <= PIXEL_M * scale as f64
            );
        }
        assert_eq!(pixel_of(0.25, -0.5, 1), (0, 0));
        assert_eq!(pixel_of(0.749, 0.499, 1), (319, 159));
    }

    #[test]
    fn rotation_bins_wrap() {
        assert_eq!(rotation_bin(0.0, 8), 0);
        assert_eq!(rotation_bin(std::f64::consts::FRAC_PI_4, 8), 1);
        assert_eq!(rotation_bin(-std::f64::consts::FRAC_PI_4, 8), 7);
        assert_eq!(rotation_bin(6.2, 8), 0);
        assert_eq!(rotation_bin(1.0, 1), 0);
    }
}
