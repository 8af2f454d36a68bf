//! A simulated episode writes an MCAP log that the mcap crate's reader reads back: every topic
//! under its Foxglove schema, message counts that match what the episode did, and the episode
//! metadata. The log is written under a temporary name and renamed when it ends; a killed
//! run's temporary file reads up to its last complete chunk.

use std::collections::BTreeMap;
use std::path::Path;

use image::RgbImage;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_robot::eval::{PolicyChoice, SimEpisode, run_sim_episode};
use zm_robot::executor::{Executor, ExecutorConfig, Outcome, Stage};
use zm_robot::frames::Retargeting;
use zm_robot::kinematics::ArmModel;
use zm_robot::log::episode_log::{DROPPED_KEY, DROPPED_NOTE};
use zm_robot::log::{EpisodeLog, TOPICS, read_back, read_partial, unfinished_logs};
use zm_robot::policy::{ChunkPolicy, PolicyError};
use zm_robot::robot::{CameraFrame, DepthImage, Robot};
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

/// A small camera frame at `time_ns`.
fn frame(time_ns: u64) -> CameraFrame {
    CameraFrame {
        rgb: RgbImage::from_fn(8, 6, |x, y| image::Rgb([x as u8 * 30, y as u8 * 40, 128])),
        depth: DepthImage {
            width: 8,
            height: 6,
            data: (0..48).map(|i| 0.5 + i as f32 * 0.01).collect(),
        },
        intrinsics: Intrinsics::pinhole(8, 6, 6.0, 6.0, 4.0, 3.0),
        labels: None,
        time_ns,
    }
}

/// One policy query as the executor logs it: the observation, the predicted chunk (the log
/// flushes here), and `steps` executed steps.
fn log_query(log: &mut EpisodeLog, query: u64, steps: u64) {
    let t = query * 1_000_000_000;
    let tcp = Pose::translation(0.4, 0.0, 0.3 + 0.01 * query as f64);
    log.transforms(t, &Pose::translation(0.6, 0.1, 0.5), &tcp);
    log.camera(&frame(t));
    log.predicted(t, &vec![tcp; 4]);
    for k in 0..steps {
        log.executed(t + (k + 1) * 100_000_000, &tcp);
    }
}

/// Every file in `dir`, by name.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn a_finished_log_appears_under_its_name_only_after_finish() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episode.mcap");
    let mut log = EpisodeLog::create(&path).unwrap();
    let tmp = log.unfinished_path().unwrap().to_path_buf();
    for q in 0..3 {
        log_query(&mut log, q, 2);
    }
    assert!(!path.exists(), "no file under the log's name before finish");
    assert!(tmp.exists(), "the log is written to {}", tmp.display());
    let hidden = tmp.file_name().unwrap().to_string_lossy().into_owned();
    assert!(hidden.starts_with(".episode.mcap.tmp-"), "{hidden}");
    assert_eq!(unfinished_logs(&path), vec![tmp.clone()]);
    let meta = BTreeMap::from([("outcome".to_string(), "success".to_string())]);
    log.finish(meta).unwrap();
    assert_eq!(
        names(dir.path()),
        vec!["episode.mcap".to_string()],
        "no temporary left"
    );
    let summary = read_back(&path).unwrap();
    assert_eq!(summary.counts.get("/policy/pred_poses"), Some(&3));
    assert_eq!(summary.counts.get("/policy/exec_poses"), Some(&6));
    assert_eq!(summary.time_range, Some((0, 2_200_000_000)));
    assert_eq!(
        summary.metadata.get("outcome").map(String::as_str),
        Some("success")
    );
    let partial = read_partial(&path).unwrap();
    assert!(partial.finished && partial.stopped.is_none(), "{partial:?}");
    assert_eq!(partial.summary, summary);
}

#[test]
fn a_killed_runs_log_reads_up_to_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let mut log = EpisodeLog::create(&path).unwrap();
    let tmp = log.unfinished_path().unwrap().to_path_buf();
    // After each query the log is flushed: what a kill from here on leaves, and what must read.
    let mut flushed = Vec::new();
    for q in 0..4 {
        log_query(&mut log, q, 3);
        flushed.push(std::fs::read(&tmp).unwrap());
    }
    // Executed steps of the fifth query, still in the open chunk when the process dies.
    log_query(&mut log, 4, 0);
    for k in 0..3 {
        log.executed(4_000_000_000 + k, &Pose::identity());
    }
    std::mem::forget(log);
    assert!(
        !path.exists(),
        "a killed run leaves nothing under the log's name"
    );
    assert_eq!(unfinished_logs(&path), vec![tmp.clone()]);
    let err = read_back(&tmp).unwrap_err().to_string();
    assert!(err.contains(&tmp.display().to_string()), "{err}");
    let partial = read_partial(&tmp).unwrap();
    assert!(!partial.finished, "{partial:?}");
    let counts = &partial.summary.counts;
    // Five queries' observations and predictions (the fifth flushed at its prediction), the
    // first four queries' executed steps; the fifth query's steps were in the lost chunk.
    assert_eq!(counts.get("/policy/pred_poses"), Some(&5), "{counts:?}");
    assert_eq!(counts.get("/camera/color"), Some(&5), "{counts:?}");
    assert_eq!(counts.get("/policy/exec_poses"), Some(&12), "{counts:?}");
    assert!(partial.summary.metadata.is_empty());
    // A copy taken mid-run reads as far as its last flush: query q's prediction, the steps of
    // the queries before it.
    for (q, bytes) in flushed.iter().enumerate() {
        let copy = dir.path().join(format!("copy_{q}.mcap"));
        std::fs::write(&copy, bytes).unwrap();
        let partial = read_partial(&copy).unwrap();
        let counts = &partial.summary.counts;
        assert_eq!(
            counts.get("/policy/pred_poses"),
            Some(&(q + 1)),
            "{counts:?}"
        );
        assert_eq!(
            counts.get("/policy/exec_poses").copied().unwrap_or(0),
            3 * q,
            "{counts:?}"
        );
    }
    // A kill at any byte: the file reads, and never reports more than a longer cut.
    let full = std::fs::read(&tmp).unwrap();
    let cut = dir.path().join("cut.mcap");
    let mut previous = 0;
    for end in (0..=full.len()).step_by(97).chain([full.len()]) {
        std::fs::write(&cut, &full[..end]).unwrap();
        match read_partial(&cut) {
            Ok(p) => {
                let n = p.summary.messages();
                assert!(
                    n >= previous,
                    "a cut at {end} reads {n} < {previous} messages"
                );
                previous = n;
            }
            Err(e) => assert!(end < 64, "a cut at {end} of {} is refused: {e}", full.len()),
        }
    }
    assert_eq!(previous, partial.summary.messages());
}

#[test]
fn a_dropped_log_is_closed_under_its_name_with_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dropped.mcap");
    {
        let mut log = EpisodeLog::create(&path).unwrap();
        log_query(&mut log, 0, 2);
        log_query(&mut log, 1, 1);
        // An error path: the log goes out of scope without finish.
    }
    assert_eq!(names(dir.path()), vec!["dropped.mcap".to_string()]);
    let summary = read_back(&path).unwrap();
    assert_eq!(summary.counts.get("/policy/exec_poses"), Some(&3));
    assert_eq!(
        summary.metadata.get(DROPPED_KEY).map(String::as_str),
        Some(DROPPED_NOTE)
    );
}

#[test]
fn inspect_reads_a_killed_runs_log_and_says_it_was_not_finished() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut log = EpisodeLog::create(&path).unwrap();
    log_query(&mut log, 0, 2);
    log_query(&mut log, 1, 0);
    std::mem::forget(log);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zm-robot"))
        .arg("inspect")
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stderr.contains("unfinished log"), "{stderr}");
    assert!(stdout.contains("was not finished"), "{stdout}");
    let line = stdout
        .lines()
        .find(|l| l.starts_with("/policy/exec_poses"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(line.trim_end().ends_with(" 2"), "{line}");
    // A finished log prints no note.
    let done = dir.path().join("done.mcap");
    let mut log = EpisodeLog::create(&done).unwrap();
    log_query(&mut log, 0, 1);
    log.finish(BTreeMap::new()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zm-robot"))
        .arg("inspect")
        .arg(&done)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && !stdout.contains("note"), "{stdout}");
}
