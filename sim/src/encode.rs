//! PNG encoding of rendered images, the dominant cost of a build with cameras at
//! the png crate's default settings (zlib level 6, adaptive filters).
//!
//! Images are written with fdeflate's PNG-tuned DEFLATE and the Paeth row filter
//! ([`SETTING`]): on our observations about 6x faster than the default (zlib
//! level 6) for files 1.9x larger, as small as zlib's fastest level, which is
//! slower, and as small as adaptive filters, which try all five filters on
//! every row (`cargo bench -p leap-sim --bench encode`; figures in
//! docs/BENCHMARKS.md). Decoders see ordinary PNGs.
//!
//! A camera view is mostly its table view, the same in every demo: [`png_over`]
//! writes the same file from the table's filtered and coded rows
//! ([`coded_base`], once) and filters and codes again only what the scene
//! drew, as fdeflate codes the rows the png crate gives it (the bytes are
//! tested equal; [`crate::deflate_rows`]).

pub use png::{DeflateCompression, Filter};

use crate::deflate_rows::CodedRows;

/// How a PNG is compressed: the DEFLATE coder and the row filter.
#[derive(Clone, Copy, Debug)]
pub struct Setting {
    /// The DEFLATE coder and level.
    pub deflate: DeflateCompression,
    /// The row filter.
    pub filter: Filter,
}

impl Setting {
    /// The png crate's default (zlib level 6, adaptive filters): what datasets
    /// were written with before.
    pub const DEFAULT: Setting = Setting {
        deflate: DeflateCompression::Level(6),
        filter: Filter::Adaptive,
    };
    /// fdeflate's PNG-tuned coder with adaptive filters.
    pub const FDEFLATE_ADAPTIVE: Setting = Setting {
        deflate: DeflateCompression::FdeflateUltraFast,
        filter: Filter::Adaptive,
    };
    /// fdeflate's PNG-tuned coder with the Paeth filter on every row: as small
    /// as adaptive filters on our images, without trying five filters a row.
    pub const FDEFLATE_PAETH: Setting = Setting {
        deflate: DeflateCompression::FdeflateUltraFast,
        filter: Filter::Paeth,
    };
    /// fdeflate with the Sub filter: the cheapest filter, larger files.
    pub const FDEFLATE_SUB: Setting = Setting {
        deflate: DeflateCompression::FdeflateUltraFast,
        filter: Filter::Sub,
    };
    /// zlib's fastest level with adaptive filters.
    pub const LEVEL1: Setting = Setting {
        deflate: DeflateCompression::Level(1),
        filter: Filter::Adaptive,
    };
    /// Stored, unfiltered.
    pub const NONE: Setting = Setting {
        deflate: DeflateCompression::NoCompression,
        filter: Filter::NoFilter,
    };
}

/// The setting every image of a dataset is written with.
pub const SETTING: Setting = Setting::FDEFLATE_PAETH;

/// Encodes 8-bit RGB as PNG.
pub fn png_rgb(width: usize, height: usize, rgb: &[u8]) -> Vec<u8> {
    encode(
        width,
        height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        rgb,
        SETTING,
    )
}

/// Encodes metres as a 16-bit grey PNG in units of `unit_m` (both depth and
/// heights: 1 mm, LeRobot's "mm" depth unit).
pub fn png_depth(width: usize, height: usize, metres: &[f32], unit_m: f64) -> Vec<u8> {
    png_units(width, height, &units(metres, unit_m))
}

/// Encodes 16-bit samples (from [`units`]) as a grey PNG.
pub fn png_units(width: usize, height: usize, samples: &[u16]) -> Vec<u8> {
    encode(
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &big_endian(samples),
        SETTING,
    )
}

/// Encodes 8-bit grey as PNG.
pub fn png_grey(width: usize, height: usize, grey: &[u8]) -> Vec<u8> {
    encode(
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        grey,
        SETTING,
    )
}

/// Metres as whole units of `unit_m`, rounded and clamped to 16 bits: the
/// samples a depth PNG stores.
pub fn units(metres: &[f32], unit_m: f64) -> Vec<u16> {
    let mut data = vec![0u16; metres.len()];
    units_into(metres, unit_m, &mut data);
    data
}

/// [`units`] into `out` (as long as `metres`).
pub fn units_into(metres: &[f32], unit_m: f64, out: &mut [u16]) {
    // One multiplication per sample: the loop vectorises (a division and a
    // push per sample cost 2 ms a view). Adding a half and truncating rounds
    // as `round` does for the values kept (negatives clamp to 0 either way)
    // without a libm call per sample.
    assert_eq!(metres.len(), out.len());
    let per_metre = 1.0 / unit_m;
    for (out, &m) in out.iter_mut().zip(metres) {
        *out = (f64::from(m) * per_metre + 0.5).clamp(0.0, 65535.0) as u16;
    }
}

/// [`units`] as big-endian bytes, a 16-bit PNG's sample layout.
pub fn depth_units(metres: &[f32], unit_m: f64) -> Vec<u8> {
    big_endian(&units(metres, unit_m))
}

/// 16-bit samples as big-endian bytes, into a buffer sized up front.
pub fn big_endian(samples: &[u16]) -> Vec<u8> {
    let mut data = vec![0u8; samples.len() * 2];
    for (out, v) in data.chunks_exact_mut(2).zip(samples) {
        out.copy_from_slice(&v.to_be_bytes());
    }
    data
}

/// [`png_rgb`] of an image drawn over `base` ([`coded_base`] of its
/// colours) in `spans` (see [`png_over`]).
pub fn png_rgb_over(width: usize, rgb: &[u8], base: &CodedRows, spans: &[[usize; 2]]) -> Vec<u8> {
    png_over(
        width,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        rgb,
        base,
        spans,
    )
}

/// [`png_units`] of 16-bit samples, given as their [`big_endian`] bytes,
/// drawn over `base` ([`coded_base`] of others' bytes) in `spans` (see
/// [`png_over`]).
pub fn png_bytes_over(
    width: usize,
    samples_be: &[u8],
    base: &CodedRows,
    spans: &[[usize; 2]],
) -> Vec<u8> {
    png_over(
        width,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        samples_be,
        base,
        spans,
    )
}

/// A base image of `width` pixels of `bpp` bytes for [`png_over`]: its
/// [`paeth_rows`], DEFLATE-coded once.
pub fn coded_base(width: usize, bpp: usize, data: &[u8]) -> CodedRows {
    CodedRows::new(paeth_rows(width, bpp, data), width * bpp + 1)
}

/// Paeth-filtered rows of a raw image of `width` pixels of `bpp` bytes, each
/// row led by its filter byte: what a PNG at [`SETTING`] compresses. The
/// table's view is filtered once, and an image drawn over it refilters only
/// what its spans touch ([`png_over`]).
pub fn paeth_rows(width: usize, bpp: usize, data: &[u8]) -> Vec<u8> {
    let row = width * bpp;
    assert!(row > 0 && data.len().is_multiple_of(row));
    let mut out = vec![0u8; data.len() / row * (row + 1)];
    for (y, filtered) in out.chunks_exact_mut(row + 1).enumerate() {
        filtered[0] = png::Filter::Paeth as u8;
        let prev = y.checked_sub(1).map(|p| &data[p * row..y * row]);
        paeth(
            bpp,
            prev,
            &data[y * row..(y + 1) * row],
            &mut filtered[1..],
            0..row,
        );
    }
    out
}

/// The Paeth filter (PNG specification, section 9.2) of bytes `range` of a
/// row `cur` below `prev` (none for the first row) into `out`, which holds
/// those bytes only.
fn paeth(
    bpp: usize,
    prev: Option<&[u8]>,
    cur: &[u8],
    out: &mut [u8],
    range: std::ops::Range<usize>,
) {
    let zeros;
    let prev = match prev {
        Some(p) => p,
        None => {
            zeros = vec![0u8; cur.len()];
            &zeros
        }
    };
    let predict = |a: u8, b: u8, c: u8| {
        let (a16, b16, c16) = (i16::from(a), i16::from(b), i16::from(c));
        // |p - a|, |p - b|, |p - c| for p = a + b - c.
        let (pa, pb, pc) = (
            (b16 - c16).abs(),
            (a16 - c16).abs(),
            (a16 + b16 - 2 * c16).abs(),
        );
        if pa <= pb && pa <= pc {
            a
        } else if pb <= pc {
            b
        } else {
            c
        }
    };
    let (start, end) = (range.start, range.end);
    // The first pixel has no left neighbour: a and c are 0.
    for i in start..end.min(bpp) {
        out[i - start] = cur[i].wrapping_sub(predict(0, prev[i], 0));
    }
    let from = start.max(bpp);
    if from < end {
        // No dependence between iterations: the loop vectorises.
        let (left, up_left) = (&cur[from - bpp..end - bpp], &prev[from - bpp..end - bpp]);
        for ((((o, &x), &b), &a), &c) in out[from - start..end - start]
            .iter_mut()
            .zip(&cur[from..end])
            .zip(&prev[from..end])
            .zip(left)
            .zip(up_left)
        {
            *o = x.wrapping_sub(predict(a, b, c));
        }
    }
}

/// The PNG of `data` (rows of `width` pixels of `color` at `depth`) when it
/// equals the image `base` was coded from ([`coded_base`]) but for the pixels
/// `spans[y] = [start, end)` of each row `y`: the same bytes as encoding it
/// whole at [`SETTING`], with only the touched pixels filtered and coded again
/// (a pixel's filtered value depends on it, its left neighbour and the two
/// above them; DEFLATE's bits elsewhere are the base's, see
/// [`crate::deflate_rows`]).
pub fn png_over(
    width: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    base: &CodedRows,
    spans: &[[usize; 2]],
) -> Vec<u8> {
    // The rows are written as the png crate writes them at this setting: one
    // `write_data` per filtered row, stored blocks if those come out smaller.
    const { assert!(matches!(SETTING.filter, Filter::Paeth)) };
    let bpp = color.samples() * (depth as usize).div_ceil(8);
    let row = width * bpp;
    let height = spans.len();
    assert!(data.len() == row * height && base.rows().len() == (row + 1) * height);
    let mut stream = base.stream();
    let mut window = Vec::with_capacity(row + 1);
    for y in 0..height {
        let touched = |s: [usize; 2]| (s[0] < s[1]).then_some([s[0], (s[1] + 1).min(width)]);
        let here = touched(spans[y]);
        let above = y.checked_sub(1).and_then(|p| touched(spans[p]));
        let span = match (here, above) {
            (Some(a), Some(b)) => Some([a[0].min(b[0]), a[1].max(b[1])]),
            (a, b) => a.or(b),
        };
        let Some([x0, x1]) = span else {
            stream.row(y);
            continue;
        };
        // Bytes of the filtered row, after its filter byte.
        let changed = 1 + x0 * bpp..1 + x1 * bpp;
        let coded = base.window(changed.clone());
        window.clear();
        window.extend_from_slice(&base.rows()[y * (row + 1)..][coded.clone()]);
        let prev = y.checked_sub(1).map(|p| &data[p * row..y * row]);
        paeth(
            bpp,
            prev,
            &data[y * row..(y + 1) * row],
            &mut window[changed.start - coded.start..changed.end - coded.start],
            x0 * bpp..x1 * bpp,
        );
        stream.row_over(y, coded.start, &window);
    }
    let mut zlib = stream.finish();
    if zlib.len() > fdeflate::StoredOnlyCompressor::<()>::compressed_size((row + 1) * height) {
        let mut stored = fdeflate::StoredOnlyCompressor::new(std::io::Cursor::new(Vec::new()))
            .expect("into memory");
        for line in data.chunks(row) {
            stored.write_data(&[0]).expect("into memory");
            stored.write_data(line).expect("into memory");
        }
        zlib = stored.finish().expect("into memory").into_inner();
    }
    let mut out = Vec::new();
    // Dropping the writer writes IEND.
    header(&mut out, width, height, color, depth, SETTING)
        .write_chunk(png::chunk::IDAT, &zlib)
        .expect("PNG data into memory");
    out
}

/// A PNG writer into `out` with its header written: the chunks that follow
/// are the image data.
fn header(
    out: &mut Vec<u8>,
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    setting: Setting,
) -> png::Writer<&mut Vec<u8>> {
    let mut encoder = png::Encoder::new(out, width as u32, height as u32);
    encoder.set_color(color);
    encoder.set_depth(depth);
    encoder.set_deflate_compression(setting.deflate);
    encoder.set_filter(setting.filter);
    // Encoding into memory with matching sizes cannot fail.
    encoder.write_header().expect("PNG header into memory")
}

/// Encodes raw samples with an explicit setting (benchmarks compare them).
pub fn encode(
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    setting: Setting,
) -> Vec<u8> {
    let mut out = Vec::new();
    header(&mut out, width, height, color, depth, setting)
        .write_image_data(data)
        .expect("PNG data into memory");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(bytes: &[u8]) -> (png::OutputInfo, Vec<u8>) {
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .expect("a PNG");
        let mut buf = vec![0; reader.output_buffer_size().expect("a size")];
        let info = reader.next_frame(&mut buf).expect("a frame");
        buf.truncate(info.buffer_size());
        (info, buf)
    }

    /// Fast compression is lossless: what is decoded is what was encoded, and
    /// depth comes back in whole millimetres.
    #[test]
    fn fast_pngs_decode_to_the_same_samples() {
        let (w, h) = (37, 23);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let (info, back) = decode(&png_rgb(w, h, &rgb));
        assert_eq!((info.width, info.height), (w as u32, h as u32));
        assert_eq!(back, rgb);
        let metres: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.0007).collect();
        let (info, back) = decode(&png_depth(w, h, &metres, 1e-3));
        assert_eq!(info.bit_depth, png::BitDepth::Sixteen);
        let mm: Vec<u16> = back
            .chunks(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(mm[100], (100.0f32 * 0.0007 * 1000.0).round() as u16);
        assert_eq!(back, depth_units(&metres, 1e-3));
    }

    /// Units round to the nearest whole unit and clamp to 16 bits, as
    /// `f64::round` would.
    #[test]
    fn units_round_and_clamp() {
        let metres: Vec<f32> = (0..200_000)
            .map(|i| (i as f32 * 0.000_371).rem_euclid(3.0) - 0.01)
            .chain([
                f32::NAN,
                f32::INFINITY,
                f32::NEG_INFINITY,
                -1.0,
                0.0004999,
                0.0005,
                70.0,
                65.535,
                0.0625,
            ])
            .collect();
        let expected: Vec<u16> = metres
            .iter()
            .map(|&m| (f64::from(m) * 1e3).round().clamp(0.0, 65535.0) as u16)
            .collect();
        assert_eq!(units(&metres, 1e-3), expected);
    }

    /// An image drawn over a base, encoded from the base's filtered rows and
    /// its spans, is the same file, byte for byte, as encoding it whole.
    #[test]
    fn pngs_over_a_base_equal_whole_encodings() {
        let (w, h) = (41usize, 9usize);
        for (color, depth, bpp) in [
            (png::ColorType::Rgb, png::BitDepth::Eight, 3usize),
            (png::ColorType::Grayscale, png::BitDepth::Sixteen, 2),
        ] {
            // A smooth base (most of it compresses), a noisy patch on it.
            let base: Vec<u8> = (0..w * h * bpp).map(|i| (i / bpp / 7) as u8).collect();
            for spans in [
                vec![[0, 0]; h],
                vec![
                    [0, 0],
                    [3, 9],
                    [0, w],
                    [40, 41],
                    [7, 7],
                    [0, 1],
                    [20, 30],
                    [0, 0],
                    [1, 2],
                ],
                vec![[0, w]; h],
            ] {
                let mut image = base.clone();
                for (y, &[x0, x1]) in spans.iter().enumerate() {
                    let (a, b) = ((y * w + x0) * bpp, (y * w + x1.max(x0)) * bpp);
                    for (i, v) in image[a..b].iter_mut().enumerate() {
                        *v = ((a + i) * 7919 % 251) as u8;
                    }
                }
                let over = png_over(w, color, depth, &image, &coded_base(w, bpp, &base), &spans);
                assert_eq!(
                    over,
                    encode(w, h, color, depth, &image, SETTING),
                    "{spans:?}"
                );
                assert_eq!(decode(&over).1, image);
            }
        }
        // Noise that does not compress falls back to stored blocks, as whole.
        let noise: Vec<u8> = (0..w * h * 3)
            .map(|i| ((i * 2654435761usize) >> 13) as u8)
            .collect();
        let spans = vec![[0, w]; h];
        let over = png_over(
            w,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &noise,
            &coded_base(w, 3, &vec![0; w * h * 3]),
            &spans,
        );
        assert_eq!(over, png_rgb(w, h, &noise));
    }
}
