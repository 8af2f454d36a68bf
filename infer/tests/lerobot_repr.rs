//! A LeRobot checkpoint does not record its action representation: loading one for decoding
//! needs `--repr` (`LoadOptions::representation`) or the `zeromimic_repr.json` sidecar, and is
//! refused with the reason and the fix otherwise. A project checkpoint records its own, which
//! `--repr` must agree with.

use crate::common;

use std::path::Path;
use std::process::{Command, Output};

use image::{Rgb, RgbImage};
use zm_core::action::ActionRepr;
use zm_infer::batch_io::write_outputs;
use zm_infer::repr_sidecar::SIDECAR_FILE;
use zm_infer::{InferError, LoadOptions, Policy};

/// The act_small fixture as a LeRobot export with a normalizer file (identity state/action
/// statistics, ImageNet image statistics), so that only the representation is missing.
fn lerobot_act(dir: &Path) {
    common::lerobot_checkpoint("act_small", dir);
    let mut tensors = vec![
        (
            "observation.state.mean".to_owned(),
            vec![6],
            vec![0.0f32; 6],
        ),
        ("observation.state.std".to_owned(), vec![6], vec![1.0; 6]),
        ("action.mean".to_owned(), vec![6], vec![0.0; 6]),
        ("action.std".to_owned(), vec![6], vec![0.01; 6]),
    ];
    for cam in ["current", "goal"] {
        let key = format!("observation.images.{cam}");
        let mean = zm_model::resnet::IMAGENET_MEAN.to_vec();
        let std = zm_model::resnet::IMAGENET_STD.to_vec();
        tensors.push((format!("{key}.mean"), vec![3, 1, 1], mean));
        tensors.push((format!("{key}.std"), vec![3, 1, 1], std));
    }
    let file = dir.join("policy_preprocessor_step_3_normalizer_processor.safetensors");
    write_outputs(&file, &tensors).expect("normalizer file");
}

fn with_repr(repr: Option<ActionRepr>) -> LoadOptions {
    LoadOptions {
        representation: repr,
        ..LoadOptions::default()
    }
}

fn predict_cli(tmp: &Path, checkpoint: &Path, extra: &[&str]) -> Output {
    let frame = |k: u32| RgbImage::from_fn(456, 256, |x, y| Rgb([(x + k) as u8, y as u8, 128]));
    let (current, goal) = (tmp.join("current.png"), tmp.join("goal.png"));
    frame(1).save(&current).unwrap();
    frame(2).save(&goal).unwrap();
    Command::new(env!("CARGO_BIN_EXE_zm-infer"))
        .args(["predict", "--checkpoint"])
        .arg(checkpoint)
        .arg("--current")
        .arg(&current)
        .arg("--goal")
        .arg(&goal)
        .args(["--pose", "0.05,-0.02,0.45,0.1,0.2,0.3"])
        .args(extra)
        .output()
        .expect("run zm-infer")
}

#[test]
fn lerobot_checkpoint_needs_a_representation() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("lerobot");
    lerobot_act(&dir);

    let err = Policy::load_with(&dir, &with_repr(None)).unwrap_err();
    assert!(
        matches!(err, InferError::MissingRepresentation { .. }),
        "{err}"
    );
    let text = err.to_string();
    for part in ["does not record", "--repr relT+relO", SIDECAR_FILE] {
        assert!(text.contains(part), "`{part}` not in: {text}");
    }

    let given = Policy::load_with(&dir, &with_repr(Some(ActionRepr::AbsTAbsO))).expect("--repr");
    assert_eq!(given.info().representation, ActionRepr::AbsTAbsO);

    // The sidecar, in the spelling of the project's config.json.
    std::fs::write(
        dir.join(SIDECAR_FILE),
        r#"{"action_representation": "zeromimic-euler"}"#,
    )
    .unwrap();
    let sidecar = Policy::load_with(&dir, &with_repr(None)).expect("sidecar");
    assert_eq!(sidecar.info().representation, ActionRepr::ZeromimicEuler);
    let agreeing = Policy::load_with(&dir, &with_repr(Some(ActionRepr::ZeromimicEuler)));
    assert!(agreeing.is_ok());
    let err = Policy::load_with(&dir, &with_repr(Some(ActionRepr::RelTRelO))).unwrap_err();
    assert!(
        matches!(err, InferError::RepresentationSidecar { .. }),
        "{err}"
    );
}

#[test]
fn the_command_line_says_why_and_how() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("lerobot");
    lerobot_act(&dir);

    let refused = predict_cli(tmp.path(), &dir, &[]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains("does not record") && stderr.contains("--repr relT+relO"),
        "{stderr}"
    );

    let given = predict_cli(tmp.path(), &dir, &["--repr", "relT+relO"]);
    let stderr = String::from_utf8_lossy(&given.stderr);
    assert!(given.status.success(), "{stderr}");
    let chunk: serde_json::Value = serde_json::from_slice(&given.stdout).expect("chunk JSON");
    assert_eq!(chunk["representation"], "relT+relO", "{chunk}");

    std::fs::write(
        dir.join(SIDECAR_FILE),
        r#"{"action_representation": "absT+relO"}"#,
    )
    .unwrap();
    let sidecar = predict_cli(tmp.path(), &dir, &[]);
    let stderr = String::from_utf8_lossy(&sidecar.stderr);
    assert!(sidecar.status.success(), "{stderr}");
    let chunk: serde_json::Value = serde_json::from_slice(&sidecar.stdout).expect("chunk JSON");
    assert_eq!(chunk["representation"], "absT+relO", "{chunk}");

    let clash = predict_cli(tmp.path(), &dir, &["--repr", "relT+relO"]);
    assert!(!clash.status.success());
    let stderr = String::from_utf8_lossy(&clash.stderr);
    assert!(stderr.contains("absT+relO"), "{stderr}");
}
