//! End to end on synthetic human video: `synth` writes raw EPIC-style inputs, `curate` reads them
//! back, and the dataset must recover the generator's hidden truth: the per-video SfM scale and
//! the true camera-frame chunks.

use std::collections::BTreeMap;
use std::path::Path;

use indicatif::ProgressBar;
use zm_core::action::ActionRepr;
use zm_core::pose::Pose;
use zm_datasets::curate::{CurateOptions, curate};
use zm_datasets::format::DatasetReader;
use zm_datasets::synth::truth::{SynthTruth, read_truth};
use zm_datasets::synth::{DetectorNoise, SynthConfig, SynthSkill, generate};
use zm_datasets::taxonomy::{Skill, Taxonomy};

fn synth(
    dir: &Path,
    skills: Vec<SynthSkill>,
    clips: usize,
    seed: u64,
    detector: DetectorNoise,
) -> SynthTruth {
    let config = SynthConfig {
        skills,
        clips,
        seed,
        detector,
        frames_per_clip: [45, 60],
        ..SynthConfig::default()
    };
    generate(dir, &config, &|_| {}).expect("synth");
    read_truth(&dir.join("synth_truth.json")).expect("truth")
}

/// Detector without per-frame Gaussian error, but with its dropouts, low-confidence frames and
/// outliers, so filtering and gap bridging still run.
fn exact_detector() -> DetectorNoise {
    DetectorNoise {
        position_sigma_m: 0.0,
        depth_sigma_m: 0.0,
        rotation_sigma_deg: 0.0,
        joint_sigma_m: 0.0,
        ..DetectorNoise::default()
    }
}

struct Errors {
    scale: Vec<f64>,
    position_m: Vec<f64>,
    rotation_rad: Vec<f64>,
}

/// Compares every non-padded chunk step of a dataset with the truth's camera-frame chunk.
fn compare(dataset: &Path, truth: &SynthTruth) -> Errors {
    let reader = DatasetReader::open(dataset).expect("open dataset");
    let m = reader.manifest().clone();
    let mut errors = Errors {
        scale: Vec::new(),
        position_m: Vec::new(),
        rotation_rad: Vec::new(),
    };
    for clip in &m.clips {
        let video = &truth.videos[&clip.video_id];
        errors.scale.push((clip.scale / video.scale - 1.0).abs());
    }
    let clips: BTreeMap<u32, _> = m
        .clips
        .iter()
        .map(|c| {
            let video = &truth.videos[&c.video_id];
            let t = video
                .clips
                .iter()
                .find(|t| t.narration_id == c.narration_id)
                .expect("clip truth");
            (c.clip_index, t)
        })
        .collect();
    for row in reader.iter() {
        let row = row.expect("row");
        let t = clips[&row.clip];
        let frame = row.frame;
        let t_cw: Pose = t.t_cw(frame).expect("truth camera");
        let state: [f64; 6] = row.state.map(f64::from);
        let current = m.action_repr.pose_from_state(&state);
        for k in 0..m.chunk {
            if row.action_is_pad[k] {
                continue;
            }
            let Some(w) = t.wrist_pose(frame + (k as u64 + 1) * m.stride as u64) else {
                continue;
            };
            let expected = t_cw * w;
            let a: [f64; 6] = std::array::from_fn(|i| f64::from(row.action[k * 6 + i]));
            let got = m.action_repr.decode(&current, &a);
            errors
                .position_m
                .push((got.translation.vector - expected.translation.vector).norm());
            errors
                .rotation_rad
                .push(got.rotation.angle_to(&expected.rotation));
        }
    }
    errors
}

fn percentile(values: &[f64], p: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn curate_one(raw: &Path, out: &Path, skill: Skill, options: &CurateOptions) {
    curate(
        raw,
        out,
        Some(skill),
        &Taxonomy::default_mapping(),
        options,
        &ProgressBar::hidden(),
    )
    .expect("curate");
}

#[test]
fn curation_recovers_scale_and_camera_frame_chunks() {
    recovers_truth(&[SynthSkill::SlideOpening, SynthSkill::HingeOpening], 7);
}

/// Curation is skill-agnostic: clips of the object skills should come back as accurately. Not
/// yet: the scale from the first moments of a grasp on a free object is up to 15 % off in some
/// clips (cutting and placing), and the chunks with it.
#[test]
#[ignore = "the metric scale of object-skill clips is up to 15 % off (cutting, placing); run with --ignored"]
fn curation_recovers_the_object_skills_too() {
    recovers_truth(
        &[
            SynthSkill::Pouring,
            SynthSkill::Picking,
            SynthSkill::Placing,
            SynthSkill::Cutting,
            SynthSkill::Stirring,
        ],
        8,
    );
}

fn recovers_truth(skills: &[SynthSkill], seed: u64) {
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let truth = synth(
        &raw,
        skills.to_vec(),
        3 * skills.len(),
        seed,
        exact_detector(),
    );
    for skill in skills.iter().map(|&s| Skill::from(s)) {
        let out = tmp.path().join(skill.name());
        curate_one(&raw, &out, skill, &CurateOptions::default());
        let e = compare(&out, &truth);
        let worst_scale = e.scale.iter().copied().fold(0.0, f64::max);
        let p95_m = percentile(&e.position_m, 0.95);
        let p95_deg = percentile(&e.rotation_rad, 0.95).to_degrees();
        println!(
            "{skill}: scale error max {:.2} %, chunk error p95 {:.2} mm / {:.3}°, max {:.2} mm / {:.3}° over {} steps",
            100.0 * worst_scale,
            1e3 * p95_m,
            p95_deg,
            1e3 * percentile(&e.position_m, 1.0),
            percentile(&e.rotation_rad, 1.0).to_degrees(),
            e.position_m.len()
        );
        // The scale is the hardest quantity: a door's edge can hide the touched surface behind
        // background points. Typical videos must be within 5 %, none far off.
        let median_scale = percentile(&e.scale, 0.5);
        assert!(
            !e.scale.is_empty() && median_scale <= 0.05,
            "{skill}: median scale error {:.1} %",
            100.0 * median_scale
        );
        assert!(
            worst_scale <= 0.15,
            "{skill}: scale off by {:.1} %",
            100.0 * worst_scale
        );
        assert!(
            p95_m <= 0.01,
            "{skill}: p95 position error {:.1} mm",
            1e3 * p95_m
        );
        assert!(p95_deg <= 1.0, "{skill}: p95 rotation error {p95_deg:.2}°");
    }
}

#[test]
fn without_sfm_the_chunks_carry_camera_motion() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let truth = synth(
        &raw,
        vec![SynthSkill::SlideOpening],
        3,
        11,
        exact_detector(),
    );
    let with = tmp.path().join("sfm");
    let without = tmp.path().join("nosfm");
    curate_one(&raw, &with, Skill::SlideOpening, &CurateOptions::default());
    curate_one(
        &raw,
        &without,
        Skill::SlideOpening,
        &CurateOptions {
            sfm: false,
            ..CurateOptions::default()
        },
    );
    let e_with = compare(&with, &truth);
    let e_without = compare(&without, &truth);
    let median = |v: &[f64]| percentile(v, 0.5);
    println!(
        "median chunk error: SfM {:.2} mm, w/o SfM {:.2} mm",
        1e3 * median(&e_with.position_m),
        1e3 * median(&e_without.position_m)
    );
    assert!(median(&e_without.position_m) > 2.0 * median(&e_with.position_m));
    assert!(!DatasetReader::open(&without).unwrap().manifest().sfm);
}

#[test]
fn noisy_detections_still_give_the_scale() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let truth = synth(
        &raw,
        vec![SynthSkill::SlideOpening],
        4,
        3,
        DetectorNoise::default(),
    );
    let out = tmp.path().join("ds");
    curate_one(
        &raw,
        &out,
        Skill::SlideOpening,
        &CurateOptions {
            action_repr: ActionRepr::RelTRelO,
            ..Default::default()
        },
    );
    let e = compare(&out, &truth);
    println!(
        "noisy: scale errors {:?} %, median chunk error {:.1} mm / {:.2}°",
        e.scale
            .iter()
            .map(|s| (1000.0 * s).round() / 10.0)
            .collect::<Vec<_>>(),
        1e3 * percentile(&e.position_m, 0.5),
        percentile(&e.rotation_rad, 0.5).to_degrees()
    );
    assert!(percentile(&e.scale, 0.5) <= 0.05 && e.scale.iter().all(|&s| s <= 0.15));
}
