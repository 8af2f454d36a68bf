//! Encode, then decode: every frame back, in order, at its time, within lossy tolerance.

use image::{Rgb, RgbImage};

use super::*;

/// A textured scene with a square that moves 3 px a frame, so frames differ and order shows.
fn scene(k: u32, w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let inside = (x + 40).abs_diff(3 * k + 40) < 8 && y.abs_diff(h / 2) < 8;
        if inside {
            Rgb([230, 40, 40])
        } else {
            Rgb([
                (x * 3 % 200) as u8 + 20,
                (y * 5 % 180) as u8 + 30,
                ((x + y) % 90) as u8 + 60,
            ])
        }
    })
}

fn mean_abs_error(a: &RgbImage, b: &RgbImage) -> f64 {
    zm_test_support::mean_abs_difference(a.as_raw(), b.as_raw())
}

fn round_trip(codec: Codec) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clip.mp4");
    let (w, h, fps, n) = (96, 64, 30, 12);
    let settings = VideoSettings {
        codec,
        width: w,
        height: h,
        fps,
        keyframe_interval: KEYFRAME_INTERVAL,
    };
    let mut writer = VideoWriter::create(&path, settings).unwrap();
    let sources: Vec<RgbImage> = (0..n).map(|k| scene(k, w, h)).collect();
    for s in &sources {
        writer.push(s).unwrap();
    }
    assert_eq!(writer.finish().unwrap(), u64::from(n));
    std::fs::copy(&path, format!("/tmp/rt-{codec:?}.mp4")).unwrap();
    let mut decoded = Vec::new();
    let info = read_video(&path, &mut |t, image| {
        decoded.push((t, image));
        Ok(())
    })
    .unwrap();
    assert_eq!(
        (info.codec, info.width, info.height, info.frames),
        (codec, w, h, u64::from(n))
    );
    assert_eq!(decoded.len(), n as usize);
    for (k, (t, image)) in decoded.iter().enumerate() {
        assert!(
            (t - k as f64 / f64::from(fps)).abs() < 1e-9,
            "frame {k} at {t} s"
        );
        // The codec's own loss, measured against the 4:2:0 frame it was given (4:2:0 alone
        // costs this texture about 3 levels a channel).
        let given = Yuv420::from_rgb(&sources[k]);
        let given = Planes {
            width: given.width,
            height: given.height,
            y: (&given.y, given.width),
            u: (&given.u, given.width / 2),
            v: (&given.v, given.width / 2),
        }
        .to_rgb();
        let loss = mean_abs_error(image, &given);
        assert!(
            loss < 3.0,
            "{codec:?} frame {k}: mean error {loss} past the 4:2:0 frame"
        );
        let own = mean_abs_error(image, &sources[k]);
        // Nearer its own source than its neighbours': the order survived.
        for j in [k.wrapping_sub(1), k + 1] {
            if let Some(other) = sources.get(j) {
                assert!(
                    own < mean_abs_error(image, other),
                    "{codec:?} frame {k} is out of order"
                );
            }
        }
    }
}

#[test]
fn h264_frames_come_back_in_order_at_their_times() {
    round_trip(Codec::H264);
}

#[test]
fn av1_frames_come_back_in_order_at_their_times() {
    round_trip(Codec::Av1);
}

#[test]
fn odd_sides_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("odd.mp4");
    let settings = VideoSettings {
        codec: Codec::H264,
        width: 95,
        height: 64,
        fps: 30,
        keyframe_interval: 2,
    };
    let err = VideoWriter::create(&path, settings)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("even"), "{err}");
    assert!(!path.exists());
}

#[test]
fn a_damaged_file_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clip.mp4");
    let settings = VideoSettings {
        codec: Codec::H264,
        width: 32,
        height: 32,
        fps: 10,
        keyframe_interval: 2,
    };
    let mut writer = VideoWriter::create(&path, settings).unwrap();
    for k in 0..4 {
        writer.push(&scene(k, 32, 32)).unwrap();
    }
    writer.finish().unwrap();
    let good = std::fs::read(&path).unwrap();
    for cut in [0, 8, good.len() / 3, good.len() / 2, good.len() - 1] {
        std::fs::write(&path, &good[..cut]).unwrap();
        let r = read_video(&path, &mut |_, _| Ok(()));
        assert!(
            r.is_err(),
            "a file cut at {cut} of {} bytes read",
            good.len()
        );
    }
    let mut flipped = good.clone();
    for i in (0..flipped.len()).step_by(7) {
        flipped[i] ^= 0x5a;
    }
    std::fs::write(&path, &flipped).unwrap();
    assert!(read_video(&path, &mut |_, _| Ok(())).is_err());
}
