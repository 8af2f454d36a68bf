//! A simulated episode writes an MCAP log that the mcap crate's reader reads back: every topic
//! under its Foxglove schema, message counts that match what the episode did, and the episode
//! metadata.

use std::collections::BTreeMap;

use image::RgbImage;
use zm_core::pose::Pose;
use zm_robot::eval::{PolicyChoice, SimEpisode, run_sim_episode};
use zm_robot::executor::{Executor, ExecutorConfig, Outcome, Stage};
use zm_robot::frames::Retargeting;
use zm_robot::kinematics::ArmModel;
use zm_robot::log::{EpisodeLog, TOPICS, read_back};
use zm_robot::policy::{ChunkPolicy, PolicyError};
use zm_robot::robot::Robot;
use zm_robot::safety::{SafetyGuard, SafetyLimits};
use zm_robot::sim::{SimConfig, SimRobot};
use zm_world::skill::SynthSkill;

#[test]
fn a_scripted_drawer_episode_logs_every_topic() {
    let dir = tempfile::tempdir().unwrap();
    let episode = SimEpisode::new(SynthSkill::SlideOpening, PolicyChoice::Scripted);
    // The first seed whose episode succeeds (most do; the log is what is under test).
    let (path, report) = (0..8u64)
        .find_map(|seed| {
            let path = dir.path().join(format!("episode_{seed}.mcap"));
            let mut log = EpisodeLog::create(&path).unwrap();
            let (report, _, _) = run_sim_episode(&episode, seed, &mut log).unwrap();
            let mut meta = BTreeMap::new();
            meta.insert("task".to_string(), "open drawer".to_string());
            meta.insert("checkpoint".to_string(), "none".to_string());
            meta.insert("outcome".to_string(), report.outcome.label());
            log.finish(meta).unwrap();
            (report.outcome == Outcome::Success).then_some((path, report))
        })
        .expect("a scripted drawer episode succeeds within 8 seeds");
    let summary = read_back(&path).unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    println!("{} ({size} bytes):", path.display());
    for (topic, schema) in TOPICS {
        let n = summary.counts.get(topic).copied().unwrap_or(0);
        println!("  {topic:22} {schema:28} {n}");
        if let Some(s) = summary.schemas.get(topic) {
            assert_eq!(s, schema);
        }
    }
    println!("  metadata {:?}", summary.metadata);
    let count = |t: &str| summary.counts.get(t).copied().unwrap_or(0);
    // One observation for the grasp phase, one per policy query.
    let observations = report.queries + 1;
    assert_eq!(count("/camera/color"), observations);
    assert_eq!(count("/camera/depth"), observations);
    assert_eq!(count("/camera/calibration"), observations);
    assert_eq!(count("/tf"), 2 * observations);
    assert_eq!(count("/policy/pred_poses"), report.queries);
    assert_eq!(count("/policy/exec_poses"), report.steps);
    assert_eq!(count("/grasp/candidates"), 1);
    assert_eq!(count("/grasp/contact"), 1);
    // "grasp: holding" and "goal reached".
    assert_eq!(count("/safety/events"), 2);
    assert_eq!(
        summary.metadata.get("outcome").map(String::as_str),
        Some("success")
    );
    assert_eq!(
        summary.metadata.get("task").map(String::as_str),
        Some("open drawer")
    );
    assert!(summary.metadata.contains_key("checkpoint"));
}

/// Jumps half a metre: always refused.
struct JumpPolicy;

impl ChunkPolicy for JumpPolicy {
    fn name(&self) -> &str {
        "jump"
    }

    fn predict(
        &self,
        _: &RgbImage,
        _: &RgbImage,
        current: &Pose,
    ) -> Result<Vec<Pose>, PolicyError> {
        Ok(vec![Pose::translation(0.5, 0.0, 0.0) * current; 10])
    }
}

#[test]
fn a_safety_stop_is_logged_with_its_reason() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("refused.mcap");
    let mut log = EpisodeLog::create(&path).unwrap();
    let arm = ArmModel::franka_panda();
    let mut sim = SimRobot::new(
        SimConfig {
            image_size: [96, 54],
            ..SimConfig::new(SynthSkill::SlideOpening, arm.clone())
        },
        4,
    )
    .unwrap();
    let t_bc = sim.calibration().t_bc;
    let gripper = sim.config().gripper;
    let report = Executor::new(
        &mut sim,
        SafetyGuard::new(arm.clone(), SafetyLimits::for_arm(&arm)),
        Retargeting::with_default_offset(t_bc),
        gripper,
        &mut log,
        ExecutorConfig::default(),
    )
    .run_post_grasp(&JumpPolicy, &RgbImage::new(4, 4))
    .unwrap();
    log.finish(BTreeMap::new()).unwrap();
    assert!(
        matches!(
            report.outcome,
            Outcome::Failure {
                stage: Stage::Safety,
                ..
            }
        ),
        "{report:?}"
    );
    // The robot was stopped.
    assert!(sim.move_joints(&arm.home, 0.1).is_err());
    let bytes = std::fs::read(&path).unwrap();
    let events: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/safety/events")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(events.len(), 1);
    assert_eq!(events[0]["level"], 4, "an ERROR entry");
    let message = events[0]["message"].as_str().unwrap();
    assert!(message.contains("per-step translation limit"), "{message}");
    assert_eq!(
        read_back(&path).unwrap().counts.get("/policy/exec_poses"),
        None
    );
}
