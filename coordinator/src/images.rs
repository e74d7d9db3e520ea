//! The PNGs a shard stores, decoded for the commands that look inside them.

use anyhow::Context;

/// A decoded PNG: 8-bit samples as they are, 16-bit ones big-endian (PNG's order).
pub struct Decoded {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Samples per pixel (1 grey, 3 RGB, 4 RGBA).
    pub channels: usize,
    /// Bits per sample.
    pub bits: u8,
    /// Row-major samples.
    pub samples: Vec<u8>,
}

impl Decoded {
    /// 16-bit grey samples as numbers.
    pub fn grey16(&self) -> Option<Vec<u16>> {
        (self.bits == 16 && self.channels == 1).then(|| {
            self.samples
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect()
        })
    }
}

/// Decodes `bytes`; `what` names the image in the error.
pub fn decode(bytes: &[u8], what: &str) -> anyhow::Result<Decoded> {
    let bad = || format!("{what} is not a readable PNG");
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .with_context(bad)?;
    let mut samples = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader.next_frame(&mut samples).with_context(bad)?;
    samples.truncate(info.buffer_size());
    Ok(Decoded {
        width: info.width as usize,
        height: info.height as usize,
        channels: info.color_type.samples(),
        bits: info.bit_depth as u8,
        samples,
    })
}
