//! `coordinator export`: a dataset in the Ravens / CLIPort episode layout, so
//! their own training code (`cliport/train.py`, `RavensDataset`) reads leap's
//! demos unmodified. Each successful demo becomes one episode
//! ([`leap_dataset::ravens`]); failed ones are left out, as Ravens keeps only
//! episodes whose reward reached 1.

use std::fs::File;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use arrow_array::{
    Array, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch,
    StringArray, StructArray,
};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use leap_dataset::manifest::Manifest;
use leap_dataset::pickle::{self, Py};
use leap_dataset::ravens::{Episode, FIELDS, View};
use leap_dataset::schema::{ACTION_LEN, CAMERAS, colour_key, depth_key};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::json;

use crate::cli::{ExportArgs, ExportFormat};
use crate::images;

/// Rows decoded at a time: each holds six 640x480 images.
const BATCH_ROWS: usize = 8;

/// Writes the export and prints what it wrote.
pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let ExportFormat::Ravens = args.format;
    let Some(m) = Manifest::read(&args.dir)? else {
        bail!(
            "{} has no manifest.json: it is not a finished leap dataset (run coordinator submit)",
            args.dir.display()
        );
    };
    m.require_primitive(&args.dir, "the Ravens export")?;
    let problems = leap_dataset::verify::verify(&args.dir, &m, leap_dataset::verify::Depth::Sizes);
    if let Some(p) = problems.first() {
        bail!(
            "{} does not match its manifest ({p}); run `coordinator verify {}`",
            args.dir.display(),
            args.dir.display()
        );
    }
    let name = args.name.clone().unwrap_or_else(|| m.task.clone());
    for (what, text) in [("--name", &name), ("--split", &args.split)] {
        if text.is_empty() || text.contains(['/', '\\']) || text.starts_with('.') {
            bail!(
                "{what} `{text}` must be a plain folder name part (no slash, not empty, no leading dot)"
            );
        }
    }
    let target = args.out.join(format!("{name}-{}", args.split));
    if target.exists() {
        bail!(
            "{} already exists; remove it, or export to another --out, --name or --split",
            target.display()
        );
    }
    // Everything goes to a hidden folder first, renamed into place at the
    // end: a stopped export leaves no folder a loader would take as whole.
    let partial = args.out.join(format!(".{name}-{}.partial", args.split));
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .with_context(|| format!("cannot remove the stopped export {}", partial.display()))?;
    }
    // A failed export removes what it wrote: nothing half-written is left.
    let (written, failed_skipped) = write_partial(args, &m, &partial).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&partial);
    })?;
    std::fs::rename(&partial, &target)
        .with_context(|| format!("cannot move {} to {}", partial.display(), target.display()))?;
    if args.json {
        leap_common::say!(
            "{}",
            json!({"format": "ravens", "folder": target, "episodes": written,
                   "failed_skipped": failed_skipped, "steps_per_episode": 2})
        )?;
    } else {
        leap_common::say!(
            "{}: {written} episodes (Ravens / CLIPort layout){}",
            target.display(),
            if failed_skipped > 0 {
                format!("; {failed_skipped} failed demos left out")
            } else {
                String::new()
            }
        )?;
    }
    Ok(())
}

/// Writes every episode asked for into `partial`: (written, failed demos skipped).
fn write_partial(args: &ExportArgs, m: &Manifest, partial: &Path) -> anyhow::Result<(usize, u64)> {
    for field in FIELDS {
        std::fs::create_dir_all(partial.join(field))
            .with_context(|| format!("cannot create {}", partial.join(field).display()))?;
    }
    let wanted = args.limit.map_or(m.counts.demos - m.counts.failed, |n| {
        (n as u64).min(m.counts.demos - m.counts.failed)
    });
    let progress = progress_bar(wanted);
    let mut written = 0usize;
    let mut failed_skipped = 0u64;
    'shards: for shard in &m.shards {
        let path = args.dir.join(&shard.path);
        for batch in shard_batches(&path, &args.dir)? {
            for episode in episodes(&batch?, &path)? {
                if args.limit.is_some_and(|n| written >= n) {
                    break 'shards;
                }
                let Some(episode) = episode? else {
                    failed_skipped += 1;
                    continue;
                };
                write_episode(partial, written, &episode)?;
                written += 1;
                progress.inc(1);
            }
        }
    }
    progress.finish_and_clear();
    Ok((written, failed_skipped))
}

fn progress_bar(total: u64) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
    }
    let bar = ProgressBar::new(total);
    if let Ok(style) =
        ProgressStyle::with_template("export {bar:30} {pos}/{len} episodes, {per_sec}, ETA {eta}")
    {
        bar.set_style(style);
    }
    bar
}

fn shard_batches(
    path: &Path,
    dir: &Path,
) -> anyhow::Result<parquet::arrow::arrow_reader::ParquetRecordBatchReader> {
    let corrupt = || {
        format!(
            "shard {} cannot be read; run `coordinator verify {}`",
            path.display(),
            dir.display()
        )
    };
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.with_batch_size(BATCH_ROWS).build())
        .with_context(corrupt)
}

/// Each row of `batch` as an episode, `None` for a failed demo.
fn episodes(
    batch: &RecordBatch,
    path: &Path,
) -> anyhow::Result<Vec<anyhow::Result<Option<Episode>>>> {
    let shard = path.display().to_string();
    let strings = |name| column_as::<StringArray>(batch, name, &shard);
    let ints = |name| column_as::<Int64Array>(batch, name, &shard);
    let image_bytes = |name: String| -> anyhow::Result<BinaryArray> {
        let no_views = || {
            format!(
                "shard {shard} has no camera views (`{name}`): a Ravens episode holds the three \
                 RGB-D views; build the dataset with --set dataset.cameras=true"
            )
        };
        let c = batch.column_by_name(&name).with_context(no_views)?;
        c.as_any()
            .downcast_ref::<StructArray>()
            .and_then(|s| s.column(0).as_any().downcast_ref::<BinaryArray>())
            .cloned()
            .with_context(no_views)
    };
    let mut views = Vec::new();
    for camera in CAMERAS {
        views.push((
            camera,
            image_bytes(colour_key(camera))?,
            image_bytes(depth_key(camera))?,
        ));
    }
    let action = column_as::<FixedSizeListArray>(batch, "action", &shard)?;
    let success = column_as::<BooleanArray>(batch, "success", &shard)?;
    let (goal, operation, from, to) = (
        strings("goal")?,
        strings("operation")?,
        strings("from_name")?,
        strings("to_name")?,
    );
    let (seed, episode_index, transition) =
        (ints("seed")?, ints("episode_index")?, ints("transition")?);
    Ok((0..batch.num_rows())
        .map(|row| {
            if !success.value(row) {
                return Ok(None);
            }
            let values = action.value(row);
            let values = values
                .as_any()
                .downcast_ref::<Float32Array>()
                .filter(|v| v.len() == ACTION_LEN)
                .with_context(|| format!("shard {shard}: an action is not {ACTION_LEN} floats"))?;
            let mut act = [0.0; ACTION_LEN];
            act.copy_from_slice(values.values());
            let what = |kind: &str, camera: &str| {
                format!(
                    "shard {shard}, episode {}: the {kind} of camera {camera}",
                    episode_index.value(row)
                )
            };
            let views = views
                .iter()
                .map(|(camera, rgb, depth)| {
                    view(
                        rgb.value(row),
                        depth.value(row),
                        &what("colour image", camera),
                        &what("depth image", camera),
                    )
                })
                .collect::<anyhow::Result<Vec<View>>>()?;
            Ok(Some(Episode {
                seed: seed.value(row),
                goal: goal.value(row).to_string(),
                action: act,
                views,
                success: true,
                extra_info: vec![
                    ("leap_episode_index", Py::Int(episode_index.value(row))),
                    ("transition", Py::Int(transition.value(row))),
                    ("operation", Py::str(operation.value(row))),
                    ("from_state", Py::str(from.value(row))),
                    ("to_state", Py::str(to.value(row))),
                ],
            }))
        })
        .collect())
}

/// Column `name` of `batch` as an array of type `T` (cheap: arrays share their buffers).
fn column_as<T: Array + Clone + 'static>(
    batch: &RecordBatch,
    name: &str,
    shard: &str,
) -> anyhow::Result<T> {
    let c = batch
        .column_by_name(name)
        .with_context(|| format!("shard {shard} has no `{name}` column"))?;
    c.as_any()
        .downcast_ref::<T>()
        .cloned()
        .with_context(|| format!("shard {shard}: column `{name}` has type {}", c.data_type()))
}

/// One camera's view from its RGB PNG and its 16-bit millimetre depth PNG.
fn view(rgb: &[u8], depth: &[u8], rgb_what: &str, depth_what: &str) -> anyhow::Result<View> {
    let colour = images::decode(rgb, rgb_what)?;
    if colour.channels != 3 || colour.bits != 8 {
        bail!("{rgb_what} is not 8-bit RGB");
    }
    let d = images::decode(depth, depth_what)?;
    let millimetres = d
        .grey16()
        .with_context(|| format!("{depth_what} is not 16-bit grey"))?;
    if (d.width, d.height) != (colour.width, colour.height) {
        bail!(
            "{depth_what} is {}x{}, its colour image {}x{}",
            d.width,
            d.height,
            colour.width,
            colour.height
        );
    }
    Ok(View {
        height: colour.height,
        width: colour.width,
        rgb: colour.samples,
        depth: millimetres
            .into_iter()
            .map(|mm| f32::from(mm) / 1000.0)
            .collect(),
    })
}

fn write_episode(folder: &Path, index: usize, episode: &Episode) -> anyhow::Result<()> {
    let values = episode
        .fields()
        .map_err(|e| anyhow::anyhow!("episode {index}: {e}"))?;
    let name = episode.file_name(index);
    for (field, value) in FIELDS.iter().zip(values) {
        let path: PathBuf = folder.join(field).join(&name);
        let mut out = std::io::BufWriter::new(
            File::create(&path).with_context(|| format!("cannot create {}", path.display()))?,
        );
        pickle::write(&value, &mut out)
            .and_then(|()| std::io::Write::flush(&mut out))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
