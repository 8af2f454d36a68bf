//! Writing planned and rendered clips as a raw EPIC root (see `notes/raw_layout.md`): the
//! annotation and class CSVs, one EPIC-Fields file per video, frame JPEGs, per-frame hand files
//! and `synth_truth.json`, all through the real format writers of [`crate::epic`] and
//! [`crate::hands`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::SynthError;
use super::clip::{ClipPlan, FramePlan};
use super::skill::{noun_classes, verb_classes};
use super::truth::{ClipTruth, SynthTruth, VideoTruth, pose_vector};
use crate::epic::{
    self, EpicFields, Narration, SparsePoint, frame_file_name, frame_to_timestamp, video_frames_dir,
};
use crate::hands::{CONTACT_ABSENT, FrameHands, write_hands_json};
use zm_core::pose::Pose;

pub const ANNOTATIONS_DIR: &str = "annotations";
pub const TRAIN_CSV: &str = "EPIC_100_train.csv";
pub const VERB_CLASSES_CSV: &str = "EPIC_100_verb_classes.csv";
pub const NOUN_CLASSES_CSV: &str = "EPIC_100_noun_classes.csv";
pub const FIELDS_DIR: &str = "fields";
pub const HANDS_DIR: &str = "hands";
pub const TRUTH_FILE: &str = "synth_truth.json";

/// `ROOT/fields/<video>.json`.
pub fn fields_path(root: &Path, video_id: &str) -> PathBuf {
    root.join(FIELDS_DIR).join(format!("{video_id}.json"))
}

/// `ROOT/hands/<video>/frame_0000000001.json`.
pub fn hands_path(root: &Path, video_id: &str, frame: u64) -> PathBuf {
    root.join(HANDS_DIR)
        .join(video_id)
        .join(frame_file_name(frame, "json"))
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Creates the per-video folders (frames and hands) and the shared ones.
pub fn create_dirs(root: &Path, plans: &[ClipPlan]) -> Result<(), SynthError> {
    let mut dirs = vec![root.join(ANNOTATIONS_DIR), root.join(FIELDS_DIR)];
    for plan in plans {
        dirs.push(video_frames_dir(root, &plan.participant_id, &plan.video_id));
        dirs.push(root.join(HANDS_DIR).join(&plan.video_id));
    }
    for dir in dirs {
        std::fs::create_dir_all(&dir).map_err(io_error(&dir))?;
    }
    Ok(())
}

/// The annotation row of a clip.
pub fn narration(plan: &ClipPlan, fps: f64) -> Narration {
    Narration {
        narration_id: plan.narration_id.clone(),
        participant_id: plan.participant_id.clone(),
        video_id: plan.video_id.clone(),
        narration_timestamp: frame_to_timestamp(plan.narration_frame, fps),
        start_timestamp: frame_to_timestamp(plan.start_frame, fps),
        stop_timestamp: frame_to_timestamp(plan.stop_frame, fps),
        start_frame: plan.start_frame,
        stop_frame: plan.stop_frame,
        narration: plan.words.narration.clone(),
        verb: plan.words.verb.to_owned(),
        verb_class: plan.words.verb_class,
        noun: plan.words.noun.to_owned(),
        noun_class: plan.words.noun_class,
        all_nouns: vec![plan.words.noun.to_owned()],
        all_noun_classes: vec![plan.words.noun_class],
    }
}

/// `annotations/`: the train CSV (one row per clip, in clip order) and both class tables.
pub fn write_annotations(root: &Path, plans: &[ClipPlan], fps: f64) -> Result<(), SynthError> {
    let dir = root.join(ANNOTATIONS_DIR);
    let rows: Vec<Narration> = plans.iter().map(|p| narration(p, fps)).collect();
    let train = dir.join(TRAIN_CSV);
    epic::write_annotations(&train, &rows).map_err(io_error(&train))?;
    let verbs = dir.join(VERB_CLASSES_CSV);
    epic::write_classes(&verbs, &verb_classes()).map_err(io_error(&verbs))?;
    let nouns = dir.join(NOUN_CLASSES_CSV);
    epic::write_classes(&nouns, &noun_classes()).map_err(io_error(&nouns))?;
    Ok(())
}

/// The hands file content of a frame; `None` when the detector found no hand (no file).
pub fn frame_hands(frame: &FramePlan) -> Option<FrameHands> {
    frame.detection.as_ref().map(|hand| FrameHands {
        left: None,
        right: Some(hand.clone()),
        contact_left: Some(CONTACT_ABSENT),
        contact_right: Some(frame.contact),
    })
}

/// Writes frame index `k`'s JPEG and, when detected, its hand file.
pub fn write_frame(
    root: &Path,
    plan: &ClipPlan,
    k: usize,
    jpeg: &[u8],
) -> Result<bool, SynthError> {
    let Some(frame) = plan.frames.get(k) else {
        return Ok(false);
    };
    let image = epic::frame_path(root, &plan.participant_id, &plan.video_id, frame.frame);
    std::fs::write(&image, jpeg).map_err(io_error(&image))?;
    match frame_hands(frame) {
        Some(hands) => {
            let path = hands_path(root, &plan.video_id, frame.frame);
            write_hands_json(&path, &hands).map_err(io_error(&path))?;
            Ok(true)
        }
        None => Ok(false),
    }
}

/// The video's EPIC-Fields reconstruction: registered frames' `T_cw` and the sparse points, both
/// in SfM units (metric × `plan.scale`).
pub fn epic_fields(plan: &ClipPlan, points: &[SparsePoint]) -> EpicFields {
    let images = plan
        .frames
        .iter()
        .filter(|f| f.registered)
        .map(|f| (f.frame, scaled(&f.t_cw, plan.scale)))
        .collect();
    EpicFields {
        camera_id: 1,
        camera: plan.camera,
        images,
        points: points
            .iter()
            .map(|p| SparsePoint {
                xyz: p.xyz.map(|v| v * plan.scale),
                rgb: p.rgb,
            })
            .collect(),
    }
}

/// A metric `T_cw` in a world scaled by `scale`: `X_c' = R·(s·X_w) + s·t` keeps `X_c' = s·X_c`.
fn scaled(t_cw: &Pose, scale: f64) -> Pose {
    let mut out = *t_cw;
    out.translation.vector *= scale;
    out
}

pub fn write_fields(
    root: &Path,
    plan: &ClipPlan,
    metric_points: &[SparsePoint],
) -> Result<(), SynthError> {
    let path = fields_path(root, &plan.video_id);
    epic::write_epic_fields(&path, &epic_fields(plan, metric_points)).map_err(io_error(&path))
}

/// The truth file's content for all clips.
pub fn truth(seed: u64, fps: f64, plans: &[ClipPlan]) -> SynthTruth {
    let mut videos = BTreeMap::new();
    for plan in plans {
        let clip_frames = || {
            plan.frames
                .iter()
                .filter(|f| (plan.start_frame..=plan.stop_frame).contains(&f.frame))
        };
        let clip = ClipTruth {
            narration_id: plan.narration_id.clone(),
            skill: plan.skill,
            start_frame: plan.start_frame,
            stop_frame: plan.stop_frame,
            wrist_world_metric: clip_frames()
                .map(|f| (f.frame, pose_vector(&f.t_world_wrist)))
                .collect(),
            t_cw_metric: clip_frames()
                .map(|f| (f.frame, pose_vector(&f.t_cw)))
                .collect(),
        };
        videos
            .entry(plan.video_id.clone())
            .or_insert_with(|| VideoTruth {
                scale: plan.scale,
                clips: Vec::new(),
            })
            .clips
            .push(clip);
    }
    SynthTruth { seed, fps, videos }
}

pub fn write_truth(root: &Path, seed: u64, fps: f64, plans: &[ClipPlan]) -> Result<(), SynthError> {
    let path = root.join(TRUTH_FILE);
    super::truth::write_truth(&path, &truth(seed, fps, plans)).map_err(io_error(&path))
}
