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
//! bytes do not depend on a clock, low effort ([`Settings::PINNED`]); colour is converted by OpenH264's scalar
//! path, as its SIMD path is chosen by the CPU it runs on.

use openh264::OpenH264API;
use openh264::Timestamp;
pub use openh264::encoder::Complexity;
use openh264::encoder::{
    Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, RateControlMode, UsageType,
};
use openh264::formats::{RgbSliceU8, YUVBuffer, YUVSource};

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
    yuv: YUVBuffer,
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
            yuv: YUVBuffer::new(width, height),
            fps,
            frames: 0,
        })
    }

    /// The next frame (`rgb`, row-major RGB8) as one Annex-B access unit; a
    /// keyframe carries the parameter sets before its slice.
    pub fn encode(&mut self, rgb: &[u8]) -> Result<Vec<u8>, H264Error> {
        let (w, h) = self.yuv.dimensions();
        self.yuv.read_rgb(RgbSliceU8::new(rgb, (w, h)));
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
