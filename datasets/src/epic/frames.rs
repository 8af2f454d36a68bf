//! Frame file names and paths of the raw EPIC root (`frames/<participant>/rgb_frames/<video>/`).
//!
//! EPIC frames are numbered from 1 and named with ten zero-padded digits, `frame_0000000001.jpg`;
//! EPIC-Fields keys its registered images by the same names, and the hand files reuse the stem
//! with their own extension.

use std::path::{Path, PathBuf};

/// How many digits EPIC pads frame numbers to.
pub const FRAME_DIGITS: usize = 10;

/// `frame_0000000001.jpg` for frame 1.
pub fn frame_name(frame: u64) -> String {
    frame_file_name(frame, "jpg")
}

/// `frame_0000000001.<extension>`, e.g. the per-frame hand file `frame_0000000001.json`.
pub fn frame_file_name(frame: u64, extension: &str) -> String {
    format!("frame_{frame:0width$}.{extension}", width = FRAME_DIGITS)
}

/// The frame number of a name like `frame_0000000001.jpg`. Any extension (or none) is accepted,
/// and so is any padding, so that names written by other tools still parse; frame 0 does not
/// exist in a 1-based numbering and gives `None`.
pub fn parse_frame_name(name: &str) -> Option<u64> {
    let rest = name.strip_prefix("frame_")?;
    let digits = match rest.split_once('.') {
        Some((digits, extension)) if is_extension(extension) => digits,
        Some(_) => return None,
        None => rest,
    };
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse::<u64>().ok().filter(|&n| n >= 1)
}

fn is_extension(extension: &str) -> bool {
    !extension.is_empty() && extension.bytes().all(|b| b.is_ascii_alphanumeric())
}

/// The folder holding a video's frames: `ROOT/frames/<participant>/rgb_frames/<video>`.
pub fn video_frames_dir(root: impl AsRef<Path>, participant_id: &str, video_id: &str) -> PathBuf {
    root.as_ref()
        .join("frames")
        .join(participant_id)
        .join("rgb_frames")
        .join(video_id)
}

/// The JPEG of one frame: `ROOT/frames/<participant>/rgb_frames/<video>/frame_0000000001.jpg`.
pub fn frame_path(
    root: impl AsRef<Path>,
    participant_id: &str,
    video_id: &str,
    frame: u64,
) -> PathBuf {
    video_frames_dir(root, participant_id, video_id).join(frame_name(frame))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_have_ten_digits_and_parse_back() {
        assert_eq!(frame_name(1), "frame_0000000001.jpg");
        assert_eq!(frame_file_name(3753, "json"), "frame_0000003753.json");
        for n in [1, 9, 10, 3753, 9_999_999_999, 12_345_678_901] {
            assert_eq!(parse_frame_name(&frame_name(n)), Some(n));
        }
    }

    #[test]
    fn parsing_rejects_what_is_not_a_frame_name() {
        for bad in [
            "",
            "frame_",
            "frame_.jpg",
            "frame_0000000000.jpg",
            "frame_12a.jpg",
            "frame_-1.jpg",
            "frame_+1.jpg",
            "Frame_0000000001.jpg",
            "frame_0000000001.",
            "frame_0000000001.j/g",
            "frame_99999999999999999999999.jpg",
        ] {
            assert_eq!(parse_frame_name(bad), None, "{bad:?}");
        }
        assert_eq!(parse_frame_name("frame_7"), Some(7));
        assert_eq!(parse_frame_name("frame_0000000042.npz"), Some(42));
    }

    #[test]
    fn frame_paths_follow_the_raw_layout() {
        let path = frame_path("/data/epic", "P01", "P01_01", 8);
        assert_eq!(
            path,
            Path::new("/data/epic/frames/P01/rgb_frames/P01_01/frame_0000000008.jpg")
        );
    }
}
