//! A LeRobot v3.0 dataset read back into the curated format, so `zm-train` trains on it.
//!
//! Every row is checked against the episodes table and LeRobot's own clock rule
//! (`timestamp = frame_index / fps` within [`TIMESTAMP_TOLERANCE_S`]); the images' bytes are
//! written as they are when they are JPEG, and re-encoded otherwise. A current image stored as
//! video is decoded file by file and saved as JPEG.

use std::path::{Path, PathBuf};

use super::features::{self, Frame};
use super::info::Info;
use super::tables::{self, EpisodeRow};
use super::videos::DecodedFiles;
use crate::format::{ClipInfo, DatasetError, DatasetSpec, DatasetWriter, Manifest, SampleRow};

/// LeRobot's `tolerance_s` for matching a frame's timestamp.
pub const TIMESTAMP_TOLERANCE_S: f64 = 1e-4;

/// A LeRobot dataset opened for reading: its info and tables, its data files not yet read.
#[derive(Debug, Clone)]
pub struct LerobotDataset {
    pub root: PathBuf,
    pub info: Info,
    pub episodes: Vec<EpisodeRow>,
    pub tasks: Vec<String>,
    pub data_files: Vec<PathBuf>,
}

impl LerobotDataset {
    /// Reads `meta/` and lists the data files; checks that the episode table tiles
    /// `0..total_frames` in order.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let info = Info::read(root)?;
        let episodes = tables::read_episodes(root)?;
        let tasks = tables::read_tasks(root)?;
        let data_files = tables::parquet_files(&root.join(super::DATA_DIR))?;
        let episodes_dir = root.join(super::EPISODES_DIR);
        // A count that disagrees between the table and info.json names both files.
        let info_path = root.join(super::INFO_FILE);
        let fail = |f: &str, m: String| DatasetError::Field {
            path: episodes_dir.clone(),
            field: f.into(),
            message: m,
        };
        if episodes.len() as u64 != info.total_episodes {
            return Err(fail(
                "episode_index",
                format!(
                    "{} episodes, {} says {}",
                    episodes.len(),
                    info_path.display(),
                    info.total_episodes
                ),
            ));
        }
        let mut next = 0i64;
        for (i, e) in episodes.iter().enumerate() {
            if e.episode_index != i as i64
                || e.from_index != next
                || e.length < 1
                || e.to_index != e.from_index + e.length
            {
                return Err(fail(
                    &format!("episode {i}"),
                    format!(
                        "index {}, rows {}..{} of length {}: episodes must be numbered from 0 and tile the rows in order",
                        e.episode_index, e.from_index, e.to_index, e.length
                    ),
                ));
            }
            next = e.to_index;
        }
        if next as u64 != info.total_frames {
            return Err(fail(
                "length",
                format!(
                    "episodes hold {next} frames, {} says {}",
                    info_path.display(),
                    info.total_frames
                ),
            ));
        }
        Ok(Self {
            root: root.to_path_buf(),
            info,
            episodes,
            tasks,
            data_files,
        })
    }
}

/// Imports the LeRobot dataset at `src` as a curated dataset at `out`. `progress` is told
/// `(episodes done, episodes)`.
pub fn import(
    src: &Path,
    out: &Path,
    overwrite: bool,
    progress: &dyn Fn(u64, u64),
) -> Result<Manifest, DatasetError> {
    let ds = LerobotDataset::open(src)?;
    let z = ds.info.zeromimic().clone();
    let size = ds.info.image_size();
    let spec = DatasetSpec {
        skill: z.skill,
        action_repr: z.action_repr,
        chunk: z.chunk,
        stride: z.stride,
        sfm: z.sfm,
        image_size: size,
        provenance: serde_json::json!({
            "tool": concat!("zm-data ", env!("CARGO_PKG_VERSION")),
            "imported_from": src,
            "lerobot_provenance": z.provenance,
        }),
    };
    let mut writer = DatasetWriter::create(out, spec, overwrite)?;
    match copy_rows(&ds, &mut writer, progress) {
        Ok(()) => writer.finish(),
        Err(e) => {
            // A refused import leaves nothing behind, not even its staging directory.
            let _ = std::fs::remove_dir_all(writer.root());
            Err(e)
        }
    }
}

/// Every data row, checked, into `writer`, one episode at a time.
fn copy_rows(
    ds: &LerobotDataset,
    writer: &mut DatasetWriter,
    progress: &dyn Fn(u64, u64),
) -> Result<(), DatasetError> {
    let z = ds.info.zeromimic();
    let size = ds.info.image_size();
    let video = ds.info.image_is_video();
    let mut videos = DecodedFiles::default();
    let mut pending: Vec<Frame> = Vec::new();
    let mut episode = 0usize;
    let mut global = 0i64;
    let total = ds.episodes.len() as u64;
    for path in &ds.data_files {
        let mut frames = Vec::new();
        for batch in tables::read_table(path)? {
            features::from_batch(&batch, z.chunk, !video, &mut frames)
                .map_err(|m| DatasetError::parquet(path, m))?;
        }
        for frame in frames {
            check_frame(path, ds, &frame, episode, global, pending.len())?;
            global += 1;
            pending.push(frame);
            if pending.len() as i64 == ds.episodes[episode].length {
                if video {
                    frames_from_video(ds, episode, &mut videos, &mut pending)?;
                }
                let clip = z.clips[episode].clone();
                let task = ds.episodes[episode].task.clone();
                write_episode(writer, path, clip, task, std::mem::take(&mut pending), size)?;
                episode += 1;
                progress(episode as u64, total);
            }
        }
    }
    if episode != ds.episodes.len() {
        return Err(DatasetError::Field {
            path: ds.root.join(super::DATA_DIR),
            field: "rows".into(),
            message: format!(
                "the data files end in episode {episode} of {}",
                ds.episodes.len()
            ),
        });
    }
    Ok(())
}

/// Fills each frame's image from the episode's video: the frame shown at the episode's
/// `from_timestamp` plus the row's `timestamp`, as LeRobot reads it, within its tolerance.
fn frames_from_video(
    ds: &LerobotDataset,
    episode: usize,
    videos: &mut DecodedFiles,
    frames: &mut [Frame],
) -> Result<(), DatasetError> {
    let episodes = ds.root.join(super::EPISODES_DIR);
    let span = ds.episodes[episode]
        .video
        .ok_or_else(|| DatasetError::Field {
            path: episodes.clone(),
            field: format!("videos/{}/from_timestamp", features::IMAGE),
            message: format!("missing for episode {episode}, whose current image is video"),
        })?;
    let template = ds.info.video_path.as_deref().unwrap_or_default();
    let file = videos.get(&ds.root, template, &span, ds.info.image_size())?;
    for f in frames {
        let t = span.from_timestamp + f64::from(f.timestamp);
        let jpeg = file.at(t, TIMESTAMP_TOLERANCE_S).ok_or_else(|| {
            DatasetError::video(
                &file.path,
                format!(
                    "no frame at {t:.4} s (episode {episode}, frame {}) within {TIMESTAMP_TOLERANCE_S} s",
                    f.frame_index
                ),
            )
        })?;
        f.image = std::sync::Arc::new(jpeg.to_vec());
    }
    Ok(())
}

/// Row `global` must be frame `position` of episode `episode`, on LeRobot's clock.
fn check_frame(
    path: &Path,
    ds: &LerobotDataset,
    f: &Frame,
    episode: usize,
    global: i64,
    position: usize,
) -> Result<(), DatasetError> {
    let fail = |field: &str, message: String| DatasetError::Field {
        path: path.to_path_buf(),
        field: format!("{field} (row {global})"),
        message,
    };
    if episode >= ds.episodes.len() {
        return Err(fail(
            "episode_index",
            "more rows than the episodes table holds".into(),
        ));
    }
    if f.episode_index != episode as i64 {
        return Err(fail(
            "episode_index",
            format!("is {}, expected {episode}", f.episode_index),
        ));
    }
    if f.index != global {
        return Err(fail("index", format!("is {}, expected {global}", f.index)));
    }
    if f.frame_index != position as i64 {
        return Err(fail(
            "frame_index",
            format!("is {}, expected {position}", f.frame_index),
        ));
    }
    let expected = position as f64 / f64::from(ds.info.fps);
    let off = (f64::from(f.timestamp) - expected).abs();
    if off.is_nan() || off > TIMESTAMP_TOLERANCE_S {
        return Err(fail(
            "timestamp",
            format!(
                "is {} s, but frame {position} at {} fps is at {expected} s (tolerance {TIMESTAMP_TOLERANCE_S} s)",
                f.timestamp, ds.info.fps
            ),
        ));
    }
    if f.source_frame < 0 {
        return Err(fail("source_frame", format!("is {}", f.source_frame)));
    }
    Ok(())
}

fn write_episode(
    writer: &mut DatasetWriter,
    path: &Path,
    mut clip: ClipInfo,
    task: String,
    frames: Vec<Frame>,
    size: (u32, u32),
) -> Result<(), DatasetError> {
    // Info::read checked that the id can name a directory and is unique.
    let id = &clip.narration_id;
    if clip.narration.is_empty() {
        clip.narration = task;
    }
    clip.goal_image = format!("goals/{id}.jpg");
    let root = writer.root().to_path_buf();
    put_image(&root, &clip.goal_image, &frames[0].goal, size)
        .map_err(|e| image_error(path, features::GOAL, frames[0].index, e))?;
    let mut rows = Vec::with_capacity(frames.len());
    for f in frames {
        let image = format!(
            "frames/{id}/{}",
            crate::epic::frames::frame_name(f.source_frame as u64)
        );
        if root.join(&image).exists() {
            return Err(DatasetError::Field {
                path: path.to_path_buf(),
                field: format!("{} (row {})", features::SOURCE_FRAME, f.index),
                message: format!(
                    "frame {} appears twice in episode {}",
                    f.source_frame, f.episode_index
                ),
            });
        }
        put_image(&root, &image, &f.image, size)
            .map_err(|e| image_error(path, features::IMAGE, f.index, e))?;
        rows.push(SampleRow {
            clip: 0,
            frame: f.source_frame as u64,
            state: f.state,
            action: f.action,
            action_is_pad: f.action_is_pad,
            image,
        });
    }
    writer.add_clip(clip, rows)
}

/// An image that cannot be decoded is the data file's error, at its row; a write error stays
/// the written file's.
fn image_error(path: &Path, feature: &str, row: i64, e: DatasetError) -> DatasetError {
    match e {
        DatasetError::Image { message, .. } => DatasetError::Field {
            path: path.to_path_buf(),
            field: format!("{feature} (row {row})"),
            message: format!("cannot decode the image: {message}"),
        },
        other => other,
    }
}

/// Writes an encoded image of the dataset's size at `relative`: JPEG bytes as they are, anything
/// else decoded and saved as JPEG.
fn put_image(
    root: &Path,
    relative: &str,
    bytes: &[u8],
    size: (u32, u32),
) -> Result<(), DatasetError> {
    let path = root.join(relative);
    let bad = |e: &dyn std::fmt::Display| DatasetError::Image {
        path: path.clone(),
        message: e.to_string(),
    };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| bad(&e))?;
    let is_jpeg = reader.format() == Some(image::ImageFormat::Jpeg);
    let dims = reader.into_dimensions().map_err(|e| bad(&e))?;
    // Checked before decoding, so a damaged header cannot make the decoder allocate more than
    // an image of the declared size.
    if dims != size {
        return Err(bad(&format!(
            "the image is {}×{}, the feature says {}×{}",
            dims.0, dims.1, size.0, size.1
        )));
    }
    if is_jpeg {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
        }
        return std::fs::write(&path, bytes).map_err(|e| DatasetError::io(&path, e));
    }
    let decoded = image::load_from_memory(bytes)
        .map_err(|e| bad(&e))?
        .to_rgb8();
    DatasetWriter::write_image(root, relative, &decoded, size)
}
