//! The current-image feature stored as mp4 video, as LeRobot v3.0 lays it out: episodes one
//! after another in `videos/{key}/chunk-XXX/file-XXX.mp4`, each episode's place in its file given
//! by `videos/{key}/from_timestamp` and `to_timestamp` in the episodes table.

use std::path::{Path, PathBuf};

use image::RgbImage;

use super::features::IMAGE;
use super::info::{CHUNKS_SIZE, VIDEO_FILE_MB};
use crate::format::DatasetError;
use crate::video::{self, Codec, KEYFRAME_INTERVAL, VideoSettings, VideoWriter};

/// `info.json`'s `video_path`.
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// Where one episode's frames are in the video files.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoSpan {
    pub chunk_index: i64,
    pub file_index: i64,
    /// Seconds into the file of the episode's first frame, and just past its last.
    pub from_timestamp: f64,
    pub to_timestamp: f64,
}

/// `video_path` filled in, checked to be a relative path inside the dataset.
pub fn video_file(
    root: &Path,
    template: &str,
    key: &str,
    chunk: i64,
    file: i64,
) -> Result<PathBuf, DatasetError> {
    let rel = template
        .replace("{video_key}", key)
        .replace("{chunk_index:03d}", &format!("{chunk:03}"))
        .replace("{file_index:03d}", &format!("{file:03}"));
    let inside = Path::new(&rel)
        .components()
        .all(|c| matches!(c, std::path::Component::Normal(_)));
    if rel.contains('{') || !inside || chunk < 0 || file < 0 {
        return Err(DatasetError::Field {
            path: root.join(super::INFO_FILE),
            field: "video_path".into(),
            message: format!(
                "{template:?} gives {rel:?} for chunk {chunk}, file {file}: expected a path \
                 inside the dataset with {{video_key}}, {{chunk_index:03d}} and {{file_index:03d}}"
            ),
        });
    }
    Ok(root.join(rel))
}

/// The video files of an export: episodes are appended to the open file, and a new file starts
/// at the first episode boundary past [`VIDEO_FILE_MB`].
pub struct VideoFiles {
    root: PathBuf,
    settings: VideoSettings,
    open: Option<VideoWriter>,
    file_index: u64,
}

impl VideoFiles {
    pub fn new(root: &Path, codec: Codec, size: (u32, u32), fps: u32) -> Self {
        Self {
            root: root.to_path_buf(),
            settings: VideoSettings {
                codec,
                width: size.0,
                height: size.1,
                fps,
                keyframe_interval: KEYFRAME_INTERVAL,
            },
            open: None,
            file_index: 0,
        }
    }

    /// Appends one episode's frames; returns where they went.
    pub fn write_episode(&mut self, frames: &[RgbImage]) -> Result<VideoSpan, DatasetError> {
        if self
            .open
            .as_ref()
            .is_some_and(|w| w.bytes() >= VIDEO_FILE_MB << 20)
        {
            self.close()?;
            self.file_index += 1;
        }
        let (chunk, file) = (
            (self.file_index / CHUNKS_SIZE) as i64,
            (self.file_index % CHUNKS_SIZE) as i64,
        );
        if self.open.is_none() {
            let path = video_file(&self.root, VIDEO_PATH, IMAGE, chunk, file)?;
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
            }
            self.open = Some(VideoWriter::create(&path, self.settings)?);
        }
        let writer = self.open.as_mut().expect("opened above");
        let fps = f64::from(self.settings.fps);
        let from = writer.frames();
        for frame in frames {
            writer.push(frame)?;
        }
        Ok(VideoSpan {
            chunk_index: chunk,
            file_index: file,
            from_timestamp: from as f64 / fps,
            to_timestamp: writer.frames() as f64 / fps,
        })
    }

    pub fn close(&mut self) -> Result<(), DatasetError> {
        match self.open.take() {
            Some(w) => w.finish().map(|_| ()),
            None => Ok(()),
        }
    }
}

/// The frames of one video file as JPEG, by frame position in the file, decoded once for all
/// the episodes it holds.
pub struct DecodedFile {
    pub path: PathBuf,
    /// Presentation time (s) and JPEG bytes, in presentation order.
    pub frames: Vec<(f64, Vec<u8>)>,
}

/// JPEG quality of frames taken out of a video: near-lossless over the video's own loss.
pub const JPEG_QUALITY: u8 = 95;

impl DecodedFile {
    pub fn read(path: &Path, size: (u32, u32)) -> Result<Self, DatasetError> {
        let mut frames = Vec::new();
        let info = video::read_video(path, &mut |t, image| {
            let mut jpeg = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, JPEG_QUALITY)
                .encode_image(&image)
                .map_err(|e| DatasetError::video(path, e))?;
            frames.push((t, jpeg));
            Ok(())
        })?;
        if (info.width, info.height) != size {
            return Err(DatasetError::video(
                path,
                format!(
                    "frames are {}×{}, the feature says {}×{}",
                    info.width, info.height, size.0, size.1
                ),
            ));
        }
        frames.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Self {
            path: path.to_path_buf(),
            frames,
        })
    }

    /// The frame shown at `t` seconds, within `tolerance`.
    pub fn at(&self, t: f64, tolerance: f64) -> Option<&[u8]> {
        let i = self.frames.partition_point(|f| f.0 < t - tolerance);
        self.frames
            .get(i)
            .filter(|f| (f.0 - t).abs() <= tolerance)
            .map(|f| f.1.as_slice())
    }
}

/// The decoded file of an import: one held at a time, since episodes come in file order.
#[derive(Default)]
pub struct DecodedFiles {
    current: Option<((i64, i64), DecodedFile)>,
}

impl DecodedFiles {
    pub fn get(
        &mut self,
        root: &Path,
        template: &str,
        span: &VideoSpan,
        size: (u32, u32),
    ) -> Result<&DecodedFile, DatasetError> {
        let key = (span.chunk_index, span.file_index);
        if self.current.as_ref().is_none_or(|(k, _)| *k != key) {
            self.current = None;
            let path = video_file(root, template, IMAGE, key.0, key.1)?;
            self.current = Some((key, DecodedFile::read(&path, size)?));
        }
        Ok(&self.current.as_ref().expect("filled above").1)
    }
}
