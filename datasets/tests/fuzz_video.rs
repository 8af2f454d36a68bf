//! Structure-aware fuzzing of the mp4 video reader (`zm_test_support::fuzz`): damaged copies of
//! small H.264 and AV1 files, each read with `video::read_video`. The read must refuse with an
//! error that names the file, or hand out frames of the size it reports, as many as it says.
//! Never a panic, a hang or a blow-up of memory.

use std::path::Path;

use image::{Rgb, RgbImage};
use zm_datasets::video::{self, Codec, VideoSettings, VideoWriter};
use zm_test_support::fuzz;

/// A 6-frame 16×16 clip in `codec`.
fn clip(dir: &Path, codec: Codec) -> Vec<u8> {
    let path = dir.join(format!("{codec:?}.mp4"));
    let settings = VideoSettings {
        codec,
        width: 16,
        height: 16,
        fps: 10,
        keyframe_interval: 2,
    };
    let mut w = VideoWriter::create(&path, settings).unwrap();
    for k in 0..6u32 {
        w.push(&RgbImage::from_fn(16, 16, |x, y| {
            Rgb([(x * 16) as u8, (y * 16) as u8, (k * 40) as u8])
        }))
        .unwrap();
    }
    w.finish().unwrap();
    std::fs::read(&path).unwrap()
}

#[test]
fn fuzz_video() {
    let tmp = tempfile::tempdir().unwrap();
    let seeds = vec![clip(tmp.path(), Codec::H264), clip(tmp.path(), Codec::Av1)];
    let path = tmp.path().join("case.mp4");
    let name = path.display().to_string();
    fuzz::run("fuzz_video", &seeds, |bytes| {
        std::fs::write(&path, bytes).unwrap();
        let mut frames = Vec::new();
        let result = video::read_video(&path, &mut |t, image| {
            frames.push((t, image.dimensions()));
            Ok(())
        });
        fuzz::verdict(result, &[&name], |info| {
            if info.frames == 0 || frames.len() as u64 != info.frames {
                return Err(format!(
                    "{} frames handed out, {} reported",
                    frames.len(),
                    info.frames
                ));
            }
            match frames
                .iter()
                .find(|(t, size)| !t.is_finite() || *size != (info.width, info.height))
            {
                Some((t, size)) => Err(format!(
                    "a {size:?} frame at {t} s in a {}×{} video",
                    info.width, info.height
                )),
                None => Ok(()),
            }
        })
    });
}
