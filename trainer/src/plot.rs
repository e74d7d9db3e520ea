//! `--plot`: success per operation as a horizontal bar chart PNG, drawn with an
//! 8x8 bitmap font (no plotting stack, no fonts to install).

use font8x8::UnicodeFonts;

const ROW: usize = 14;
const NAME_CHARS: usize = 36;
const BAR: usize = 300;

fn text(img: &mut [u8], width: usize, x0: usize, y0: usize, s: &str) {
    for (k, ch) in s.chars().enumerate() {
        if let Some(glyph) = font8x8::BASIC_FONTS.get(ch) {
            for (gy, bits) in glyph.iter().enumerate() {
                for gx in 0..8 {
                    if bits >> gx & 1 == 1 {
                        let i = ((y0 + gy) * width + x0 + k * 8 + gx) * 3;
                        if i + 3 <= img.len() {
                            img[i..i + 3].copy_from_slice(&[20, 20, 20]);
                        }
                    }
                }
            }
        }
    }
}

/// A PNG of `rows` (operation, success rate 0..1) under `title`.
pub fn bars(title: &str, rows: &[(String, f64)]) -> anyhow::Result<Vec<u8>> {
    let width = 8 * NAME_CHARS + 16 + BAR + 60;
    let height = (rows.len() + 2) * ROW + 8;
    let mut img = vec![255u8; width * height * 3];
    text(&mut img, width, 4, 4, title);
    for (k, (name, rate)) in rows.iter().enumerate() {
        let y = (k + 2) * ROW;
        let short: String = name.chars().take(NAME_CHARS).collect();
        text(&mut img, width, 4, y + 3, &short);
        let x0 = 8 * NAME_CHARS + 12;
        let len = (rate.clamp(0.0, 1.0) * BAR as f64).round() as usize;
        for yy in y + 2..y + ROW - 2 {
            for xx in x0..x0 + BAR {
                let i = (yy * width + xx) * 3;
                let colour = if xx < x0 + len {
                    [70, 130, 180]
                } else {
                    [230, 230, 230]
                };
                img[i..i + 3].copy_from_slice(&colour);
            }
        }
        text(
            &mut img,
            width,
            x0 + BAR + 6,
            y + 3,
            &format!("{:.0}%", rate * 100.0),
        );
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width as u32, height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&img)?;
    writer.finish()?;
    Ok(out)
}
