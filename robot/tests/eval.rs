//! `eval` on the simulator: the scripted (oracle) policy clearly beats the zero-motion policy on
//! slide and hinge opening, failures land in the post-grasp stage for the zero policy, and the
//! CLI prints the same report as JSON.

use std::process::Command;

use zm_robot::eval::{PolicyChoice, SimEpisode, evaluate};
use zm_world::skill::SynthSkill;

fn rate(skill: SynthSkill, policy: PolicyChoice, trials: usize) -> (usize, [f64; 2], usize) {
    let report = evaluate(&SimEpisode::new(skill, policy), trials, 7, None).unwrap();
    println!(
        "{} / {}: {}/{} (95 % CI {:.2}–{:.2}), failures {:?}",
        report.skill,
        report.policy,
        report.successes,
        report.trials,
        report.ci95[0],
        report.ci95[1],
        report.failures_by_stage
    );
    (
        report.successes,
        report.ci95,
        report.failures_by_stage["post_grasp"],
    )
}

#[test]
fn scripted_beats_zero_on_slide_and_hinge_opening() {
    let trials = 6;
    for skill in [SynthSkill::SlideOpening, SynthSkill::HingeOpening] {
        let (scripted, _, _) = rate(skill, PolicyChoice::Scripted, trials);
        let (zero, ci, zero_post_grasp) = rate(skill, PolicyChoice::Zero, trials);
        assert_eq!(zero, 0, "holding still cannot open anything");
        assert!(
            zero_post_grasp >= trials - 2,
            "zero-policy failures are post-grasp failures"
        );
        assert!(
            scripted >= trials - 2,
            "{skill}: scripted {scripted}/{trials}"
        );
        assert!(ci[1] < 0.5);
    }
}

#[test]
fn the_cli_prints_the_report_and_names_a_missing_checkpoint() {
    let exe = env!("CARGO_BIN_EXE_zm-robot");
    let out = Command::new(exe)
        .args([
            "eval",
            "--skill",
            "open drawer",
            "--trials",
            "2",
            "--seed",
            "3",
            "--json",
            "--policy",
            "scripted",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["trials"], 2);
    assert_eq!(report["skill"], "slide_opening");
    assert!(report["ci95"].as_array().unwrap().len() == 2);
    for stage in ["affordance", "grasp", "approach", "post_grasp", "safety"] {
        assert!(report["failures_by_stage"].get(stage).is_some(), "{stage}");
    }
    let out = Command::new(exe)
        .args([
            "eval",
            "--skill",
            "slide_opening",
            "--checkpoint",
            "/nonexistent",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("cannot load the checkpoint /nonexistent"),
        "{stderr}"
    );
}
