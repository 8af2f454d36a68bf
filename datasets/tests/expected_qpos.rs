//! The wrist pose against the official code's qpos for the eight real examples
//! (`../shared/fixtures/zeromimic_examples/expected_qpos.json`).

use std::f64::consts::{PI, TAU};
use std::path::PathBuf;

use serde_json::Value;
use zm_datasets::hands::wrist::wrist_orientation;
use zm_datasets::hands::{
    FrameHands, Side, WristConvention, choose_hand, read_hands, read_hands_json, wrist_pose,
};

const TOLERANCE: f64 = 1e-6;

fn examples_dir() -> Option<PathBuf> {
    let workspace = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = workspace.join("../shared/fixtures/zeromimic_examples");
    if dir.join("expected_qpos.json").is_file() {
        Some(dir)
    } else {
        eprintln!(
            "skipped: ../shared not found (looked for {})",
            dir.display()
        );
        None
    }
}

/// (example name, chosen hand key, qpos) for every entry of expected_qpos.json.
fn expected(dir: &std::path::Path) -> Vec<(String, String, [f64; 6])> {
    let text = std::fs::read_to_string(dir.join("expected_qpos.json")).unwrap();
    let document: Value = serde_json::from_str(&text).unwrap();
    let mut out = Vec::new();
    for (name, entry) in document.as_object().unwrap() {
        let hand = entry["hand"].as_str().unwrap().to_owned();
        let values: Vec<f64> = entry["qpos_xyz_euler_xyz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        out.push((name.clone(), hand, values.try_into().unwrap()));
    }
    out
}

fn load(dir: &std::path::Path, name: &str) -> FrameHands {
    read_hands_json(&dir.join(name).join("hands.json")).unwrap()
}

/// The difference of two angles, wrapped into [−π, π), so 3.14159 and −3.14159 are close.
fn angle_difference(a: f64, b: f64) -> f64 {
    (a - b + PI).rem_euclid(TAU) - PI
}

fn qpos_difference(got: &[f64; 6], want: &[f64; 6]) -> f64 {
    let position = (0..3).map(|i| (got[i] - want[i]).abs());
    let angles = (3..6).map(|i| angle_difference(got[i], want[i]).abs());
    position.chain(angles).fold(0.0, f64::max)
}

#[test]
fn zeromimic_mode_reproduces_the_official_qpos_and_hand_choice() {
    let Some(dir) = examples_dir() else { return };
    let examples = expected(&dir);
    assert_eq!(
        examples.len(),
        8,
        "expected_qpos.json should hold the 8 examples"
    );
    for (name, hand_key, want) in examples {
        let hands = load(&dir, &name);
        let side = choose_hand(&hands).unwrap();
        assert_eq!(side.key(), hand_key, "{name}: hand choice");
        let wrist = wrist_pose(&hands, WristConvention::Zeromimic).unwrap();
        assert_eq!(wrist.side, side);
        let got = wrist.qpos_euler();
        let difference = qpos_difference(&got, &want);
        eprintln!(
            "{name}: {} hand, max |qpos − official| = {difference:.1e}",
            side
        );
        assert!(
            difference < TOLERANCE,
            "{name}: qpos {got:?} vs official {want:?} (max difference {difference:e})"
        );
    }
}

#[test]
fn the_official_code_does_not_mirror_left_hands() {
    let Some(dir) = examples_dir() else { return };
    let mut left_examples = 0;
    for (name, hand_key, want) in expected(&dir) {
        if hand_key != Side::Left.key() {
            continue;
        }
        left_examples += 1;
        let fixed = wrist_pose(&load(&dir, &name), WristConvention::Fixed).unwrap();
        let difference = qpos_difference(&fixed.qpos_euler(), &want);
        assert!(
            difference > 0.1,
            "{name}: the mirrored orientation matches the official qpos too ({difference})"
        );
    }
    assert!(left_examples >= 1);
}

#[test]
fn fixed_differs_only_for_left_hands_and_gives_proper_rotations() {
    let Some(dir) = examples_dir() else { return };
    let mut seen = [0, 0];
    for (name, _, _) in expected(&dir) {
        let hands = read_hands(&dir.join(&name).join("hands.json")).unwrap();
        for hand in [&hands.left, &hands.right].into_iter().flatten() {
            let zeromimic = wrist_orientation(hand, WristConvention::Zeromimic);
            let fixed = wrist_orientation(hand, WristConvention::Fixed);
            // The stored matrices are f32 round-offs of rotations.
            assert!(
                (fixed.determinant() - 1.0).abs() < 1e-5,
                "{name}: det {}",
                fixed.determinant()
            );
            assert!((fixed.transpose() * fixed - nalgebra::Matrix3::identity()).norm() < 1e-5);
            match hand.side {
                Side::Right => {
                    assert_eq!(fixed, zeromimic, "{name}: right hands must not change");
                    seen[1] += 1;
                }
                Side::Left => {
                    assert!(
                        (fixed - zeromimic).norm() > 1e-3,
                        "{name}: left hand unchanged"
                    );
                    seen[0] += 1;
                }
            }
        }
        // The position never depends on the convention.
        let a = wrist_pose(&hands, WristConvention::Zeromimic).unwrap();
        let b = wrist_pose(&hands, WristConvention::Fixed).unwrap();
        assert_eq!(a.pose.translation, b.pose.translation, "{name}");
        assert_eq!(a.side, b.side);
    }
    assert!(
        seen[0] > 0 && seen[1] > 0,
        "the fixtures hold both hands: {seen:?}"
    );
}
