//! `zm-data synth`: synthetic egocentric "human video" in the raw EPIC formats, so that the real
//! readers and the curation run end to end without EPIC-KITCHENS.
//!
//! Each clip is one video: a random kitchen ([`zm_world::scene`]), a right hand that reaches for a
//! drawer or cupboard handle, grasps it and slides or swings the part (or grasps a free object on
//! the counter and picks, places, pours, cuts or stirs with it, [`zm_world::object`]), filmed by
//! a shaky head camera and rendered by [`zm_world::render`]. The hand files carry detector-like noise, the
//! EPIC-Fields file an unknown per-video scale and a few unregistered frames, and
//! `synth_truth.json` the noise-free metric truth. Output is deterministic in the seed and
//! written atomically (built in a temporary folder beside the target, then renamed).

pub mod clip;
pub mod detector;
pub mod frame_render;
pub mod hand_model;
mod object_clip;
pub mod skill;
pub mod truth;
pub mod writer;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use clip::{ClipPlan, FramePlan, plan_clip};
pub use detector::DetectorNoise;
pub use hand_model::HandModel;
pub use skill::{SynthSkill, UnknownSynthSkill};
pub use truth::{ClipTruth, SynthTruth, VideoTruth, read_truth};

use crate::epic::SparsePoint;
use zm_world::scene::KitchenConfig;

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Skills to film; clip `i` films `skills[i % skills.len()]`.
    pub skills: Vec<SynthSkill>,
    /// Number of clips (one video each).
    pub clips: usize,
    pub seed: u64,
    pub fps: f64,
    /// Length of a narrated clip in frames (reach + manipulation + hold), inclusive range.
    pub frames_per_clip: [usize; 2],
    /// Frames of video before and after the clip, inclusive range.
    pub padding_frames: [usize; 2],
    /// `[width, height]`; EPIC's frames are 456 × 256.
    pub image_size: [u32; 2],
    pub jpeg_quality: u8,
    /// Sparse points in each video's EPIC-Fields file.
    pub points_per_video: usize,
    /// Fraction of frames left out of the reconstruction.
    pub unregistered_fraction: f64,
    /// Range of the per-video SfM scale (COLMAP units per metre), drawn log-uniformly.
    pub scale_range: [f64; 2],
    pub kitchen: KitchenConfig,
    pub detector: DetectorNoise,
    /// Replace an existing output folder instead of refusing.
    pub overwrite: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            skills: SynthSkill::ARTICULATED.to_vec(),
            clips: 8,
            seed: 0,
            fps: 30.0,
            frames_per_clip: [45, 90],
            padding_frames: [3, 8],
            image_size: [456, 256],
            jpeg_quality: 90,
            points_per_video: 10_000,
            unregistered_fraction: 0.03,
            scale_range: [0.2, 5.0],
            kitchen: KitchenConfig::default(),
            detector: DetectorNoise::default(),
            overwrite: false,
        }
    }
}

impl SynthConfig {
    /// Why the configuration cannot be generated, if it cannot.
    pub fn validate(&self) -> Result<(), SynthError> {
        let fail = |m: &str| Err(SynthError::InvalidConfig(m.to_owned()));
        let rate = |r: f64| (0.0..=1.0).contains(&r);
        let d = &self.detector;
        if self.skills.is_empty() {
            return fail("skills: at least one skill is needed");
        }
        if self.clips == 0 {
            return fail("clips: at least one clip is needed");
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps < 1000.0) {
            return fail("fps: must be in (0, 1000)");
        }
        if self.frames_per_clip[0] < 8 || self.frames_per_clip[0] > self.frames_per_clip[1] {
            return fail("frames_per_clip: [min, max] with 8 <= min <= max");
        }
        if self.padding_frames[0] > self.padding_frames[1] {
            return fail("padding_frames: [min, max] with min <= max");
        }
        if self.image_size[0] < 16
            || self.image_size[1] < 16
            || self.image_size[0] > 8192
            || self.image_size[1] > 8192
        {
            return fail("image_size: each side in 16..=8192");
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return fail("jpeg_quality: 1..=100");
        }
        let [lo, hi] = self.scale_range;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            return fail("scale_range: [min, max] with 0 < min <= max");
        }
        if !(0.0..=0.5).contains(&self.unregistered_fraction) {
            return fail("unregistered_fraction: 0..=0.5");
        }
        let rates = [
            d.dropout_rate,
            d.burst_rate,
            d.low_confidence_rate,
            d.outlier_rate,
        ];
        if !rates.iter().all(|&r| rate(r)) {
            return fail("detector: rates must be in [0, 1]");
        }
        let sigmas = [
            d.position_sigma_m,
            d.depth_sigma_m,
            d.rotation_sigma_deg,
            d.joint_sigma_m,
        ];
        if !sigmas.iter().all(|s| s.is_finite() && *s >= 0.0) {
            return fail("detector: noise levels must be finite and >= 0");
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid synth configuration: {0}")]
    InvalidConfig(String),
    #[error("{}: already exists (set overwrite to replace it)", .0.display())]
    OutputExists(PathBuf),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot encode the frame: {source}", path.display())]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("clip {clip}: the kitchen has no part for {skill}")]
    NoPart { clip: usize, skill: SynthSkill },
}

/// Progress, reported after every frame (from worker threads).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SynthProgress {
    pub frames_done: usize,
    pub frames_total: usize,
}

/// What was generated.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthSummary {
    pub root: PathBuf,
    pub videos: usize,
    pub clips: usize,
    pub frames: usize,
    /// Frames with a hand file (the others had no detection).
    pub hand_files: usize,
    pub registered_frames: usize,
    pub sparse_points: usize,
    /// Clips per skill name.
    pub clips_per_skill: BTreeMap<String, usize>,
}

/// Generates the raw EPIC root `out_dir` (which must not exist unless `config.overwrite`).
/// `progress` is called after each rendered frame, from rayon's threads.
pub fn generate(
    out_dir: &Path,
    config: &SynthConfig,
    progress: &(dyn Fn(SynthProgress) + Sync),
) -> Result<SynthSummary, SynthError> {
    config.validate()?;
    if out_dir.exists() && !config.overwrite {
        return Err(SynthError::OutputExists(out_dir.to_path_buf()));
    }
    let parent = match out_dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|source| SynthError::Io {
        path: parent.clone(),
        source,
    })?;
    let staging = tempfile::Builder::new()
        .prefix(".zm-synth-")
        .tempdir_in(&parent)
        .map_err(|source| SynthError::Io {
            path: parent.clone(),
            source,
        })?;
    let summary = write_root(staging.path(), config, progress)?;
    replace_dir(staging.keep(), out_dir, config.overwrite)?;
    Ok(SynthSummary {
        root: out_dir.to_path_buf(),
        ..summary
    })
}

/// Writes the whole layout into `root` (an existing, empty folder).
fn write_root(
    root: &Path,
    config: &SynthConfig,
    progress: &(dyn Fn(SynthProgress) + Sync),
) -> Result<SynthSummary, SynthError> {
    let plans: Vec<ClipPlan> = (0..config.clips)
        .into_par_iter()
        .map(|i| plan_clip(config, i))
        .collect::<Result<_, _>>()?;
    writer::create_dirs(root, &plans)?;
    let jobs: Vec<(usize, usize)> = plans
        .iter()
        .enumerate()
        .flat_map(|(c, p)| (0..p.frames.len()).map(move |k| (c, k)))
        .collect();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let outputs: Vec<(Vec<SparsePoint>, bool)> = jobs
        .par_iter()
        .map(|&(c, k)| {
            let plan = &plans[c];
            let per_frame = config.points_per_video.div_ceil(plan.frames.len().max(1));
            let encode_error = |source| SynthError::Encode {
                path: crate::epic::frame_path(
                    root,
                    &plan.participant_id,
                    &plan.video_id,
                    k as u64 + 1,
                ),
                source,
            };
            let rendered = frame_render::render_frame(plan, k, per_frame, config.jpeg_quality)
                .map_err(encode_error)?;
            let Some(rendered) = rendered else {
                return Ok((Vec::new(), false));
            };
            let has_hand = writer::write_frame(root, plan, k, &rendered.jpeg)?;
            progress(SynthProgress {
                frames_done: done.fetch_add(1, Ordering::Relaxed) + 1,
                frames_total: total,
            });
            let points = rendered
                .points
                .iter()
                .map(|(p, rgb)| SparsePoint {
                    xyz: [p.x, p.y, p.z],
                    rgb: *rgb,
                })
                .collect();
            Ok((points, has_hand))
        })
        .collect::<Result<_, SynthError>>()?;

    let mut sparse_points = 0;
    let mut cursor = 0;
    for plan in &plans {
        let frames = &outputs[cursor..cursor + plan.frames.len()];
        cursor += plan.frames.len();
        let mut points: Vec<SparsePoint> =
            frames.iter().flat_map(|(p, _)| p.iter().copied()).collect();
        points.truncate(config.points_per_video);
        sparse_points += points.len();
        writer::write_fields(root, plan, &points)?;
    }
    writer::write_annotations(root, &plans, config.fps)?;
    writer::write_truth(root, config.seed, config.fps, &plans)?;
    let mut clips_per_skill = BTreeMap::new();
    for plan in &plans {
        *clips_per_skill
            .entry(plan.skill.name().to_owned())
            .or_insert(0) += 1;
    }
    Ok(SynthSummary {
        root: root.to_path_buf(),
        videos: plans.len(),
        clips: plans.len(),
        frames: total,
        hand_files: outputs.iter().filter(|(_, h)| *h).count(),
        registered_frames: plans
            .iter()
            .flat_map(|p| &p.frames)
            .filter(|f| f.registered)
            .count(),
        sparse_points,
        clips_per_skill,
    })
}

/// Moves the finished `staging` folder to `target`, replacing an existing `target` only when
/// `overwrite`: the old folder is first renamed aside (and put back if the swap fails), so
/// `target` is never half-written.
fn replace_dir(staging: PathBuf, target: &Path, overwrite: bool) -> Result<(), SynthError> {
    let failed = |path: &Path, source: std::io::Error| {
        let _ = std::fs::remove_dir_all(&staging);
        SynthError::Io {
            path: path.to_path_buf(),
            source,
        }
    };
    if target.exists() && !overwrite {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(SynthError::OutputExists(target.to_path_buf()));
    }
    zm_core::atomic::replace_dir(&staging, target).map_err(|e| failed(target, e))
}

#[cfg(test)]
mod object_tests;
#[cfg(test)]
mod tests;
