//! Curation: raw EPIC-style inputs in, one training dataset per skill out.
//!
//! For each narration of a skill: read the hand reconstruction of every frame, choose the wrist
//! as the official code does, place it in the video's world frame through the EPIC-Fields
//! camera (made metric by the scale estimate, see [`scale`]), drop implausible frames, and for
//! every kept frame re-express the next `chunk` wrist poses in that frame's camera (the paper's
//! SfM step) and encode them with the chosen action representation. Videos are curated in
//! parallel; clips stream into the dataset writer, so memory does not grow with the dataset.

mod clip;
mod options;
mod report;
pub mod scale;
mod trajectory;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::ProgressBar;
use rayon::prelude::*;

pub use options::CurateOptions;
pub use report::{ClipReport, CurationReport, DropReason};
pub use scale::ScaleEstimate;
pub use trajectory::{Observation, Trajectory};

use crate::epic::{
    ClassEntry, EpicFields, Narration, read_annotations, read_classes, read_epic_fields,
};
use crate::error::ReadError;
use crate::format::{DatasetError, DatasetSpec, DatasetWriter, Manifest, REPORT_FILE};
use crate::taxonomy::{Skill, Taxonomy};
use clip::{ClipOutput, VideoContext, build_clip, read_wrists};

/// EPIC-KITCHENS' usual frame rate, used when the annotations do not reveal one.
const FALLBACK_FPS: f64 = 60.0;

#[derive(Debug, thiserror::Error)]
pub enum CurateError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{}: no narration matches skill {skill} (check --skill and --taxonomy)", root.display())]
    NoClips { root: PathBuf, skill: String },
    #[error("{}: no narration matches any skill of the taxonomy", root.display())]
    NothingToCurate { root: PathBuf },
    #[error("{skill}: every clip was rejected, see the reasons above:\n{report}")]
    AllRejected { skill: Skill, report: String },
}

/// The annotation files of an EPIC root that are read, in order.
pub const ANNOTATION_FILES: [&str; 2] = ["EPIC_100_train.csv", "EPIC_100_validation.csv"];

/// One curated dataset.
#[derive(Debug, Clone)]
pub struct Curated {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub report: CurationReport,
}

/// The narrations of an EPIC root, by skill.
pub fn select_clips(
    root: &Path,
    taxonomy: &Taxonomy,
) -> Result<BTreeMap<Skill, Vec<Narration>>, ReadError> {
    let annotations = root.join("annotations");
    let mut narrations = Vec::new();
    for (i, name) in ANNOTATION_FILES.iter().enumerate() {
        let path = annotations.join(name);
        if i == 0 || path.exists() {
            narrations.extend(read_annotations(&path)?);
        }
    }
    let classes = |name: &str| -> Result<BTreeMap<u32, ClassEntry>, ReadError> {
        let path = annotations.join(name);
        if !path.exists() {
            return Ok(BTreeMap::new());
        }
        Ok(read_classes(&path)?
            .into_iter()
            .map(|c| (c.id, c))
            .collect())
    };
    let verbs = classes("EPIC_100_verb_classes.csv")?;
    let nouns = classes("EPIC_100_noun_classes.csv")?;
    let mut by_skill: BTreeMap<Skill, Vec<Narration>> = BTreeMap::new();
    for n in narrations {
        if let Some(skill) = classify_row(taxonomy, &n, &verbs, &nouns) {
            by_skill.entry(skill).or_default().push(n);
        }
    }
    Ok(by_skill)
}

/// The skill of one annotation row: its verb word and verb class key; its main noun (the `noun`
/// word and class key) before the other nouns of `all_nouns` and their class keys.
pub fn classify_row(
    taxonomy: &Taxonomy,
    n: &Narration,
    verbs: &BTreeMap<u32, ClassEntry>,
    nouns: &BTreeMap<u32, ClassEntry>,
) -> Option<Skill> {
    let mut verb_keys = vec![n.verb.as_str()];
    verb_keys.extend(verbs.get(&n.verb_class).map(|c| c.key.as_str()));
    let mut main = vec![n.noun.as_str()];
    main.extend(nouns.get(&n.noun_class).map(|c| c.key.as_str()));
    let mut others: Vec<&str> = n
        .all_nouns
        .iter()
        .map(String::as_str)
        .filter(|w| *w != n.noun)
        .collect();
    others.extend(
        n.all_noun_classes
            .iter()
            .filter(|&&c| c != n.noun_class)
            .filter_map(|c| nouns.get(c))
            .map(|c| c.key.as_str()),
    );
    taxonomy.classify(&verb_keys, &main, &others)
}

/// Curates `skill` (or, with `None`, every skill found, each into `out/<skill>`).
pub fn curate(
    root: &Path,
    out: &Path,
    skill: Option<Skill>,
    taxonomy: &Taxonomy,
    options: &CurateOptions,
    progress: &ProgressBar,
) -> Result<Vec<Curated>, CurateError> {
    let mut selected = select_clips(root, taxonomy)?;
    let jobs: Vec<(Skill, Vec<Narration>, PathBuf)> = match skill {
        Some(s) => {
            let clips = selected.remove(&s).unwrap_or_default();
            if clips.is_empty() {
                return Err(CurateError::NoClips {
                    root: root.to_path_buf(),
                    skill: s.to_string(),
                });
            }
            vec![(s, clips, out.to_path_buf())]
        }
        None if selected.is_empty() => {
            return Err(CurateError::NothingToCurate {
                root: root.to_path_buf(),
            });
        }
        None => selected
            .into_iter()
            .map(|(s, c)| (s, c, out.join(s.name())))
            .collect(),
    };
    progress.set_length(jobs.iter().map(|(_, c, _)| c.len() as u64).sum());
    jobs.into_iter()
        .map(|(skill, clips, dir)| curate_skill(root, &dir, skill, clips, options, progress))
        .collect()
}

fn curate_skill(
    root: &Path,
    dir: &Path,
    skill: Skill,
    clips: Vec<Narration>,
    options: &CurateOptions,
    progress: &ProgressBar,
) -> Result<Curated, CurateError> {
    let started = Instant::now();
    let fps = estimate_fps(&clips);
    let global_fps = median_fps(&fps);
    let stride = options
        .stride
        .unwrap_or_else(|| (global_fps * options.step_seconds).round().max(1.0) as usize);
    let spec = DatasetSpec {
        skill,
        action_repr: options.action_repr,
        chunk: options.chunk,
        stride,
        sfm: options.sfm,
        image_size: options.image_size,
        provenance: serde_json::json!({
            "tool": concat!("zm-data ", env!("CARGO_PKG_VERSION")),
            "epic_root": root.display().to_string(),
            "options": options,
        }),
    };
    let mut writer = DatasetWriter::create(dir, spec, options.overwrite)?;
    let mut report = CurationReport {
        skill: skill.to_string(),
        clips_found: clips.len(),
        stride,
        fps,
        ..Default::default()
    };
    let mut by_video: BTreeMap<String, Vec<Narration>> = BTreeMap::new();
    for c in clips {
        by_video.entry(c.video_id.clone()).or_default().push(c);
    }
    let videos: Vec<(String, Vec<Narration>)> = by_video.into_iter().collect();
    // A bounded batch of videos at a time keeps memory flat however many there are.
    let batch = 2 * rayon::current_num_threads().max(1);
    let staging = writer.root().to_path_buf();
    for group in videos.chunks(batch) {
        let results: Vec<Result<VideoOutput, CurateError>> = group
            .par_iter()
            .map(|(video, narrations)| {
                let fps = report.fps.get(video).copied().unwrap_or(global_fps);
                curate_video(
                    root,
                    video,
                    narrations,
                    fps,
                    stride as u64,
                    options,
                    &staging,
                    progress,
                )
            })
            .collect();
        for result in results {
            let out = result?;
            if let Some(s) = out.scale {
                report.scale_estimates.insert(out.video.clone(), s);
            }
            for clip in out.clips {
                let kept = clip.report.skipped.is_none();
                report.add_clip(clip.report);
                if kept {
                    writer.add_clip(clip.info, clip.rows)?;
                }
            }
        }
    }
    report.seconds = started.elapsed().as_secs_f64();
    if report.samples == 0 {
        return Err(CurateError::AllRejected {
            skill,
            report: report.human(),
        });
    }
    let report_path = writer.root().join(REPORT_FILE);
    let json = serde_json::to_vec_pretty(&report).map_err(|e| DatasetError::Field {
        path: report_path.clone(),
        field: "report".into(),
        message: e.to_string(),
    })?;
    std::fs::write(&report_path, json).map_err(|e| DatasetError::io(&report_path, e))?;
    let manifest = writer.finish()?;
    Ok(Curated {
        dir: dir.to_path_buf(),
        manifest,
        report,
    })
}

struct VideoOutput {
    video: String,
    scale: Option<ScaleEstimate>,
    clips: Vec<ClipOutput>,
}

#[allow(clippy::too_many_arguments)]
fn curate_video(
    root: &Path,
    video: &str,
    narrations: &[Narration],
    fps: f64,
    stride: u64,
    options: &CurateOptions,
    staging: &Path,
    progress: &ProgressBar,
) -> Result<VideoOutput, CurateError> {
    let fields_path = root.join("fields").join(format!("{video}.json"));
    let fields: Option<EpicFields> = if options.sfm && fields_path.exists() {
        Some(read_epic_fields(&fields_path)?)
    } else {
        None
    };
    let mut wrists = Vec::with_capacity(narrations.len());
    for n in narrations {
        let mut dropped = BTreeMap::new();
        let detections = read_wrists(root, n, options, &mut dropped);
        wrists.push((detections, dropped));
    }
    let scale = fields.as_ref().and_then(|f| {
        let onset = options.scale_onset_frames(fps);
        let ratios: Vec<f64> = wrists
            .iter()
            .flat_map(|(d, _)| d.iter().filter(|(_, d)| d.touching).take(onset))
            .flat_map(|(frame, d)| {
                scale::window_ratios(f, *frame, &d.deepest_joint, options.scale_window_px)
            })
            .collect();
        scale::nearest_cluster_ratio(&ratios, options.scale_bandwidth)
    });
    let context = VideoContext {
        root,
        fields: fields.as_ref(),
        scale: scale.as_ref(),
        stride,
    };
    let mut clips = Vec::with_capacity(narrations.len());
    for (n, (detections, dropped)) in narrations.iter().zip(wrists) {
        clips.push(build_clip(
            &context, n, detections, dropped, options, staging,
        )?);
        progress.inc(1);
    }
    Ok(VideoOutput {
        video: video.to_string(),
        scale,
        clips,
    })
}

/// Frames per second of each video, from its annotations: frame span over time span.
fn estimate_fps(clips: &[Narration]) -> BTreeMap<String, f64> {
    let mut by_video: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for c in clips {
        let dt = c.stop_timestamp - c.start_timestamp;
        if dt > 0.2 && c.stop_frame > c.start_frame {
            by_video
                .entry(c.video_id.clone())
                .or_default()
                .push((c.stop_frame - c.start_frame) as f64 / dt);
        }
    }
    by_video
        .into_iter()
        .filter_map(|(v, mut r)| scale::median(&mut r).map(|m| (v, m)))
        .collect()
}

fn median_fps(fps: &BTreeMap<String, f64>) -> f64 {
    let mut all: Vec<f64> = fps.values().copied().collect();
    scale::median(&mut all).unwrap_or(FALLBACK_FPS)
}
