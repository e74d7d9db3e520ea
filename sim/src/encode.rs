//! PNG encoding of rendered images, the dominant cost of a build with cameras at
//! the png crate's default settings (zlib level 6, adaptive filters).
//!
//! Images are written with fdeflate's PNG-tuned DEFLATE and the Paeth row filter
//! ([`SETTING`]): on our observations about 6x faster than the default (zlib
//! level 6) for files 1.9x larger, as small as zlib's fastest level, which is
//! slower, and as small as adaptive filters, which try all five filters on
//! every row (`cargo bench -p leap-sim --bench encode`; figures in
//! docs/BENCHMARKS.md). Decoders see ordinary PNGs.

pub use png::{DeflateCompression, Filter};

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
    // One multiplication per sample into a buffer sized up front: the loop
    // vectorises (a division and a push per sample cost 2 ms a view).
    // Adding a half and truncating rounds as `round` does for the values kept
    // (negatives clamp to 0 either way) without a libm call per sample.
    let per_metre = 1.0 / unit_m;
    let mut data = vec![0u16; metres.len()];
    for (out, &m) in data.iter_mut().zip(metres) {
        *out = (f64::from(m) * per_metre + 0.5).clamp(0.0, 65535.0) as u16;
    }
    data
}

/// [`units`] as big-endian bytes, a 16-bit PNG's sample layout.
pub fn depth_units(metres: &[f32], unit_m: f64) -> Vec<u8> {
    big_endian(&units(metres, unit_m))
}

/// 16-bit samples as big-endian bytes, into a buffer sized up front.
fn big_endian(samples: &[u16]) -> Vec<u8> {
    let mut data = vec![0u8; samples.len() * 2];
    for (out, v) in data.chunks_exact_mut(2).zip(samples) {
        out.copy_from_slice(&v.to_be_bytes());
    }
    data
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
    {
        let mut encoder = png::Encoder::new(&mut out, width as u32, height as u32);
        encoder.set_color(color);
        encoder.set_depth(depth);
        encoder.set_deflate_compression(setting.deflate);
        encoder.set_filter(setting.filter);
        // Encoding into memory with matching sizes cannot fail.
        let mut writer = encoder.write_header().expect("PNG header into memory");
        writer.write_image_data(data).expect("PNG data into memory");
    }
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
            .chain([f32::NAN, -1.0, 0.0004999, 0.0005, 70.0, 65.535])
            .collect();
        let expected: Vec<u16> = metres
            .iter()
            .map(|&m| (f64::from(m) * 1e3).round().clamp(0.0, 65535.0) as u16)
            .collect();
        assert_eq!(units(&metres, 1e-3), expected);
    }
}
