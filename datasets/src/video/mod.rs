//! mp4 video of RGB frames, for datasets that store their images as video (LeRobot's
//! `video` features).
//!
//! Frames are written in YUV 4:2:0, limited-range BT.601 (flagged in the stream, and what FFmpeg
//! assumes for such video), at a constant frame rate: frame `k` is shown at `k / fps` seconds.
//! Two codecs, both encoded and decoded without system libraries:
//! - H.264 (Constrained Baseline), OpenH264 built from its bundled source;
//! - AV1, encoded by rav1e and decoded by rav1d.
//!
//! A keyframe every [`VideoSettings::keyframe_interval`] frames bounds what a random read must
//! decode; LeRobot's encoder uses 2 for training-time access.

mod boxes;
mod decode;
mod encode;
mod yuv;

pub use decode::{VideoInfo, read_video};
pub use encode::VideoWriter;
pub use yuv::{Planes, Yuv420};

/// The largest frame side a read accepts.
pub const MAX_SIDE: u32 = 8192;

/// LeRobot's default keyframe interval (its encoder's `g`).
pub const KEYFRAME_INTERVAL: u32 = 2;

/// A video codec this build writes and reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Codec {
    H264,
    Av1,
}

impl Codec {
    /// The name FFmpeg gives the codec (LeRobot's `video.codec`).
    pub fn ffmpeg_name(self) -> &'static str {
        match self {
            Codec::H264 => "h264",
            Codec::Av1 => "av1",
        }
    }
}

/// How a video is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoSettings {
    pub codec: Codec,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub keyframe_interval: u32,
}

#[cfg(test)]
mod round_trip_tests;
