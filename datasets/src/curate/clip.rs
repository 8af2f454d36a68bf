//! One clip from raw inputs to samples: read its wrists, place them in the world, filter, and
//! write each kept frame's chunk and image.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3};

use super::options::CurateOptions;
use super::report::{ClipReport, DropReason};
use super::scale::ScaleEstimate;
use super::trajectory::{Observation, Trajectory};
use crate::epic::{EpicFields, Narration, frame_file_name, frame_path};
use crate::format::{ClipInfo, DatasetError, DatasetWriter, SampleRow};
use crate::hands::wrist::{NoWrist, WristPose, wrist_pose};
use crate::hands::{CONTACT_FURNITURE, CONTACT_PORTABLE, read_hands};
use zm_core::pose::Pose;

/// How many neighbours on each side the jump filter compares a frame with.
const JUMP_RADIUS: usize = 3;

/// A frame's wrist as the detector gave it, before the world placement.
pub(crate) struct Detection {
    pub wrist: WristPose,
    pub touching: bool,
    /// The hand joint furthest from the camera, metres: when the hand grips a handle its
    /// fingertips wrap behind it, so this joint sits closest to the touched surface.
    pub deepest_joint: Point3<f64>,
}

/// The wrists of a clip's frames, with the frames that gave none counted by reason.
pub(crate) fn read_wrists(
    root: &Path,
    narration: &Narration,
    options: &CurateOptions,
    dropped: &mut BTreeMap<DropReason, u64>,
) -> BTreeMap<u64, Detection> {
    let dir = root.join("hands").join(&narration.video_id);
    let mut out = BTreeMap::new();
    for frame in narration.start_frame..=narration.stop_frame {
        let json = dir.join(frame_file_name(frame, "json"));
        let path = if json.exists() {
            json
        } else {
            dir.join(frame_file_name(frame, "npz"))
        };
        if !path.exists() {
            *dropped.entry(DropReason::NoHandFile).or_default() += 1;
            continue;
        }
        let reason = match read_hands(&path) {
            Err(_) => Some(DropReason::BadHandFile),
            Ok(hands) => match wrist_pose(&hands, options.wrist_convention) {
                Err(NoWrist::NoHand) => Some(DropReason::NoHand),
                Err(NoWrist::TooFar { .. }) => Some(DropReason::TooFar),
                Err(NoWrist::NonFinite) => Some(DropReason::NonFinite),
                Ok(w) if w.confidence < options.min_confidence => Some(DropReason::LowConfidence),
                Ok(wrist) => {
                    let touching =
                        matches!(wrist.contact, Some(CONTACT_PORTABLE | CONTACT_FURNITURE));
                    let deepest_joint = hands
                        .hand(wrist.side)
                        .and_then(|h| {
                            h.joints
                                .iter()
                                .max_by(|a, b| a[2].total_cmp(&b[2]))
                                .copied()
                        })
                        .map(Point3::from)
                        .unwrap_or_else(|| Point3::from(wrist.pose.translation.vector));
                    out.insert(
                        frame,
                        Detection {
                            wrist,
                            touching,
                            deepest_joint,
                        },
                    );
                    None
                }
            },
        };
        if let Some(r) = reason {
            *dropped.entry(r).or_default() += 1;
        }
    }
    out
}

/// Everything a clip needs from its video.
pub(crate) struct VideoContext<'a> {
    pub root: &'a Path,
    pub fields: Option<&'a EpicFields>,
    pub scale: Option<&'a ScaleEstimate>,
    pub stride: u64,
}

pub(crate) struct ClipOutput {
    pub info: ClipInfo,
    pub rows: Vec<SampleRow>,
    pub report: ClipReport,
}

/// Builds a clip's samples and writes their images under `dataset_root`.
pub(crate) fn build_clip(
    video: &VideoContext<'_>,
    narration: &Narration,
    detections: BTreeMap<u64, Detection>,
    mut dropped: BTreeMap<DropReason, u64>,
    options: &CurateOptions,
    dataset_root: &Path,
) -> Result<ClipOutput, DatasetError> {
    let mut report = ClipReport {
        narration_id: narration.narration_id.clone(),
        video_id: narration.video_id.clone(),
        frames: narration.stop_frame.saturating_sub(narration.start_frame) + 1,
        samples: 0,
        dropped: BTreeMap::new(),
        skipped: None,
    };
    let skip = |mut report: ClipReport, why: String, dropped| {
        report.skipped = Some(why);
        report.dropped = dropped;
        Ok(ClipOutput {
            info: clip_info(narration, video, options),
            rows: Vec::new(),
            report,
        })
    };
    let (fields, scale) = match (options.sfm, video.fields, video.scale) {
        (false, _, _) => (None, 1.0),
        (true, Some(f), Some(s)) => (Some(f), s.scale),
        (true, None, _) => {
            return skip(
                report,
                "no EPIC-Fields cameras for the video".into(),
                dropped,
            );
        }
        (true, Some(_), None) => {
            return skip(
                report,
                "no frame supports a scale estimate for the video".into(),
                dropped,
            );
        }
    };
    let first_contact = detections.iter().find(|(_, d)| d.touching).map(|(f, _)| *f);
    let any_contact_info = detections.values().any(|d| d.wrist.contact.is_some());
    let mut trajectory = Trajectory::default();
    for (frame, det) in detections {
        if options.from_contact && any_contact_info && first_contact.is_none_or(|c| frame < c) {
            *dropped.entry(DropReason::BeforeContact).or_default() += 1;
            continue;
        }
        let t_cw = match fields {
            None => Pose::identity(),
            Some(f) => match f.t_cw(frame) {
                Some(t) => metric(t, scale),
                None => {
                    *dropped.entry(DropReason::Unregistered).or_default() += 1;
                    continue;
                }
            },
        };
        let in_camera = det.wrist.pose;
        trajectory.observations.insert(
            frame,
            Observation {
                frame,
                in_camera,
                in_world: t_cw.inverse() * in_camera,
                t_cw,
            },
        );
    }
    let jumps = trajectory.drop_jumps(JUMP_RADIUS, options.max_jump_m, options.max_jump_rad);
    if jumps > 0 {
        *dropped.entry(DropReason::ImplausibleJump).or_default() += jumps;
    }
    let clip_dir = format!("frames/{}", narration.narration_id);
    let mut rows = Vec::new();
    let frames: Vec<u64> = trajectory.observations.keys().copied().collect();
    for frame in frames {
        let future = trajectory.future_in_current_camera(
            frame,
            video.stride,
            options.chunk,
            options.max_gap_frames,
        );
        if future.is_empty() {
            *dropped.entry(DropReason::NoFuture).or_default() += 1;
            continue;
        }
        let source = frame_path(
            video.root,
            &narration.participant_id,
            &narration.video_id,
            frame,
        );
        let relative = format!("{clip_dir}/{}", frame_file_name(frame, "jpg"));
        if copy_frame(&source, dataset_root, &relative, options.image_size).is_err() {
            *dropped.entry(DropReason::BadFrameImage).or_default() += 1;
            continue;
        }
        let current = trajectory.observations[&frame].in_camera;
        let chunk = options.action_repr.chunk(&current, &future, options.chunk);
        rows.push(SampleRow {
            clip: 0,
            frame,
            state: options.action_repr.state(&current).map(|v| v as f32),
            action: chunk.actions.iter().flatten().map(|&v| v as f32).collect(),
            action_is_pad: chunk.is_pad,
            image: relative,
        });
    }
    let info = clip_info(narration, video, options);
    if rows.is_empty() {
        return skip(report, "no frame survived filtering".into(), dropped);
    }
    if write_goal(
        video.root,
        narration,
        dataset_root,
        &info.goal_image,
        options,
    )
    .is_err()
    {
        return skip(report, "no readable goal frame".into(), dropped);
    }
    report.samples = rows.len() as u64;
    report.dropped = dropped;
    Ok(ClipOutput { info, rows, report })
}

/// `T_cw` with its translation turned from SfM units into metres.
fn metric(t_cw: &Pose, scale: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::from(t_cw.translation.vector / scale),
        t_cw.rotation,
    )
}

fn clip_info(narration: &Narration, video: &VideoContext<'_>, options: &CurateOptions) -> ClipInfo {
    let camera = video.fields.map(|f| f.camera).unwrap_or_else(|| {
        zm_core::camera::Intrinsics::pinhole(456, 256, 250.0, 250.0, 228.0, 128.0)
    });
    ClipInfo {
        clip_index: 0,
        narration_id: narration.narration_id.clone(),
        video_id: narration.video_id.clone(),
        narration: narration.narration.clone(),
        goal_image: format!("goals/{}.jpg", narration.narration_id),
        samples: 0,
        scale: video.scale.map(|s| s.scale).unwrap_or(1.0),
        intrinsics: camera.resized(options.image_size.0, options.image_size.1),
    }
}

fn copy_frame(
    source: &Path,
    dataset_root: &Path,
    relative: &str,
    size: (u32, u32),
) -> Result<(), DatasetError> {
    let image = image::open(source)
        .map_err(|e| DatasetError::Image {
            path: source.to_path_buf(),
            message: e.to_string(),
        })?
        .to_rgb8();
    DatasetWriter::write_image(dataset_root, relative, &image, size)
}

/// The goal image is the clip's last frame (the paper's choice); if that frame is unreadable,
/// the last readable one before it.
fn write_goal(
    root: &Path,
    narration: &Narration,
    dataset_root: &Path,
    relative: &str,
    options: &CurateOptions,
) -> Result<(), DatasetError> {
    let mut last_err = None;
    for frame in (narration.start_frame..=narration.stop_frame)
        .rev()
        .take(30)
    {
        let source = frame_path(root, &narration.participant_id, &narration.video_id, frame);
        match copy_frame(&source, dataset_root, relative, options.image_size) {
            Ok(()) => return Ok(()),
            Err(e) => last_err = Some(e),
        }
    }
    Err(last_err.unwrap_or_else(|| DatasetError::Image {
        path: root.to_path_buf(),
        message: "empty clip".into(),
    }))
}
