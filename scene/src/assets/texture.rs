//! Textures, reduced to one colour per triangle: the texel under the
//! triangle's centroid in texture coordinates. A URDF `<texture>` on a mesh
//! visual, or an MTL's `map_Kd`, then colours the mesh face by face; the
//! renderer draws flat triangles, so finer texture detail is not drawn.
//! PNG and JPEG are read.

use zune_core::bytestream::ZCursor;
use zune_core::colorspace::ColorSpace;
use zune_core::options::DecoderOptions;

use super::Rgb;
use super::source::Files;

/// The largest texture side read, pixels.
const MAX_SIDE: usize = 16_384;

/// The most pixels a texture may decode to (4096 x 4096): a few kilobytes of
/// PNG or JPEG can claim gigabytes of pixels, and one colour per triangle never
/// needs more.
const MAX_PIXELS: usize = 4096 * 4096;

/// The largest texture file read, bytes.
const MAX_FILE_BYTES: u64 = 64 << 20;

/// A decoded texture, 8-bit RGB rows from the top.
#[derive(Clone, Debug)]
pub struct Texture {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Texture {
    /// The colour at texture coordinates `uv` (OBJ's: v up from the bottom
    /// row; outside 0..1 the texture repeats).
    pub fn sample(&self, uv: [f32; 2]) -> Rgb {
        let wrap = |t: f32| {
            let f = t - t.floor();
            if f.is_finite() { f } else { 0.0 }
        };
        let x = ((wrap(uv[0]) * self.width as f32) as usize).min(self.width - 1);
        let y = (((1.0 - wrap(uv[1])) * self.height as f32) as usize).min(self.height - 1);
        let i = 3 * (y * self.width + x);
        [0, 1, 2].map(|k| f64::from(self.rgb[i + k]) / 255.0)
    }
}

/// Reads texture `name` (a name inside the assets folder).
pub fn load(files: &dyn Files, name: &str) -> Result<Texture, String> {
    let bytes = files
        .read(name, MAX_FILE_BYTES)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => {
                format!("texture {name} not found ({e}); put it there or remove the <texture>")
            }
            std::io::ErrorKind::FileTooLarge => format!(
                "texture {name}: {e}; leap reads textures up to {} MiB, scale it down",
                MAX_FILE_BYTES >> 20
            ),
            _ => format!("texture {name}: cannot read it: {e}"),
        })?;
    let lower = name.to_ascii_lowercase();
    let texture = if lower.ends_with(".png") {
        png_texture(&bytes)
    } else if lower.ends_with(".jpg") || lower.ends_with(".jpeg") {
        jpeg_texture(&bytes)
    } else {
        Err("leap reads .png and .jpg textures; convert it".to_string())
    }
    .map_err(|e| format!("texture {name}: {e}"))?;
    if texture.width == 0 || texture.height == 0 {
        return Err(format!("texture {name} has no pixels"));
    }
    Ok(texture)
}

fn png_texture(bytes: &[u8]) -> Result<Texture, String> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("not a readable PNG: {e}"))?;
    let (width, height) = {
        let info = reader.info();
        (info.width as usize, info.height as usize)
    };
    within_limits(width, height)?;
    let mut buffer = vec![0; reader.output_buffer_size().ok_or("too large to decode")?];
    let frame = reader
        .next_frame(&mut buffer)
        .map_err(|e| format!("not a readable PNG: {e}"))?;
    let channels = frame.color_type.samples();
    let rgb = buffer[..frame.buffer_size()]
        .chunks_exact(channels)
        .flat_map(|p| match channels {
            1 | 2 => [p[0], p[0], p[0]],
            _ => [p[0], p[1], p[2]],
        })
        .collect();
    Ok(Texture { width, height, rgb })
}

/// Refuses a size before any pixel buffer is allocated for it.
fn within_limits(width: usize, height: usize) -> Result<(), String> {
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(format!(
            "{width}x{height} pixels, more than {MAX_SIDE} a side; scale it down"
        ));
    }
    if width * height > MAX_PIXELS {
        return Err(format!(
            "{width}x{height} pixels, more than {MAX_PIXELS} in all; scale it down to 4096x4096 or less"
        ));
    }
    Ok(())
}

fn jpeg_texture(bytes: &[u8]) -> Result<Texture, String> {
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(MAX_SIDE)
        .set_max_height(MAX_SIDE);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    decoder
        .decode_headers()
        .map_err(|e| format!("not a readable JPEG: {e:?}"))?;
    let info = decoder.info().ok_or("not a readable JPEG")?;
    within_limits(usize::from(info.width), usize::from(info.height))?;
    let rgb = decoder
        .decode()
        .map_err(|e| format!("not a readable JPEG: {e:?}"))?;
    let info = decoder.info().ok_or("not a readable JPEG")?;
    let (width, height) = (usize::from(info.width), usize::from(info.height));
    if rgb.len() < 3 * width * height {
        return Err("not a readable JPEG: fewer pixels than its size".into());
    }
    Ok(Texture { width, height, rgb })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::assets::AssetSource;

    /// A 2x2 PNG: red, green on the top row; blue, white below.
    pub(crate) fn quad_png() -> Vec<u8> {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, 2, 2);
        e.set_color(png::ColorType::Rgb);
        let mut w = e.write_header().expect("header");
        w.write_image_data(&[255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255])
            .expect("data");
        drop(w);
        out
    }

    #[test]
    fn a_png_samples_by_obj_texture_coordinates() {
        let src = AssetSource::Memory([("t.png".to_string(), quad_png())].into());
        let t = load(&src, "t.png").expect("loads");
        assert_eq!(t.sample([0.25, 0.75]), [1.0, 0.0, 0.0], "top left");
        assert_eq!(t.sample([0.75, 0.75]), [0.0, 1.0, 0.0]);
        assert_eq!(
            t.sample([0.25, 0.25]),
            [0.0, 0.0, 1.0],
            "v counts from the bottom"
        );
        assert_eq!(t.sample([1.75, -0.75]), [1.0, 1.0, 1.0], "repeats");
        assert!(load(&src, "gone.png").unwrap_err().contains("not found"));
        let bad = AssetSource::Memory([("t.tga".to_string(), vec![0; 4])].into());
        assert!(load(&bad, "t.tga").unwrap_err().contains(".png and .jpg"));
        let broken = AssetSource::Memory([("t.jpg".to_string(), vec![0xff, 0xd8, 0])].into());
        assert!(
            load(&broken, "t.jpg")
                .unwrap_err()
                .contains("not a readable JPEG")
        );
    }

    #[test]
    fn a_small_png_claiming_too_many_pixels_is_refused_before_decoding() {
        // 8192 x 8192 of zeros compresses to ~200 kB and would decode to 200 MB.
        let side = 8192;
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, side, side);
        e.set_color(png::ColorType::Rgb);
        e.set_compression(png::Compression::Fast);
        let mut w = e.write_header().expect("header");
        w.write_image_data(&vec![0; 3 * (side * side) as usize])
            .expect("data");
        drop(w);
        assert!(out.len() < 2 << 20, "the bomb is small: {}", out.len());
        let src = AssetSource::Memory([("bomb.png".to_string(), out)].into());
        let err = load(&src, "bomb.png").unwrap_err();
        assert!(
            err.contains("8192x8192") && err.contains("scale it down"),
            "{err}"
        );
    }
}
