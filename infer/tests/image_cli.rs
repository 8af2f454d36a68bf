//! `zm-infer predict --current --goal --pose` (JSON chunk) and `zm-infer overlay` on a real
//! ZeroMimic example (`../shared/fixtures/zeromimic_examples/open_drawer/1`), with a small
//! random-weight ACT checkpoint at the EPIC frame size.

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::tensor::Device;
use zm_core::action::ActionRepr;
use zm_model::act::{Act, ActConfig};
use zm_model::checkpoint::{
    CheckpointMeta, FORMAT_VERSION, FeatureStats, ImageSize, NetworkConfig, Normalization, save_act,
};

/// The example's wrist qpos (`expected_qpos.json`: xyz + extrinsic xyz Euler).
const OPEN_DRAWER_1: &str = "0.02252,0.24282,0.71854,-1.23802,0.16796,3.00465";

fn example() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/fixtures/zeromimic_examples/open_drawer/1");
    if dir.is_dir() {
        Some(dir)
    } else {
        zm_test_support::skip(
            "image CLI on the open-drawer example",
            "../shared not found",
        );
        None
    }
}

/// ACT small, 456 × 256, with action statistics that spread the chunk over a few centimetres.
fn checkpoint(dir: &Path) {
    let config = ActConfig::small();
    let model = Act::new(&config, &Device::flex()).unwrap();
    let chunk = config.chunk_size;
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        network: NetworkConfig::Act(config),
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization {
            state: Some(FeatureStats::MeanStd {
                shape: vec![6],
                mean: vec![0.0, 0.1, 0.7, 0.0, 0.0, 0.0],
                std: vec![0.1, 0.1, 0.2, 1.5, 1.5, 1.5],
            }),
            action: Some(FeatureStats::MeanStd {
                shape: vec![chunk, 6],
                mean: (0..chunk)
                    .flat_map(|k| {
                        let s = (k + 1) as f64;
                        [0.008 * s, -0.004 * s, -0.006 * s, 0.02 * s, 0.0, 0.03 * s]
                    })
                    .collect(),
                std: vec![0.01; chunk * 6],
            }),
        },
        image_size: ImageSize {
            height: 256,
            width: 456,
        },
        metadata: Default::default(),
    };
    save_act(dir, &meta, &model).unwrap();
}

fn zm_infer(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_zm-infer"))
        .args(args)
        .output()
        .expect("run zm-infer")
}

#[test]
fn predict_from_image_files_prints_the_chunk_json() {
    let Some(ex) = example() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let ckpt = tmp.path().join("ckpt");
    checkpoint(&ckpt);
    let out = zm_infer(&[
        "predict".as_ref(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
        "--current".as_ref(),
        ex.join("current_img.jpg").as_os_str(),
        "--goal".as_ref(),
        ex.join("goal_img.jpg").as_os_str(),
        "--pose".as_ref(),
        OPEN_DRAWER_1.as_ref(),
        "--euler".as_ref(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(json["representation"], "relT+relO");
    let poses = json["poses"].as_array().unwrap();
    assert_eq!(poses.len(), 10);
    // The chunk starts near the current wrist (relative actions of a few cm).
    let z0 = poses[0]["position"][2].as_f64().unwrap();
    assert!((z0 - 0.71854).abs() < 0.2, "{z0}");

    // A grayscale file is refused with a message naming it.
    let gray = tmp.path().join("gray.png");
    image::GrayImage::from_pixel(456, 256, image::Luma([90]))
        .save(&gray)
        .unwrap();
    let out = zm_infer(&[
        "predict".as_ref(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
        "--current".as_ref(),
        gray.as_os_str(),
        "--goal".as_ref(),
        ex.join("goal_img.jpg").as_os_str(),
        "--pose".as_ref(),
        OPEN_DRAWER_1.as_ref(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("grayscale"));
}

#[test]
fn overlay_draws_on_the_current_frame() {
    let Some(ex) = example() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let ckpt = tmp.path().join("ckpt");
    checkpoint(&ckpt);
    let png = tmp.path().join("overlay.png");
    let json = tmp.path().join("chunk.json");
    let out = zm_infer(&[
        "overlay".as_ref(),
        "--checkpoint".as_ref(),
        ckpt.as_os_str(),
        "--current".as_ref(),
        ex.join("current_img.jpg").as_os_str(),
        "--goal".as_ref(),
        ex.join("goal_img.jpg").as_os_str(),
        "--pose".as_ref(),
        OPEN_DRAWER_1.as_ref(),
        "--euler".as_ref(),
        "--camera".as_ref(),
        ex.join("camera.json").as_os_str(),
        "--out".as_ref(),
        png.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let drawn = image::open(&png).unwrap().to_rgb8();
    let original = image::open(ex.join("current_img.jpg")).unwrap().to_rgb8();
    assert_eq!(drawn.dimensions(), original.dimensions());
    let changed = drawn
        .pixels()
        .zip(original.pixels())
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed > 200, "only {changed} pixels drawn");
    assert!(
        changed < 456 * 256 / 4,
        "{changed} pixels changed: drawing everywhere"
    );
    if let Ok(dir) = std::env::var("ZM_OVERLAY_OUT") {
        std::fs::copy(&png, Path::new(&dir).join("overlay_open_drawer_1.png")).unwrap();
    }
}
