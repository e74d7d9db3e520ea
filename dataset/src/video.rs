//! A trajectory dataset's camera videos: the workers' H.264 access units
//! (Annex B, one per frame, every episode from a keyframe with its parameter
//! sets) muxed into LeRobot v3.0's MP4 files, `videos/KEY/chunk-XXX/file-YYY.mp4`,
//! episodes one after another, each one's place given by its timestamps.
//!
//! Muxing only moves bytes (the `mp4` crate writes the boxes), so a file is
//! the same whichever worker encoded its episodes. Samples are timed on a
//! clock of `fps * 512` ticks a second (what FFmpeg's MP4 muxer picks), so a
//! frame's time is exactly `n / fps` and lerobot's decoders, which look a
//! frame up by its timestamp, find it.

use std::io::Cursor;

use mp4::{AvcConfig, MediaConfig, Mp4Config, Mp4Sample, Mp4Writer, TrackConfig, TrackType};

use crate::DatasetError;

/// Frames from one keyframe to the next, as the workers encode them
/// (`leap_sim::h264`, which a test holds to this).
pub const KEYFRAME_INTERVAL: u32 = 2;

/// Ticks per frame of the video track's clock.
const TICKS_PER_FRAME: u32 = 512;

/// The LeRobot path of a camera video's file `file_index`.
pub fn video_path(key: &str, file_index: u64) -> String {
    format!(
        "videos/{key}/{}",
        crate::lerobot::data_path(file_index)
            .trim_start_matches("data/")
            .replace(".parquet", ".mp4")
    )
}

/// An H.264 NAL unit's type, as far as muxing cares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NalKind {
    /// A slice of an IDR picture (a keyframe).
    Idr,
    /// A slice of another picture.
    Slice,
    /// Sequence parameter set.
    Sps,
    /// Picture parameter set.
    Pps,
    /// Anything else (SEI, delimiters): kept in the sample.
    Other,
}

/// One NAL unit, without its start code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Nal<'a>(pub &'a [u8]);

impl Nal<'_> {
    /// Its type (`nal_unit_type`, the low five bits of its first byte).
    pub fn kind(&self) -> NalKind {
        match self.0.first().map(|b| b & 0x1f) {
            Some(5) => NalKind::Idr,
            Some(1) => NalKind::Slice,
            Some(7) => NalKind::Sps,
            Some(8) => NalKind::Pps,
            _ => NalKind::Other,
        }
    }
}

/// One frame's access unit, split into its NAL units.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AccessUnit<'a> {
    /// The NAL units in order.
    pub nals: Vec<Nal<'a>>,
}

impl<'a> AccessUnit<'a> {
    /// Splits an Annex-B access unit at its start codes (`00 00 01`, with or
    /// without a leading zero byte).
    pub fn parse(bytes: &'a [u8]) -> Result<AccessUnit<'a>, DatasetError> {
        let mut starts = Vec::new();
        let mut i = 0;
        while i + 3 <= bytes.len() {
            if bytes[i] == 0 && bytes[i + 1] == 0 && bytes[i + 2] == 1 {
                starts.push((i, i + 3));
                i += 3;
            } else {
                i += 1;
            }
        }
        let leading = starts.first().map_or(bytes.len(), |s| s.0);
        if starts.is_empty() || bytes[..leading].iter().any(|&b| b != 0) {
            return Err(DatasetError::Invalid(
                "an H.264 access unit does not begin with a start code".into(),
            ));
        }
        let mut nals = Vec::with_capacity(starts.len());
        for (k, &(_, begin)) in starts.iter().enumerate() {
            let mut end = starts.get(k + 1).map_or(bytes.len(), |s| s.0);
            // A four-byte start code's leading zero belongs to no NAL unit.
            while end > begin && bytes[end - 1] == 0 && k + 1 < starts.len() {
                end -= 1;
            }
            if end > begin {
                nals.push(Nal(&bytes[begin..end]));
            }
        }
        if !nals
            .iter()
            .any(|n| matches!(n.kind(), NalKind::Idr | NalKind::Slice))
        {
            return Err(DatasetError::Invalid(
                "an H.264 access unit holds no picture".into(),
            ));
        }
        Ok(AccessUnit { nals })
    }

    /// Whether it is a keyframe (an IDR picture): decoding can start here.
    pub fn is_keyframe(&self) -> bool {
        self.nals.iter().any(|n| n.kind() == NalKind::Idr)
    }

    fn parameter_set(&self, kind: NalKind) -> Option<&'a [u8]> {
        self.nals.iter().find(|n| n.kind() == kind).map(|n| n.0)
    }

    /// The MP4 sample: every NAL unit but the parameter sets (which the
    /// track's `avcC` box holds), each after its four-byte length.
    fn sample(&self) -> Vec<u8> {
        let mut out = Vec::new();
        for n in &self.nals {
            if matches!(n.kind(), NalKind::Sps | NalKind::Pps) {
                continue;
            }
            out.extend_from_slice(&(n.0.len() as u32).to_be_bytes());
            out.extend_from_slice(n.0);
        }
        out
    }
}

/// The frames of one MP4 file's video track.
#[derive(Clone, Copy, Debug)]
pub struct VideoTrack {
    /// Pixels across.
    pub width: u32,
    /// Pixels down.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

/// A muxed file and where each of its episodes lies in it.
#[derive(Debug)]
pub struct Muxed {
    /// The MP4 file.
    pub bytes: Vec<u8>,
    /// Each episode's first frame's time and the time after its last, in
    /// seconds (`videos/KEY/from_timestamp`, `to_timestamp`).
    pub spans: Vec<(f64, f64)>,
}

/// One MP4 file of `episodes` (each its frames' access units), one after
/// another. Every episode must begin with a keyframe, and every keyframe's
/// parameter sets must be the first one's (encoders of the same settings
/// write the same ones), so that one `avcC` box describes the whole file.
pub fn mux(track: VideoTrack, episodes: &[Vec<&[u8]>]) -> Result<Muxed, DatasetError> {
    let mut units = Vec::new();
    for (e, frames) in episodes.iter().enumerate() {
        for (f, bytes) in frames.iter().enumerate() {
            let unit = AccessUnit::parse(bytes)
                .map_err(|err| DatasetError::Invalid(format!("episode {e}, frame {f}: {err}")))?;
            if f == 0 && !unit.is_keyframe() {
                return Err(DatasetError::Invalid(format!(
                    "episode {e} of a video does not begin with a keyframe"
                )));
            }
            units.push(unit);
        }
    }
    let first = units
        .first()
        .ok_or_else(|| DatasetError::Invalid("a video with no frames".into()))?;
    let (Some(sps), Some(pps)) = (
        first.parameter_set(NalKind::Sps),
        first.parameter_set(NalKind::Pps),
    ) else {
        return Err(DatasetError::Invalid(
            "a video's first frame carries no parameter sets".into(),
        ));
    };
    for (k, u) in units.iter().enumerate() {
        for (kind, want) in [(NalKind::Sps, sps), (NalKind::Pps, pps)] {
            if u.parameter_set(kind).is_some_and(|got| got != want) {
                return Err(DatasetError::Invalid(format!(
                    "frame {k} of a video changes the encoder's parameter sets: its episodes were encoded with different settings"
                )));
            }
        }
    }
    let timescale = track.fps * TICKS_PER_FRAME;
    let config = Mp4Config {
        major_brand: "isom".parse().map_err(mp4_error)?,
        minor_version: 512,
        compatible_brands: ["isom", "iso2", "avc1", "mp41"]
            .iter()
            .map(|b| b.parse())
            .collect::<Result<_, _>>()
            .map_err(mp4_error)?,
        timescale,
    };
    let mut writer = Mp4Writer::write_start(Cursor::new(Vec::new()), &config).map_err(mp4_error)?;
    let size = |v: u32, what: &str| {
        u16::try_from(v)
            .map_err(|_| DatasetError::Invalid(format!("a video {v} pixels {what} is too large")))
    };
    writer
        .add_track(&TrackConfig {
            track_type: TrackType::Video,
            timescale,
            language: "und".into(),
            media_conf: MediaConfig::AvcConfig(AvcConfig {
                width: size(track.width, "across")?,
                height: size(track.height, "down")?,
                seq_param_set: sps.to_vec(),
                pic_param_set: pps.to_vec(),
            }),
        })
        .map_err(mp4_error)?;
    for (n, unit) in units.iter().enumerate() {
        writer
            .write_sample(
                1,
                &Mp4Sample {
                    start_time: n as u64 * u64::from(TICKS_PER_FRAME),
                    duration: TICKS_PER_FRAME,
                    rendering_offset: 0,
                    is_sync: unit.is_keyframe(),
                    bytes: unit.sample().into(),
                },
            )
            .map_err(mp4_error)?;
    }
    writer.write_end().map_err(mp4_error)?;
    let fps = f64::from(track.fps);
    let mut spans = Vec::with_capacity(episodes.len());
    let mut frames = 0usize;
    for e in episodes {
        spans.push((frames as f64 / fps, (frames + e.len()) as f64 / fps));
        frames += e.len();
    }
    Ok(Muxed {
        bytes: writer.into_writer().into_inner(),
        spans,
    })
}

fn mp4_error(e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Invalid(format!("cannot write an MP4 file: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fake access unit: parameter sets on keyframes, then a slice whose
    /// payload is `tag`.
    fn unit(keyframe: bool, tag: u8) -> Vec<u8> {
        let mut out = Vec::new();
        if keyframe {
            out.extend([0, 0, 0, 1, 0x67, 0x42, 0xc0, 0x1e, 0xaa]);
            out.extend([0, 0, 0, 1, 0x68, 0xce, 0x3c, 0x80]);
            out.extend([0, 0, 0, 1, 0x65, tag, tag]);
        } else {
            out.extend([0, 0, 0, 1, 0x41, tag]);
        }
        out
    }

    #[test]
    fn start_codes_split_nal_units() {
        let bytes = unit(true, 7);
        let u = AccessUnit::parse(&bytes).expect("parses");
        let kinds: Vec<NalKind> = u.nals.iter().map(Nal::kind).collect();
        assert_eq!(kinds, [NalKind::Sps, NalKind::Pps, NalKind::Idr]);
        assert_eq!(u.nals[2].0, [0x65, 7, 7]);
        assert_eq!(u.sample(), [0, 0, 0, 3, 0x65, 7, 7]);
        assert!(AccessUnit::parse(&[1, 2, 3]).is_err());
    }

    #[test]
    fn episodes_follow_each_other_and_samples_keep_their_bytes() {
        let e0 = [unit(true, 1), unit(false, 2), unit(true, 3)];
        let e1 = [unit(true, 4), unit(false, 5)];
        let episodes: Vec<Vec<&[u8]>> = vec![
            e0.iter().map(Vec::as_slice).collect(),
            e1.iter().map(Vec::as_slice).collect(),
        ];
        let track = VideoTrack {
            width: 64,
            height: 48,
            fps: 10,
        };
        let muxed = mux(track, &episodes).expect("muxes");
        assert_eq!(muxed.spans, [(0.0, 0.3), (0.3, 0.5)]);
        let size = muxed.bytes.len() as u64;
        let mut reader =
            mp4::Mp4Reader::read_header(Cursor::new(muxed.bytes.clone()), size).expect("reads");
        let t = reader.tracks().get(&1).expect("track");
        assert_eq!((t.width(), t.height()), (64, 48));
        assert_eq!(t.sample_count(), 5);
        assert_eq!(
            t.sequence_parameter_set().expect("sps"),
            [0x67, 0x42, 0xc0, 0x1e, 0xaa]
        );
        let mut sync = Vec::new();
        for n in 1..=5 {
            let s = reader.read_sample(1, n).expect("read").expect("sample");
            assert_eq!(s.start_time, u64::from(n - 1) * 512);
            sync.push(s.is_sync);
            assert_eq!(s.bytes.last(), Some(&[1, 2, 3, 4, 5][n as usize - 1]));
        }
        assert_eq!(sync, [true, false, true, true, false]);
        assert_eq!(mux(track, &episodes).expect("again").bytes, muxed.bytes);
    }

    #[test]
    fn an_episode_must_start_on_a_keyframe_and_keep_the_parameter_sets() {
        let track = VideoTrack {
            width: 64,
            height: 48,
            fps: 10,
        };
        let late = unit(false, 1);
        let err = mux(track, &[vec![late.as_slice()]]).expect_err("refused");
        assert!(err.to_string().contains("keyframe"), "{err}");
        let a = unit(true, 1);
        let mut b = unit(true, 2);
        b[8] = 0xbb;
        let err = mux(track, &[vec![a.as_slice()], vec![b.as_slice()]]).expect_err("refused");
        assert!(err.to_string().contains("parameter sets"), "{err}");
    }
}
