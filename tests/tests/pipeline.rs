//! The whole pipeline across the crates, as a user runs it: synthetic human video (zm-datasets) →
//! curation → one short training run (zm-train) → the checkpoint loaded for inference (zm-infer)
//! → one simulated episode through the executor (zm-robot), logged to MCAP → the log read back.

use std::collections::BTreeMap;
use std::sync::Arc;

use image::RgbImage;
use indicatif::ProgressBar;
use zm_core::pose::Pose;
use zm_datasets::curate::{CurateOptions, curate};
use zm_datasets::synth::{SynthConfig, generate};
use zm_datasets::taxonomy::{Skill, Taxonomy};
use zm_infer::Policy;
use zm_robot::eval::{PolicyChoice, SimEpisode, run_sim_episode};
use zm_robot::log::{EpisodeLog, read_back};
use zm_robot::trained_policy::TrainedPolicy;
use zm_train::config::TrainConfig;
use zm_train::device::DeviceChoice;
use zm_train::{Arch, RunOptions, run};
use zm_world::skill::SynthSkill;

const IMAGE_SIZE: [u32; 2] = [96, 54];

#[test]
fn human_video_to_a_logged_robot_episode() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let data = dir.path().join("slide_opening");
    let out = dir.path().join("train");

    let synth = SynthConfig {
        skills: vec![SynthSkill::SlideOpening],
        clips: 4,
        seed: 3,
        image_size: IMAGE_SIZE,
        ..SynthConfig::default()
    };
    generate(&raw, &synth, &|_| {}).expect("the generator writes the raw EPIC layout");

    let curated = curate(
        &raw,
        &data,
        Some(Skill::SlideOpening),
        &Taxonomy::default_mapping(),
        &CurateOptions {
            image_size: (IMAGE_SIZE[0], IMAGE_SIZE[1]),
            ..CurateOptions::default()
        },
        &ProgressBar::hidden(),
    )
    .expect("curation files the clips under slide opening");
    println!("curated: {curated:?}");

    let config = TrainConfig {
        seed: 3,
        epochs: 1,
        max_steps: Some(2),
        image_size: Some(IMAGE_SIZE),
        ..TrainConfig::small(Arch::Act)
    };
    let options = RunOptions {
        data: Some(data.clone()),
        skill: Some(Skill::SlideOpening),
        out: out.clone(),
        device: DeviceChoice::Cpu,
        resume: false,
        overwrite: false,
        default_clips: 0,
        data_is_embedded: false,
        progress: false,
    };
    let summary = run(config, &options).expect("two training steps run");
    assert_eq!(summary.image_size, IMAGE_SIZE);
    let checkpoint = out.join("checkpoints").join("last");
    assert!(checkpoint.is_dir(), "{} is written", checkpoint.display());

    // Inference: the checkpoint alone gives a chunk of finite poses.
    let policy = Policy::load(&checkpoint).expect("zm-infer loads zm-train's checkpoint");
    let frame = RgbImage::from_pixel(IMAGE_SIZE[0], IMAGE_SIZE[1], image::Rgb([120, 110, 100]));
    let pose = Pose::translation(0.05, 0.1, 0.6);
    let chunk = policy.predict(&frame, &frame, &pose).unwrap();
    assert!(!chunk.poses.is_empty());
    assert!(chunk.poses.iter().all(|p| {
        p.translation.vector.iter().all(|v| v.is_finite())
            && p.rotation.coords.iter().all(|v| v.is_finite())
    }));

    // The robot: one simulated episode with the trained policy, logged, then read back.
    let trained = TrainedPolicy::load(&checkpoint).expect("zm-robot loads the checkpoint");
    let mut episode = SimEpisode::new(
        SynthSkill::SlideOpening,
        PolicyChoice::Trained(Arc::new(trained)),
    );
    episode.image_size = IMAGE_SIZE;
    episode.max_queries = 2;
    let log_path = dir.path().join("episode.mcap");
    let mut log = EpisodeLog::create(&log_path).unwrap();
    let (report, _, _) = run_sim_episode(&episode, 0, &mut log).expect("the episode runs");
    let mut meta = BTreeMap::new();
    meta.insert("outcome".to_string(), report.outcome.label());
    meta.insert("checkpoint".to_string(), checkpoint.display().to_string());
    log.finish(meta).unwrap();
    println!(
        "episode: {:?} after {} queries, {} steps",
        report.outcome, report.queries, report.steps
    );

    let logged = read_back(&log_path).expect("the MCAP log reads back");
    let count = |topic: &str| logged.counts.get(topic).copied().unwrap_or(0);
    assert_eq!(count("/camera/color"), report.queries + 1);
    assert_eq!(count("/policy/pred_poses"), report.queries);
    assert_eq!(count("/policy/exec_poses"), report.steps);
    assert_eq!(
        logged.metadata.get("outcome"),
        Some(&report.outcome.label())
    );
}
