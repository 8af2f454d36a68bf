//! An mp4 file back to RGB frames with their presentation times: re_mp4 reads the container,
//! OpenH264 decodes H.264 and rav1d decodes AV1.

use std::path::Path;

use image::RgbImage;
use openh264::decoder::Decoder as H264Decoder;
use openh264::formats::YUVSource;
use re_mp4::{Mp4, StsdBoxContent, TrackKind};
use re_rav1d::{Decoder as Av1Decoder, PixelLayout, PlanarImageComponent, Settings};

use super::yuv::Planes;
use super::{Codec, MAX_SIDE};
use crate::format::DatasetError;

/// What a video file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoInfo {
    pub codec: Codec,
    pub width: u32,
    pub height: u32,
    pub frames: u64,
}

/// Decodes every frame of the mp4 at `path` in presentation order and hands each to `frame`
/// with its presentation time in seconds. A damaged file is an error naming it, never a panic.
pub fn read_video(
    path: &Path,
    frame: &mut dyn FnMut(f64, RgbImage) -> Result<(), DatasetError>,
) -> Result<VideoInfo, DatasetError> {
    let fail = |m: &dyn std::fmt::Display| DatasetError::video(path, m);
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    super::boxes::check(&bytes).map_err(|e| fail(&e))?;
    // re_mp4 is a third-party parser of untrusted bytes: a panic inside it is this file's error.
    let mp4 = std::panic::catch_unwind(|| Mp4::read_bytes(&bytes))
        .map_err(|_| fail(&"the mp4 reader failed on this file"))?
        .map_err(|e| fail(&e))?;
    let track = mp4
        .tracks()
        .values()
        .find(|t| t.kind == Some(TrackKind::Video))
        .ok_or_else(|| fail(&"no video track"))?;
    let (width, height) = (u32::from(track.width), u32::from(track.height));
    if !(1..=MAX_SIDE).contains(&width) || !(1..=MAX_SIDE).contains(&height) {
        return Err(fail(&format!(
            "the track is {width}×{height}; sides must be 1..={MAX_SIDE}"
        )));
    }
    let stsd = &track.trak(&mp4).mdia.minf.stbl.stsd.contents;
    let codec = match stsd {
        StsdBoxContent::Avc1(_) => Codec::H264,
        StsdBoxContent::Av01(_) => Codec::Av1,
        other => {
            return Err(fail(&format!(
                "codec {}: this build decodes H.264 and AV1",
                other.codec_string().unwrap_or_else(|| "unknown".into())
            )));
        }
    };
    if track.samples.is_empty() {
        return Err(fail(&"the video track holds no frames"));
    }
    let timescale = track.timescale.max(1) as f64;
    let mut samples = Vec::with_capacity(track.samples.len());
    for s in &track.samples {
        let range = s
            .offset
            .checked_add(s.size)
            .filter(|&end| end <= bytes.len() as u64);
        let Some(end) = range else {
            return Err(fail(&format!(
                "sample {} lies past the end of the file ({} bytes at {})",
                s.id, s.size, s.offset
            )));
        };
        samples.push((
            &bytes[s.offset as usize..end as usize],
            s.composition_timestamp,
        ));
    }
    let mut shown = 0u64;
    let mut emit = |pts: i64, planes: Planes<'_>| -> Result<(), DatasetError> {
        if (planes.width, planes.height) != (width as usize, height as usize) || !planes.fits() {
            return Err(fail(&format!(
                "frame {shown}: decoded as {}×{} planes that do not match the {width}×{height} track",
                planes.width, planes.height
            )));
        }
        shown += 1;
        frame(pts as f64 / timescale, planes.to_rgb())
    };
    match (codec, stsd) {
        (Codec::H264, StsdBoxContent::Avc1(avc1)) => {
            let avcc = &avc1.avcc.contents;
            let length_size = usize::from(avcc.length_size_minus_one & 3) + 1;
            let mut parameter_sets = Vec::new();
            for nal in avcc
                .sequence_parameter_sets
                .iter()
                .chain(&avcc.picture_parameter_sets)
            {
                parameter_sets.extend_from_slice(&[0, 0, 0, 1]);
                parameter_sets.extend_from_slice(&nal.bytes);
            }
            decode_h264(path, &samples, length_size, &parameter_sets, &mut emit)?
        }
        _ => decode_av1(path, &samples, &mut emit)?,
    }
    if shown != samples.len() as u64 {
        return Err(fail(&format!(
            "{} samples, {shown} frames decoded",
            samples.len()
        )));
    }
    Ok(VideoInfo {
        codec,
        width,
        height,
        frames: shown,
    })
}

type Emit<'a> = dyn FnMut(i64, Planes<'_>) -> Result<(), DatasetError> + 'a;

/// Baseline H.264 has no reordering, so frames come out in decode order; each takes the next
/// presentation time in sorted order.
fn decode_h264(
    path: &Path,
    samples: &[(&[u8], i64)],
    length_size: usize,
    parameter_sets: &[u8],
    emit: &mut Emit<'_>,
) -> Result<(), DatasetError> {
    let fail = |m: &dyn std::fmt::Display| DatasetError::video(path, m);
    let api = openh264::OpenH264API::from_source();
    let mut decoder =
        H264Decoder::with_api_config(api, Default::default()).map_err(|e| fail(&e))?;
    let mut times: Vec<i64> = samples.iter().map(|s| s.1).collect();
    times.sort_unstable();
    let mut next = times.into_iter();
    let mut annex_b = Vec::new();
    let mut pass = |yuv: &openh264::decoder::DecodedYUV<'_>,
                    next: &mut std::vec::IntoIter<i64>|
     -> Result<(), DatasetError> {
        let (w, h) = yuv.dimensions();
        let (sy, su, sv) = yuv.strides();
        let pts = next
            .next()
            .ok_or_else(|| fail(&"more frames decoded than the track holds"))?;
        emit(
            pts,
            Planes {
                width: w,
                height: h,
                y: (yuv.y(), sy),
                u: (yuv.u(), su),
                v: (yuv.v(), sv),
            },
        )
    };
    for (i, &(sample, _)) in samples.iter().enumerate() {
        annex_b.clear();
        if i == 0 {
            annex_b.extend_from_slice(parameter_sets);
        }
        let mut rest = sample;
        while !rest.is_empty() {
            if rest.len() < length_size {
                return Err(fail(&format!("sample {i}: a truncated NAL length")));
            }
            let len = rest[..length_size]
                .iter()
                .fold(0usize, |n, &b| (n << 8) | usize::from(b));
            let body = rest[length_size..]
                .get(..len)
                .ok_or_else(|| fail(&format!("sample {i}: a NAL unit runs past the sample")))?;
            annex_b.extend_from_slice(&[0, 0, 0, 1]);
            annex_b.extend_from_slice(body);
            rest = &rest[length_size + len..];
        }
        let decoded = decoder
            .decode(&annex_b)
            .map_err(|e| fail(&format!("sample {i}: {e}")))?;
        if let Some(yuv) = decoded {
            pass(&yuv, &mut next)?;
        }
    }
    for yuv in decoder.flush_remaining().map_err(|e| fail(&e))? {
        pass(&yuv, &mut next)?;
    }
    Ok(())
}

/// Each sample goes in with its presentation time, and each picture comes out carrying it.
fn decode_av1(
    path: &Path,
    samples: &[(&[u8], i64)],
    emit: &mut Emit<'_>,
) -> Result<(), DatasetError> {
    let fail = |m: &dyn std::fmt::Display| DatasetError::video(path, m);
    let mut settings = Settings::new();
    settings.set_n_threads(1);
    settings.set_max_frame_delay(1);
    let mut decoder = Av1Decoder::with_settings(&settings).map_err(|e| fail(&e))?;
    let mut drain = |decoder: &mut Av1Decoder| -> Result<(), DatasetError> {
        loop {
            match decoder.get_picture() {
                Ok(picture) => {
                    if picture.pixel_layout() != PixelLayout::I420 || picture.bit_depth() != 8 {
                        return Err(fail(&format!(
                            "a {:?} {}-bit picture; this build reads 8-bit 4:2:0",
                            picture.pixel_layout(),
                            picture.bit_depth()
                        )));
                    }
                    let plane = |c| (picture.plane(c), picture.stride(c) as usize);
                    let (y, u, v) = (
                        plane(PlanarImageComponent::Y),
                        plane(PlanarImageComponent::U),
                        plane(PlanarImageComponent::V),
                    );
                    emit(
                        picture.timestamp().unwrap_or_default(),
                        Planes {
                            width: picture.width() as usize,
                            height: picture.height() as usize,
                            y: (y.0.as_ref(), y.1),
                            u: (u.0.as_ref(), u.1),
                            v: (v.0.as_ref(), v.1),
                        },
                    )?;
                }
                Err(e) if e.is_again() => return Ok(()),
                Err(e) => return Err(fail(&e)),
            }
        }
    };
    for (i, &(sample, pts)) in samples.iter().enumerate() {
        let sent = decoder.send_data(sample.to_vec(), None, Some(pts), None);
        match sent {
            Ok(()) => {}
            Err(e) if e.is_again() => {
                // The decoder takes the rest once its pictures are out; a bound keeps a
                // decoder that never does from hanging the read.
                let mut tries = 0;
                loop {
                    drain(&mut decoder)?;
                    match decoder.send_pending_data() {
                        Ok(()) => break,
                        Err(e) if e.is_again() && tries < 64 => tries += 1,
                        Err(e) => return Err(fail(&format!("sample {i}: {e}"))),
                    }
                }
            }
            Err(e) => return Err(fail(&format!("sample {i}: {e}"))),
        }
        drain(&mut decoder)?;
    }
    drain(&mut decoder)
}
