//! A camera's colour frames of one episode as H.264 (OpenH264, the Constrained
//! Baseline profile that pyav's and torchcodec's FFmpeg decode), one access
//! unit per frame, for the coordinator to put into the dataset's MP4 files
//! (`leap_dataset::video`). Here beside the PNG encoders ([`crate::encode`])
//! so that its pixel loops, generic in OpenH264's crate, are compiled as
//! optimised as the renderer's.
//!
//! Every episode gets an encoder of its own, so its first frame is an IDR
//! frame with the parameter sets and its bytes depend on its frames alone
//! (not on which episodes a worker encoded before). Settings are pinned: one
//! encoder thread, no skipped frames, a keyframe every [`KEYFRAME_INTERVAL`]
//! frames, no rate control (OpenH264's constant quantiser, 26), so a frame's
//! bytes do not depend on a clock, low effort ([`Settings::PINNED`]). Colour
//! is converted here ([`Yuv420`]), in integers: OpenH264's crate converts
//! through `f32::mul_add`, a library call per channel on CPUs built for
//! without FMA (a fifth of a trajectory build), and its SIMD path is chosen
//! by the CPU it runs on.

use openh264::OpenH264API;
use openh264::Timestamp;
pub use openh264::encoder::Complexity;
use openh264::encoder::{
    Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, RateControlMode, UsageType,
};
use openh264::formats::YUVSource;

/// Frames from one keyframe to the next (`leap_dataset::video` says so in
/// `meta/info.json`): lerobot's own encoder uses 2 (its `g`), so that a frame
/// looked up at random decodes after at most one other.
pub const KEYFRAME_INTERVAL: u32 = 2;

/// Why the encoder stopped.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct H264Error(String);

/// The encoder's settings: [`Settings::PINNED`] in every build (a dataset's
/// bytes depend on them); the others exist for `cargo bench --bench h264`.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Frames from one keyframe to the next.
    pub keyframe_interval: u32,
    /// OpenH264's motion search and mode decision effort.
    pub complexity: Complexity,
    /// Scene-change and background detection and adaptive quantisation
    /// (OpenH264's pre-analysis of each frame).
    pub analysis: bool,
}

impl Settings {
    /// What the workers encode with: OpenH264's low effort and no
    /// pre-analysis cost a third less time per frame than its defaults for
    /// the same quality (36.8 dB) and 2% more bytes on our frames (`cargo
    /// bench -p leap-sim --bench h264`, docs/BENCHMARKS.md).
    pub const PINNED: Settings = Settings {
        keyframe_interval: KEYFRAME_INTERVAL,
        complexity: Complexity::Low,
        analysis: false,
    };
}

/// One camera's encoder for one episode.
pub struct EpisodeVideo {
    encoder: Encoder,
    yuv: Yuv420,
    fps: u32,
    frames: u64,
}

impl EpisodeVideo {
    /// An encoder for frames of `width` x `height` (both even) at `fps`.
    pub fn new(width: usize, height: usize, fps: u32) -> Result<EpisodeVideo, H264Error> {
        EpisodeVideo::with(width, height, fps, Settings::PINNED)
    }

    /// An encoder of other settings (benchmarks).
    pub fn with(
        width: usize,
        height: usize,
        fps: u32,
        settings: Settings,
    ) -> Result<EpisodeVideo, H264Error> {
        let config = EncoderConfig::new()
            .usage_type(UsageType::CameraVideoRealTime)
            .rate_control_mode(RateControlMode::Off)
            .max_frame_rate(FrameRate::from_hz(fps as f32))
            .skip_frames(false)
            .num_threads(1)
            .complexity(settings.complexity)
            .scene_change_detect(settings.analysis)
            .background_detection(settings.analysis)
            .adaptive_quantization(settings.analysis)
            .intra_frame_period(IntraFramePeriod::from_num_frames(
                settings.keyframe_interval,
            ));
        let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|e| H264Error(format!("cannot start the H.264 encoder: {e}")))?;
        Ok(EpisodeVideo {
            encoder,
            yuv: Yuv420::new(width, height),
            fps,
            frames: 0,
        })
    }

    /// The next frame (`rgb`, row-major RGB8) as one Annex-B access unit; a
    /// keyframe carries the parameter sets before its slice.
    pub fn encode(&mut self, rgb: &[u8]) -> Result<Vec<u8>, H264Error> {
        self.yuv.read_rgb(rgb);
        let at = Timestamp::from_millis(self.frames * 1000 / u64::from(self.fps));
        self.frames += 1;
        let stream = self
            .encoder
            .encode_at(&self.yuv, at)
            .map_err(|e| H264Error(format!("the H.264 encoder failed on a frame: {e}")))?;
        // Frame skipping is off: every frame must come out as a picture.
        if matches!(stream.frame_type(), FrameType::Skip | FrameType::Invalid) {
            return Err(H264Error(format!(
                "the H.264 encoder produced no picture for frame {}",
                self.frames - 1
            )));
        }
        Ok(stream.to_vec())
    }
}

/// A frame as 4:2:0 planes, converted from RGB8 with BT.601's studio-range
/// coefficients in 1/256ths, each luma sample of its own pixel and each
/// chroma sample of its 2x2 block's sum, truncated: what OpenH264's crate
/// computes in exact `f32` arithmetic (every product and sum there is a
/// multiple of 1/1024 below 2^24), so the bytes are those it gave.
struct Yuv420 {
    width: usize,
    height: usize,
    y: Vec<u8>,
    u: Vec<u8>,
    v: Vec<u8>,
}

impl Yuv420 {
    fn new(width: usize, height: usize) -> Yuv420 {
        assert!(
            width.is_multiple_of(2) && height.is_multiple_of(2),
            "4:2:0 frames have even sides"
        );
        let chroma = width / 2 * (height / 2);
        Yuv420 {
            width,
            height,
            y: vec![0; width * height],
            u: vec![0; chroma],
            v: vec![0; chroma],
        }
    }

    /// Converts `rgb` (row-major RGB8 of this frame's size).
    fn read_rgb(&mut self, rgb: &[u8]) {
        let w = self.width;
        assert_eq!(
            rgb.len(),
            w * self.height * 3,
            "an RGB8 frame of the encoder's size"
        );
        let luma = |p: &[u8]| {
            let [r, g, b] = [p[0], p[1], p[2]].map(i32::from);
            (((66 * r + 129 * g + 25 * b) >> 8) + 16) as u8
        };
        let rows = rgb.chunks_exact(6 * w);
        let ys = self.y.chunks_exact_mut(2 * w);
        let chroma = self
            .u
            .chunks_exact_mut(w / 2)
            .zip(self.v.chunks_exact_mut(w / 2));
        for ((pair, y), (u, v)) in rows.zip(ys).zip(chroma) {
            let (top, bottom) = pair.split_at(3 * w);
            let (y_top, y_bottom) = y.split_at_mut(w);
            for (out, p) in y_top.iter_mut().zip(top.chunks_exact(3)) {
                *out = luma(p);
            }
            for (out, p) in y_bottom.iter_mut().zip(bottom.chunks_exact(3)) {
                *out = luma(p);
            }
            let blocks = top.chunks_exact(6).zip(bottom.chunks_exact(6));
            for ((u, v), (a, b)) in u.iter_mut().zip(v.iter_mut()).zip(blocks) {
                let sum = |c: usize| {
                    i32::from(a[c]) + i32::from(a[c + 3]) + i32::from(b[c]) + i32::from(b[c + 3])
                };
                let [r, g, b] = [sum(0), sum(1), sum(2)];
                // Arithmetic shifts floor; both stay within 16..=240 here.
                *u = (((-38 * r - 74 * g + 112 * b) >> 10) + 128) as u8;
                *v = (((112 * r - 94 * g - 18 * b) >> 10) + 128) as u8;
            }
        }
    }
}

impl YUVSource for Yuv420 {
    fn dimensions(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn strides(&self) -> (usize, usize, usize) {
        (self.width, self.width / 2, self.width / 2)
    }

    fn y(&self) -> &[u8] {
        &self.y
    }

    fn u(&self) -> &[u8] {
        &self.u
    }

    fn v(&self) -> &[u8] {
        &self.v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NAL unit types in an Annex-B access unit.
    fn nal_types(unit: &[u8]) -> Vec<u8> {
        let mut types = Vec::new();
        for i in 0..unit.len().saturating_sub(3) {
            if unit[i..i + 3] == [0, 0, 1] {
                types.push(unit[i + 3] & 0x1f);
            }
        }
        types
    }

    /// A moving gradient: frames that differ, as a demo's do.
    fn frame(w: usize, h: usize, t: usize) -> Vec<u8> {
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                rgb.extend([((x + 3 * t) % 256) as u8, (y % 256) as u8, 128]);
            }
        }
        rgb
    }

    fn episode(n: usize) -> Vec<Vec<u8>> {
        let mut video = EpisodeVideo::new(64, 48, 10).expect("encoder");
        (0..n)
            .map(|t| video.encode(&frame(64, 48, t)).expect("frame"))
            .collect()
    }

    #[test]
    fn colour_converts_as_openh264s_crate_did() {
        // Scattered colours, white beside black, against the crate's own
        // (per-pixel, scalar) conversion of the same frame.
        let (w, h) = (64, 32);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for i in 0..w * h {
            let k = i * 7919;
            rgb.extend([(k % 256) as u8, (k / 3 % 256) as u8, (k / 11 % 256) as u8]);
        }
        rgb[..3].copy_from_slice(&[255, 255, 255]);
        rgb[3..6].copy_from_slice(&[0, 0, 0]);
        let mut ours = Yuv420::new(w, h);
        ours.read_rgb(&rgb);
        let mut theirs = openh264::formats::YUVBuffer::new(w, h);
        theirs.read_rgb(openh264::formats::RgbSliceU8::new(&rgb, (w, h)));
        assert_eq!(ours.y(), theirs.y());
        assert_eq!(ours.u(), theirs.u());
        assert_eq!(ours.v(), theirs.v());
    }

    #[test]
    fn episodes_start_on_a_keyframe_with_parameter_sets_and_repeat_bit_for_bit() {
        let units = episode(5);
        // Sequence and picture parameter sets (7, 8), then an IDR slice (5).
        let first = nal_types(&units[0]);
        assert!(
            first.contains(&7) && first.contains(&8) && first.contains(&5),
            "{first:?}"
        );
        let keyframes: Vec<bool> = units.iter().map(|u| nal_types(u).contains(&5)).collect();
        assert_eq!(keyframes, [true, false, true, false, true]);
        assert_eq!(units, episode(5));
    }
}
