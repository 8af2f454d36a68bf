//! A curated dataset written as a LeRobot v3.0 dataset: one episode per clip, the narration as
//! its task, the images inside the parquet or the current image as mp4 video.
//!
//! The export is built in a sibling directory and renamed into place when complete.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use arrow_schema::Schema;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use rayon::prelude::*;

use super::features::{self, Frame};
use super::info::{
    CHUNKS_SIZE, CODEBASE_VERSION, DATA_FILE_MB, DATA_PATH, Info, VIDEO_FILE_MB, ZeromimicInfo,
    file_path, video_info,
};
use super::stats::{self, ImageStats};
use super::tables::{self, EpisodeRow};
use super::videos::{VIDEO_PATH, VideoFiles};
use super::{INFO_FILE, STATS_FILE};
use crate::format::{DatasetError, DatasetReader, Manifest, REPORT_FILE, SampleRow};
use crate::video::Codec;

/// How the images are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VideoMode {
    /// As `image` features: the frames' JPEG bytes inside the parquet.
    None,
    /// The current image as H.264 mp4 video (OpenH264, Constrained Baseline): plays anywhere.
    H264,
    /// The current image as AV1 mp4 video (rav1e): LeRobot's default codec.
    Av1,
}

impl VideoMode {
    /// The codec of the current-image video, if it is one.
    pub fn codec(self) -> Option<Codec> {
        match self {
            VideoMode::None => None,
            VideoMode::H264 => Some(Codec::H264),
            VideoMode::Av1 => Some(Codec::Av1),
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ExportSummary {
    pub out: PathBuf,
    pub episodes: u64,
    pub frames: u64,
    pub tasks: u64,
    pub fps: u32,
    /// Every file written, relative to `out`, with its size in bytes.
    pub files: BTreeMap<String, u64>,
    pub seconds: f64,
}

impl ExportSummary {
    pub fn bytes(&self) -> u64 {
        self.files.values().sum()
    }
}

/// Writes the curated dataset at `dataset` to `out` as LeRobot v3.0. `progress` is told
/// `(clips done, clips)`.
pub fn export(
    dataset: &Path,
    out: &Path,
    video: VideoMode,
    overwrite: bool,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<ExportSummary, DatasetError> {
    let started = Instant::now();
    if out.exists() && !overwrite {
        return Err(DatasetError::Exists {
            path: out.to_path_buf(),
        });
    }
    let reader = DatasetReader::open(dataset)?;
    let staging = crate::format::staging_dir(out)?;
    match write_all(&reader, &staging, video.codec(), progress) {
        Ok((episodes, frames, tasks, fps)) => {
            let files = super::file_sizes(&staging)?;
            zm_core::atomic::replace_dir(&staging, out).map_err(|e| DatasetError::io(out, e))?;
            Ok(ExportSummary {
                out: out.to_path_buf(),
                episodes,
                frames,
                tasks,
                fps,
                files,
                seconds: started.elapsed().as_secs_f64(),
            })
        }
        Err(e) => {
            // A failed export leaves nothing behind, not even its staging directory.
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// Writes the whole export into `staging`, the current image as `video` when given; returns
/// (episodes, frames, tasks, fps).
fn write_all(
    reader: &DatasetReader,
    staging: &Path,
    video: Option<Codec>,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(u64, u64, u64, u32), DatasetError> {
    let dataset = reader.root();
    let manifest = reader.manifest().clone();
    let rows = reader.iter().collect::<Result<Vec<_>, _>>()?;
    let source_fps = source_fps(dataset);
    let fps = (source_fps.round() as u32).max(1);

    let (tasks, clip_task) = tasks(&manifest);
    let size = (manifest.image_width, manifest.image_height);
    let mut writer = DataFiles::new(staging, manifest.chunk, video.is_none())?;
    let mut videos = video.map(|codec| VideoFiles::new(staging, codec, size, fps));
    let mut episodes = Vec::with_capacity(manifest.clips.len());
    let mut image_stats = (ImageStats::default(), ImageStats::default());
    let mut index = 0i64;
    let mut start = 0usize;
    for (e, clip) in manifest.clips.iter().enumerate() {
        let end = start + clip.samples as usize;
        let clip_rows = &rows[start..end];
        start = end;
        let goal_path = dataset.join(&clip.goal_image);
        let goal =
            Arc::new(std::fs::read(&goal_path).map_err(|err| DatasetError::io(&goal_path, err))?);
        let task_index = clip_task[e] as i64;
        let mut frames: Vec<Frame> = clip_rows
            .par_iter()
            .enumerate()
            .map(|(i, row)| {
                let path = dataset.join(&row.image);
                let image = std::fs::read(&path).map_err(|err| DatasetError::io(&path, err))?;
                Ok(frame(
                    row,
                    image,
                    &goal,
                    &clip.goal_image,
                    e as i64,
                    i as i64,
                    index + i as i64,
                    task_index,
                    fps,
                ))
            })
            .collect::<Result<_, DatasetError>>()?;
        let decoded: Vec<image::RgbImage> = frames
            .par_iter()
            .zip(clip_rows)
            .map(|(f, row)| decode(&dataset.join(&row.image), &f.image))
            .collect::<Result<_, _>>()?;
        let current = decoded
            .par_iter()
            .fold(ImageStats::default, |mut s, image| {
                s.push(image, 1);
                s
            })
            .reduce(ImageStats::default, ImageStats::merge);
        let video_span = match &mut videos {
            Some(videos) => {
                let span = videos.write_episode(&decoded)?;
                // The frames are in the video now; the data rows carry no copy.
                for f in &mut frames {
                    f.image = Arc::default();
                }
                Some(span)
            }
            None => None,
        };
        image_stats.0 = std::mem::take(&mut image_stats.0).merge(current);
        image_stats
            .1
            .push(&decode(&goal_path, &goal)?, frames.len() as u64);
        let (data_chunk, data_file) = writer.write_episode(&frames)?;
        episodes.push(EpisodeRow {
            episode_index: e as i64,
            task: tasks[task_index as usize].clone(),
            length: frames.len() as i64,
            data_chunk,
            data_file,
            from_index: index,
            to_index: index + frames.len() as i64,
            video: video_span,
        });
        index += frames.len() as i64;
        progress(e as u64 + 1, manifest.clips.len() as u64);
    }
    writer.close()?;
    if let Some(videos) = &mut videos {
        videos.close()?;
    }
    tables::write_episodes(staging, &episodes)?;
    tables::write_tasks(staging, &tasks)?;

    let stats = stats_json(&manifest, &rows, &episodes, &clip_task, fps, image_stats);
    write_json(&staging.join(STATS_FILE), &stats)?;
    let info = Info {
        codebase_version: CODEBASE_VERSION.into(),
        robot_type: None,
        total_episodes: episodes.len() as u64,
        total_frames: index as u64,
        total_tasks: tasks.len() as u64,
        chunks_size: CHUNKS_SIZE,
        data_files_size_in_mb: DATA_FILE_MB,
        video_files_size_in_mb: VIDEO_FILE_MB,
        fps,
        splits: BTreeMap::from([("train".into(), format!("0:{}", episodes.len()))]),
        data_path: DATA_PATH.into(),
        video_path: video.map(|_| VIDEO_PATH.into()),
        features: features::info_features(
            manifest.chunk,
            size,
            video.map(|codec| video_info(codec, size, fps)),
        ),
        zeromimic: Some(ZeromimicInfo {
            skill: manifest.skill,
            action_repr: manifest.action_repr,
            chunk: manifest.chunk,
            stride: manifest.stride,
            sfm: manifest.sfm,
            source_fps,
            clips: manifest.clips.clone(),
            provenance: serde_json::json!({
                "tool": concat!("zm-data ", env!("CARGO_PKG_VERSION")),
                "exported_from": dataset,
                "dataset_provenance": manifest.provenance,
            }),
        }),
    };
    write_json(
        &staging.join(INFO_FILE),
        &serde_json::to_value(&info).map_err(|e| json_error(&staging.join(INFO_FILE), e))?,
    )?;
    Ok((episodes.len() as u64, index as u64, tasks.len() as u64, fps))
}

#[allow(clippy::too_many_arguments)]
fn frame(
    row: &SampleRow,
    image: Vec<u8>,
    goal: &Arc<Vec<u8>>,
    goal_name: &str,
    episode: i64,
    frame_index: i64,
    index: i64,
    task_index: i64,
    fps: u32,
) -> Frame {
    Frame {
        state: row.state,
        action: row.action.clone(),
        action_is_pad: row.action_is_pad.clone(),
        image: Arc::new(image),
        image_name: file_name(&row.image),
        goal: goal.clone(),
        goal_name: file_name(goal_name),
        source_frame: row.frame as i64,
        timestamp: (frame_index as f64 / f64::from(fps)) as f32,
        frame_index,
        episode_index: episode,
        index,
        task_index,
    }
}

fn file_name(path: &str) -> String {
    Path::new(path)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn decode(path: &Path, bytes: &[u8]) -> Result<image::RgbImage, DatasetError> {
    image::load_from_memory(bytes)
        .map(|i| i.to_rgb8())
        .map_err(|e| DatasetError::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}

/// The distinct tasks in order of first appearance, and each clip's index among them. A clip's
/// task is its narration, or the skill's name for datasets curated before narrations were kept.
fn tasks(manifest: &Manifest) -> (Vec<String>, Vec<usize>) {
    let mut tasks: Vec<String> = Vec::new();
    let mut clip_task = Vec::with_capacity(manifest.clips.len());
    for clip in &manifest.clips {
        let text = match clip.narration.trim() {
            "" => manifest.skill.to_string(),
            n => n.to_string(),
        };
        let index = tasks.iter().position(|t| *t == text).unwrap_or_else(|| {
            tasks.push(text);
            tasks.len() - 1
        });
        clip_task.push(index);
    }
    (tasks, clip_task)
}

/// The source videos' median frame rate from the curation report (EPIC's 50 when it has none).
fn source_fps(dataset: &Path) -> f64 {
    let report: Option<crate::curate::CurationReport> = std::fs::read(dataset.join(REPORT_FILE))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let mut fps: Vec<f64> = report
        .map(|r| {
            r.fps
                .into_values()
                .filter(|f| f.is_finite() && *f > 0.0)
                .collect()
        })
        .unwrap_or_default();
    fps.sort_by(f64::total_cmp);
    fps.get(fps.len() / 2).copied().unwrap_or(50.0)
}

fn stats_json(
    manifest: &Manifest,
    rows: &[SampleRow],
    episodes: &[EpisodeRow],
    clip_task: &[usize],
    fps: u32,
    images: (ImageStats, ImageStats),
) -> serde_json::Value {
    // Component k of every row's values (a row's values cycle through the n components).
    let component = |n: usize, get: &dyn Fn(&SampleRow) -> Vec<f64>| -> Vec<Vec<f64>> {
        let mut c = vec![Vec::new(); n];
        for r in rows {
            for (k, v) in get(r).into_iter().enumerate() {
                c[k % n].push(v);
            }
        }
        c
    };
    let state = component(6, &|r| r.state.iter().map(|&v| f64::from(v)).collect());
    // Per pose component over every real (unpadded) step, so the statistics broadcast over
    // LeRobot's `[chunk, 6]` action the way its own per-dimension statistics do.
    let action = component(6, &|r| {
        r.action
            .chunks(6)
            .zip(&r.action_is_pad)
            .filter(|(_, pad)| !**pad)
            .flat_map(|(step, _)| step.iter().map(|&v| f64::from(v)))
            .collect()
    });
    let pad = component(manifest.chunk, &|r| {
        r.action_is_pad
            .iter()
            .map(|&p| f64::from(u8::from(p)))
            .collect()
    });
    let mut per_frame: [Vec<f64>; 5] = Default::default();
    for (ep, &task) in episodes.iter().zip(clip_task) {
        let task = task as f64;
        for i in 0..ep.length {
            per_frame[0].push(i as f64 / f64::from(fps));
            per_frame[1].push(i as f64);
            per_frame[2].push(ep.episode_index as f64);
            per_frame[3].push((ep.from_index + i) as f64);
            per_frame[4].push(task);
        }
    }
    let source: Vec<f64> = rows.iter().map(|r| r.frame as f64).collect();
    let [timestamp, frame_index, episode_index, index, task_index] = per_frame;
    serde_json::json!({
        features::STATE: stats::vector(state),
        features::ACTION: stats::vector(action),
        features::ACTION_IS_PAD: stats::vector(pad),
        features::IMAGE: images.0.to_json(),
        features::GOAL: images.1.to_json(),
        features::SOURCE_FRAME: stats::vector(vec![source]),
        features::TIMESTAMP: stats::vector(vec![timestamp]),
        features::FRAME_INDEX: stats::vector(vec![frame_index]),
        features::EPISODE_INDEX: stats::vector(vec![episode_index]),
        features::INDEX: stats::vector(vec![index]),
        features::TASK_INDEX: stats::vector(vec![task_index]),
    })
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), DatasetError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    }
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| json_error(path, e))?;
    std::fs::write(path, bytes).map_err(|e| DatasetError::io(path, e))
}

fn json_error(path: &Path, e: serde_json::Error) -> DatasetError {
    DatasetError::Field {
        path: path.to_path_buf(),
        field: "json".into(),
        message: e.to_string(),
    }
}

/// The data parquet files: episodes are appended to the open file, and a new file starts at the
/// first episode boundary past [`DATA_FILE_MB`].
struct DataFiles {
    root: PathBuf,
    chunk: usize,
    schema: Arc<Schema>,
    open: Option<(ArrowWriter<File>, PathBuf, u64)>,
    file_index: u64,
}

impl DataFiles {
    fn new(root: &Path, chunk: usize, image_column: bool) -> Result<Self, DatasetError> {
        Ok(Self {
            root: root.to_path_buf(),
            chunk,
            schema: Arc::new(features::data_schema(chunk, image_column)),
            open: None,
            file_index: 0,
        })
    }

    /// Appends one episode; returns the `(chunk, file)` index it went to.
    fn write_episode(&mut self, frames: &[Frame]) -> Result<(i64, i64), DatasetError> {
        if self
            .open
            .as_ref()
            .is_some_and(|(_, _, bytes)| *bytes >= DATA_FILE_MB << 20)
        {
            self.close()?;
            self.file_index += 1;
        }
        if self.open.is_none() {
            let rel = file_path("data", self.file_index);
            let path = self.root.join(&rel);
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
            }
            let file = File::create(&path).map_err(|e| DatasetError::io(&path, e))?;
            let props = WriterProperties::builder()
                .set_compression(Compression::SNAPPY)
                .set_max_row_group_row_count(Some(1000))
                .build();
            let w = ArrowWriter::try_new(file, self.schema.clone(), Some(props))
                .map_err(|e| DatasetError::parquet(&path, e))?;
            self.open = Some((w, path, 0));
        }
        let (w, path, bytes) = self.open.as_mut().expect("opened above");
        for part in frames.chunks(256) {
            let batch = features::to_batch(&self.schema, self.chunk, part)
                .map_err(|e| DatasetError::parquet(path, e))?;
            w.write(&batch)
                .map_err(|e| DatasetError::parquet(path, e))?;
        }
        *bytes += frames
            .iter()
            .map(|f| (f.image.len() + f.goal.len() + 64 + f.action.len() * 4) as u64)
            .sum::<u64>();
        Ok((
            (self.file_index / CHUNKS_SIZE) as i64,
            (self.file_index % CHUNKS_SIZE) as i64,
        ))
    }

    fn close(&mut self) -> Result<(), DatasetError> {
        if let Some((w, path, _)) = self.open.take() {
            w.close().map_err(|e| DatasetError::parquet(&path, e))?;
        }
        Ok(())
    }
}
