//! RGB frames to an mp4 file: H.264 (OpenH264) or AV1 (rav1e), muxed by muxide.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::RgbImage;
use muxide::api::{Muxer, MuxerBuilder, VideoCodec};
use openh264::encoder::{
    BitRate, Encoder as H264Encoder, EncoderConfig as H264Config, FrameRate, FrameType,
    IntraFramePeriod, QpRange, RateControlMode, VuiConfig,
};
use rav1e::prelude::{
    ChromaSampling, ColorDescription, ColorPrimaries, Config as Av1Config, Context as Av1Context,
    EncoderConfig as Av1EncoderConfig, EncoderStatus, FrameType as Av1FrameType,
    MatrixCoefficients, PixelRange, Rational, SpeedSettings, TransferCharacteristics,
};

use super::yuv::Yuv420;
use super::{Codec, VideoSettings};
use crate::format::DatasetError;

enum Backend {
    H264(Box<H264Encoder>),
    Av1(Box<Av1Context<u8>>),
}

/// An mp4 file being written, one RGB frame at a time at a constant frame rate. Frame `k` is
/// shown at `k / fps` seconds.
pub struct VideoWriter {
    path: PathBuf,
    settings: VideoSettings,
    backend: Backend,
    muxer: Muxer<BufWriter<File>>,
    /// Frames sent to the encoder and packets muxed (AV1 hands packets back later).
    sent: u64,
    muxed: u64,
    /// Encoded bytes muxed so far.
    bytes: u64,
}

impl VideoWriter {
    /// Creates `path` for frames of `settings`' size. Both sides must be even: 4:2:0 chroma
    /// covers 2×2 pixels.
    pub fn create(path: &Path, settings: VideoSettings) -> Result<Self, DatasetError> {
        let fail = |m: &dyn std::fmt::Display| DatasetError::video(path, m);
        let (w, h) = (settings.width, settings.height);
        if w == 0 || h == 0 || w % 2 == 1 || h % 2 == 1 {
            return Err(fail(&format!(
                "{w}×{h} frames: 4:2:0 video needs even, non-zero sides"
            )));
        }
        if settings.fps == 0 || settings.keyframe_interval == 0 {
            return Err(fail(
                &"the frame rate and keyframe interval must be at least 1",
            ));
        }
        let backend = match settings.codec {
            Codec::H264 => {
                let pixels_per_second = u64::from(w) * u64::from(h) * u64::from(settings.fps);
                let config = H264Config::new()
                    .max_frame_rate(FrameRate::from_hz(settings.fps as f32))
                    .rate_control_mode(RateControlMode::Off)
                    // About one bit per pixel, with a quantiser cap so no frame is smeared.
                    .bitrate(BitRate::from_bps(
                        pixels_per_second.min(u32::MAX as u64) as u32
                    ))
                    .qp(QpRange::new(0, H264_MAX_QP))
                    // A dataset needs every frame: the rate control may not drop one.
                    .skip_frames(false)
                    .intra_frame_period(IntraFramePeriod::from_num_frames(
                        settings.keyframe_interval,
                    ))
                    .vui(VuiConfig::bt601());
                let api = openh264::OpenH264API::from_source();
                let encoder = H264Encoder::with_api_config(api, config).map_err(|e| fail(&e))?;
                Backend::H264(Box::new(encoder))
            }
            Codec::Av1 => {
                let config = Av1EncoderConfig {
                    width: w as usize,
                    height: h as usize,
                    bit_depth: 8,
                    chroma_sampling: ChromaSampling::Cs420,
                    time_base: Rational::new(1, u64::from(settings.fps)),
                    pixel_range: PixelRange::Limited,
                    color_description: Some(ColorDescription {
                        color_primaries: ColorPrimaries::BT601,
                        transfer_characteristics: TransferCharacteristics::BT601,
                        matrix_coefficients: MatrixCoefficients::BT601,
                    }),
                    min_key_frame_interval: u64::from(settings.keyframe_interval),
                    max_key_frame_interval: u64::from(settings.keyframe_interval),
                    // Frames come out in display order, one packet each: no hidden frames.
                    low_latency: true,
                    quantizer: AV1_QUANTIZER,
                    speed_settings: SpeedSettings::from_preset(AV1_SPEED),
                    // Two tiles a frame: rav1e's threads work on tiles.
                    tiles: 2,
                    ..Default::default()
                };
                let context = Av1Config::new()
                    .with_encoder_config(config)
                    .with_threads(0)
                    .new_context()
                    .map_err(|e| fail(&e))?;
                Backend::Av1(Box::new(context))
            }
        };
        let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
        let codec = match settings.codec {
            Codec::H264 => VideoCodec::H264,
            Codec::Av1 => VideoCodec::Av1,
        };
        let muxer = MuxerBuilder::new(BufWriter::new(file))
            .video(codec, w, h, f64::from(settings.fps))
            .with_fast_start(true)
            .build()
            .map_err(|e| fail(&e))?;
        Ok(Self {
            path: path.to_path_buf(),
            settings,
            backend,
            muxer,
            sent: 0,
            muxed: 0,
            bytes: 0,
        })
    }

    /// Frames written so far (sent to the encoder).
    pub fn frames(&self) -> u64 {
        self.sent
    }

    /// Encoded bytes so far: about the file's size.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Appends one frame of the writer's size.
    pub fn push(&mut self, image: &RgbImage) -> Result<(), DatasetError> {
        let size = (self.settings.width, self.settings.height);
        if image.dimensions() != size {
            return Err(DatasetError::video(
                &self.path,
                format!(
                    "frame {} is {}×{}, the video is {}×{}",
                    self.sent,
                    image.width(),
                    image.height(),
                    size.0,
                    size.1
                ),
            ));
        }
        let frame = self.sent;
        self.sent += 1;
        match &mut self.backend {
            Backend::H264(encoder) => {
                // OpenH264 takes its own buffer: converted once, straight into it.
                let buffer = Yuv420::buffer(image);
                let stream = encoder
                    .encode(&buffer)
                    .map_err(|e| DatasetError::video(&self.path, e))?;
                let keyframe = match stream.frame_type() {
                    FrameType::IDR | FrameType::I => true,
                    FrameType::P => false,
                    other => {
                        return Err(DatasetError::video(
                            &self.path,
                            format!("frame {frame}: the encoder gave a {other:?} frame"),
                        ));
                    }
                };
                let bytes = stream.to_vec();
                let pts = frame as f64 / f64::from(self.settings.fps);
                self.muxer
                    .write_video(pts, &bytes, keyframe)
                    .map_err(|e| DatasetError::video(&self.path, e))?;
                self.muxed += 1;
                self.bytes += bytes.len() as u64;
            }
            Backend::Av1(context) => {
                let yuv = Yuv420::from_rgb(image);
                let mut f = context.new_frame();
                let planes = [
                    (&yuv.y, yuv.width),
                    (&yuv.u, yuv.width / 2),
                    (&yuv.v, yuv.width / 2),
                ];
                for (plane, (data, stride)) in f.planes.iter_mut().zip(planes) {
                    plane.copy_from_raw_u8(data, stride, 1);
                }
                context
                    .send_frame(f)
                    .map_err(|e| DatasetError::video(&self.path, e))?;
                self.drain_av1()?;
            }
        }
        Ok(())
    }

    /// Muxes every AV1 packet the encoder has ready.
    fn drain_av1(&mut self) -> Result<(), DatasetError> {
        let Backend::Av1(context) = &mut self.backend else {
            return Ok(());
        };
        loop {
            match context.receive_packet() {
                Ok(packet) => {
                    if packet.input_frameno != self.muxed {
                        return Err(DatasetError::video(
                            &self.path,
                            format!(
                                "the encoder gave frame {} where frame {} was due",
                                packet.input_frameno, self.muxed
                            ),
                        ));
                    }
                    let pts = self.muxed as f64 / f64::from(self.settings.fps);
                    let keyframe = packet.frame_type == Av1FrameType::KEY;
                    self.muxer
                        .write_video(pts, &packet.data, keyframe)
                        .map_err(|e| DatasetError::video(&self.path, e))?;
                    self.muxed += 1;
                    self.bytes += packet.data.len() as u64;
                }
                Err(EncoderStatus::Encoded) => continue,
                Err(EncoderStatus::NeedMoreData | EncoderStatus::LimitReached) => return Ok(()),
                Err(e) => return Err(DatasetError::video(&self.path, e)),
            }
        }
    }

    /// Flushes the encoder and writes the file's index; returns the frames written.
    pub fn finish(mut self) -> Result<u64, DatasetError> {
        if let Backend::Av1(context) = &mut self.backend {
            context.flush();
            self.drain_av1()?;
        }
        if self.muxed != self.sent {
            return Err(DatasetError::video(
                &self.path,
                format!("{} frames sent, {} written", self.sent, self.muxed),
            ));
        }
        if self.sent == 0 {
            return Err(DatasetError::video(
                &self.path,
                "a video needs at least one frame",
            ));
        }
        let path = self.path.clone();
        self.muxer
            .finish_in_place()
            .map_err(|e| DatasetError::video(&path, e))?;
        // Flushed and synced here, so a write error is this call's, not a silent drop's.
        let file = self
            .muxer
            .into_writer()
            .into_inner()
            .map_err(|e| DatasetError::io(&path, e.into_error()))?;
        file.sync_all().map_err(|e| DatasetError::io(&path, e))?;
        Ok(self.sent)
    }
}

/// The worst quantiser OpenH264 may pick (of 51): fine detail survives.
const H264_MAX_QP: u8 = 28;
/// rav1e's base quantiser (of 255); about its default quality.
const AV1_QUANTIZER: usize = 110;
/// rav1e's fastest preset: datasets are encoded once per export, on a CPU.
const AV1_SPEED: u8 = 10;
