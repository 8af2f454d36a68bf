//! LeRobot v3.0 export and import with the current image as mp4 video (`--video h264|av1`):
//! the round trip gives the same samples and goals, and current images within the codec's
//! loss; LeRobot itself decodes the video (torchcodec, FFmpeg) and trains ACT on it; a missing
//! or short video is refused by file.

use std::path::Path;

use image::RgbImage;
use zm_datasets::format::{DatasetReader, SampleRow};
use zm_datasets::lerobot::{self, VIDEO_PATH, VideoMode};

use super::lerobot_format::{SIZE, copy_dir, curated_with, import_error, lerobot_check};

const VIDEO_FILE: &str = "videos/observation.images.current/chunk-000/file-000.mp4";

/// A smooth scene that shifts with `seed`: what a camera sees, not per-pixel noise.
fn scene(seed: u32) -> RgbImage {
    RgbImage::from_fn(SIZE.0, SIZE.1, |x, y| {
        let (x, y) = (x as f32, y as f32);
        let s = seed as f32;
        let r = 120.0 + 80.0 * ((x + 1.5 * s) / 9.0).sin();
        let g = 110.0 + 70.0 * ((y - 0.7 * s) / 7.0).cos();
        let b = 90.0 + 50.0 * ((x + y + s) / 13.0).sin();
        image::Rgb([r as u8, g as u8, b as u8])
    })
}

fn mean_abs_error(a: &RgbImage, b: &RgbImage) -> f64 {
    zm_test_support::mean_abs_difference(a.as_raw(), b.as_raw())
}

fn export(tmp: &Path, clips: usize, mode: VideoMode) -> (std::path::PathBuf, std::path::PathBuf) {
    let (src, out) = (tmp.join("curated"), tmp.join("lerobot"));
    curated_with(&src, clips, scene);
    lerobot::export(&src, &out, mode, false, &|_, _| {}).unwrap();
    (src, out)
}

fn round_trip(mode: VideoMode, name: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let (src, out) = export(tmp.path(), 4, mode);
    assert!(out.join(VIDEO_FILE).is_file(), "{VIDEO_FILE} missing");
    let ds = lerobot::LerobotDataset::open(&out).unwrap();
    assert!(ds.info.image_is_video());
    assert_eq!(ds.info.video_path.as_deref(), Some(VIDEO_PATH));
    let feature = &ds.info.features[lerobot::IMAGE];
    assert_eq!(feature.info.as_ref().unwrap()["video.codec"], name);
    // The episodes lie end to end in the one file, each at its own span.
    let mut at = 0.0;
    for e in &ds.episodes {
        let span = e.video.expect("every episode has a video span");
        assert!(
            (span.from_timestamp - at).abs() < 1e-9,
            "{span:?} after {at}"
        );
        at = span.to_timestamp;
        let frames = (span.to_timestamp - span.from_timestamp) * f64::from(ds.info.fps);
        assert!(
            (frames - e.length as f64).abs() < 1e-6,
            "{span:?} for {} frames",
            e.length
        );
    }

    let back = tmp.path().join("back");
    lerobot::import(&out, &back, false, &|_, _| {}).unwrap();
    let (a, b) = (
        DatasetReader::open(&src).unwrap(),
        DatasetReader::open(&back).unwrap(),
    );
    let rows_a: Vec<SampleRow> = a.iter().map(Result::unwrap).collect();
    let rows_b: Vec<SampleRow> = b.iter().map(Result::unwrap).collect();
    assert_eq!(rows_a, rows_b, "samples differ after the round trip");
    let mut worst = 0.0f64;
    for i in 0..a.len() {
        let (x, y) = (a.get(i).unwrap(), b.get(i).unwrap());
        let (x, y) = (
            image::open(&x.image_path).unwrap().to_rgb8(),
            image::open(&y.image_path).unwrap().to_rgb8(),
        );
        worst = worst.max(mean_abs_error(&x, &y));
    }
    zm_test_support::figure(&format!(
        "lerobot_video_round_trip: {name}, {} frames, worst frame mean error {worst:.2} of 255",
        a.len()
    ));
    // Lossy: the codec and 4:2:0 on a 48×32 frame cost a few levels a channel.
    assert!(
        worst < 6.0,
        "{name}: a frame came back {worst:.2} levels off on average"
    );
    // The goals stay JPEG inside the parquet: byte-identical.
    for (clip_a, clip_b) in a.manifest().clips.iter().zip(&b.manifest().clips) {
        let goal = |root: &Path, rel: &str| std::fs::read(root.join(rel)).unwrap();
        assert_eq!(
            goal(&src, &clip_a.goal_image),
            goal(&back, &clip_b.goal_image)
        );
    }
}

#[test]
fn h264_export_then_import_gives_the_same_samples_within_the_codecs_loss() {
    round_trip(VideoMode::H264, "h264");
}

#[test]
fn av1_export_then_import_gives_the_same_samples_within_the_codecs_loss() {
    round_trip(VideoMode::Av1, "av1");
}

#[test]
fn lerobot_decodes_the_video_export_and_trains_act_on_it() {
    for (mode, name) in [(VideoMode::H264, "h264"), (VideoMode::Av1, "av1")] {
        let test = format!("lerobot_decodes_the_{name}_export_and_trains_act_on_it");
        let tmp = tempfile::tempdir().unwrap();
        let (src, out) = export(tmp.path(), 3, mode);
        // The codec's loss, and FFmpeg's chroma upsampling against the JPEG the test decodes.
        let Some(v) = lerobot_check(
            &test,
            ", torchcodec.decoders",
            &src,
            &out,
            (6.0 / 255.0, 32.0 / 255.0),
        ) else {
            return;
        };
        assert_eq!(v["video_keys"], serde_json::json!([lerobot::IMAGE]));
    }
}

#[test]
fn a_missing_or_short_video_is_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, out) = export(tmp.path(), 2, VideoMode::H264);

    let gone = tmp.path().join("case-gone");
    copy_dir(&out, &gone);
    std::fs::remove_file(gone.join(VIDEO_FILE)).unwrap();
    let e = import_error(&gone, tmp.path());
    assert!(e.contains("file-000.mp4"), "{e}");

    // A video of one clip where the table places two: the second has no frames to read.
    let short = tmp.path().join("case-short");
    copy_dir(&out, &short);
    export(&tmp.path().join("one"), 1, VideoMode::H264);
    std::fs::copy(
        tmp.path().join("one/lerobot").join(VIDEO_FILE),
        short.join(VIDEO_FILE),
    )
    .unwrap();
    let e = import_error(&short, tmp.path());
    assert!(
        e.contains("file-000.mp4") && e.contains("no frame at"),
        "{e}"
    );

    let damaged = tmp.path().join("case-damaged");
    copy_dir(&out, &damaged);
    let path = damaged.join(VIDEO_FILE);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = import_error(&damaged, tmp.path());
    assert!(e.contains("file-000.mp4"), "{e}");
}
