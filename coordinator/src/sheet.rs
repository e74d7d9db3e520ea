//! The contact sheet: sample colour maps of a dataset with their goals
//! underneath, for `coordinator inspect --contact-sheet` and the service's
//! status page.

use std::fs::File;

use anyhow::{Context, bail};
use arrow_array::{Array, BinaryArray, StringArray, StructArray};
use leap_dataset::manifest::Manifest;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

/// Tiles on a contact sheet.
const SHEET_TILES: usize = 12;
const SHEET_COLUMNS: usize = 4;

/// Samples spread over the dataset: (colour map PNG, goal).
fn samples(dir: &std::path::Path, m: &Manifest) -> anyhow::Result<Vec<(Vec<u8>, String)>> {
    let mut all = Vec::new();
    let step = (m.shards.len() / SHEET_TILES).max(1);
    for shard in m.shards.iter().step_by(step) {
        let path = dir.join(&shard.path);
        let file = File::open(&path).with_context(|| format!("cannot open {}", path.display()))?;
        let corrupt = || {
            format!(
                "shard {} cannot be read; run `coordinator verify {}`",
                path.display(),
                dir.display()
            )
        };
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .and_then(|b| b.build())
            .with_context(corrupt)?;
        for batch in reader {
            let batch = batch.with_context(corrupt)?;
            let images = batch
                .column_by_name("observation.image")
                .and_then(|c| c.as_any().downcast_ref::<StructArray>())
                .context("no observation.image column")?;
            let bytes = images
                .column(0)
                .as_any()
                .downcast_ref::<BinaryArray>()
                .context("image bytes are not binary")?;
            let goals = batch
                .column_by_name("goal")
                .and_then(|c| c.as_any().downcast_ref::<StringArray>())
                .context("no goal column")?;
            let per_shard = SHEET_TILES.div_ceil(m.shards.len().clamp(1, SHEET_TILES));
            let stride = (bytes.len() / per_shard).max(1);
            for i in (0..bytes.len()).step_by(stride).take(per_shard) {
                all.push((bytes.value(i).to_vec(), goals.value(i).to_string()));
            }
        }
        if all.len() >= SHEET_TILES {
            break;
        }
    }
    all.truncate(SHEET_TILES);
    Ok(all)
}

/// Tiles colour maps in a grid with each goal written underneath (8x8 bitmap font).
pub fn contact_sheet(dir: &std::path::Path, m: &Manifest) -> anyhow::Result<Vec<u8>> {
    m.require_primitive(dir, "the contact sheet")?;
    let samples = samples(dir, m)?;
    if samples.is_empty() {
        bail!("the dataset has no demos to show");
    }
    let decoded: Vec<(usize, usize, Vec<u8>, String)> = samples
        .into_iter()
        .map(|(png_bytes, goal)| {
            let image = crate::images::decode(&png_bytes, &format!("a colour map of `{goal}`"))?;
            Ok((image.width, image.height, image.samples, goal))
        })
        .collect::<anyhow::Result<_>>()?;
    let (tw, th) = (decoded[0].0, decoded[0].1);
    let caption_lines = 4;
    let cell_w = tw.max(26 * 8) + 8;
    let cell_h = th + caption_lines * 10 + 8;
    let cols = SHEET_COLUMNS.min(decoded.len());
    let rows = decoded.len().div_ceil(cols);
    let (w, h) = (cols * cell_w, rows * cell_h);
    let mut img = vec![255u8; w * h * 3];
    for (k, (iw, ih, pixels, goal)) in decoded.iter().enumerate() {
        let (ox, oy) = ((k % cols) * cell_w + 4, (k / cols) * cell_h + 4);
        for y in 0..*ih.min(&th) {
            for x in 0..*iw.min(&tw) {
                let src = (y * iw + x) * 3;
                let dst = ((oy + y) * w + ox + x) * 3;
                img[dst..dst + 3].copy_from_slice(&pixels[src..src + 3]);
            }
        }
        draw_text(
            &mut img,
            w,
            ox,
            oy + th + 4,
            cell_w / 8 - 1,
            caption_lines,
            goal,
        );
    }
    png_rgb(w, h, &img)
}

/// An 8-bit RGB PNG of `rgb`.
fn png_rgb(width: usize, height: usize, rgb: &[u8]) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width as u32, height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .context("cannot encode the contact sheet")?;
    writer
        .write_image_data(rgb)
        .context("cannot encode the contact sheet")?;
    writer.finish().context("cannot encode the contact sheet")?;
    Ok(out)
}

/// Writes `text` in black, wrapped at `width` characters, at most `lines` lines.
fn draw_text(
    img: &mut [u8],
    stride: usize,
    x0: usize,
    y0: usize,
    width: usize,
    lines: usize,
    text: &str,
) {
    use font8x8::UnicodeFonts;
    let mut line = 0;
    let mut col = 0;
    for word in text.split(' ') {
        if col > 0 && col + word.len() > width {
            line += 1;
            col = 0;
        }
        if line >= lines {
            return;
        }
        for ch in word.chars().chain(std::iter::once(' ')) {
            if col >= width {
                break;
            }
            if let Some(glyph) = font8x8::BASIC_FONTS.get(ch) {
                for (gy, bits) in glyph.iter().enumerate() {
                    for gx in 0..8 {
                        if bits >> gx & 1 == 1 {
                            let (x, y) = (x0 + col * 8 + gx, y0 + line * 10 + gy);
                            let i = (y * stride + x) * 3;
                            if i + 3 <= img.len() {
                                img[i..i + 3].copy_from_slice(&[0, 0, 0]);
                            }
                        }
                    }
                }
            }
            col += 1;
        }
    }
}
