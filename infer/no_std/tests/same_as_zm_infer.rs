//! The bare-metal core predicts what zm-infer predicts from the same checkpoint directory,
//! for ACT and Diffusion Policy, and refuses what zm-infer refuses.

use burn::tensor::Device;
use image::{Rgb, RgbImage};
use nalgebra::{Translation3, UnitQuaternion};
use zm_core::action::ActionRepr;
use zm_core::pose::Pose;
use zm_infer::{LoadOptions, Policy};
use zm_infer_no_std::{BareError, BarePolicy, RgbFrame};
use zm_model::act::{Act, ActConfig};
use zm_model::checkpoint::{
    CheckpointError, CheckpointMeta, FORMAT_VERSION, FeatureStats, ImageSize, NetworkConfig,
    Normalization, WEIGHTS_ALIGN, save_act, save_diffusion,
};
use zm_model::diffusion::{DiffusionConfig, DiffusionPolicy};

const W: u32 = 96;
const H: u32 = 96;

fn frame(k: u32) -> RgbImage {
    RgbImage::from_fn(W, H, |x, y| {
        Rgb([(x * 2 + k) as u8, (y * 3 + k) as u8, (x ^ y) as u8])
    })
}

fn bare(image: &RgbImage) -> RgbFrame<'_> {
    RgbFrame {
        rgb: image.as_raw(),
        width: W as usize,
        height: H as usize,
    }
}

fn pose() -> Pose {
    Pose::from_parts(
        Translation3::new(0.02, 0.1, 0.5),
        UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
    )
}

fn stats(n: usize) -> FeatureStats {
    FeatureStats::MeanStd {
        shape: vec![n],
        mean: (0..n).map(|i| 0.01 * i as f64).collect(),
        std: (0..n).map(|i| 0.5 + 0.1 * i as f64).collect(),
    }
}

fn meta(network: NetworkConfig) -> CheckpointMeta {
    CheckpointMeta {
        format_version: FORMAT_VERSION,
        network,
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization {
            state: Some(stats(6)),
            action: Some(stats(6)),
        },
        image_size: ImageSize {
            height: H as usize,
            width: W as usize,
        },
        metadata: Default::default(),
    }
}

/// `model.bpk`'s bytes copied to a leaked, [`WEIGHTS_ALIGN`]-aligned buffer, as an embedded
/// build's `include_bytes!` wrapper holds them.
fn leak_aligned(bytes: &[u8]) -> &'static [u8] {
    assert_eq!(WEIGHTS_ALIGN, std::mem::align_of::<u128>());
    let words: &'static mut [u128] = vec![0u128; bytes.len().div_ceil(16)].leak();
    // SAFETY: the u128 buffer is initialized and at least `bytes.len()` bytes long; u8 has
    // no alignment or validity requirements.
    let raw =
        unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), bytes.len()) };
    raw.copy_from_slice(bytes);
    raw
}

struct Saved {
    _tmp: tempfile::TempDir,
    dir: std::path::PathBuf,
    config_json: String,
    weights: &'static [u8],
}

fn saved(write: impl FnOnce(&std::path::Path)) -> Saved {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    write(&dir);
    let config_json = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let weights = leak_aligned(&std::fs::read(dir.join("model.bpk")).unwrap());
    Saved {
        _tmp: tmp,
        dir,
        config_json,
        weights,
    }
}

fn assert_same_poses(bare: &[Pose], theirs: &[Pose], tolerance: f64) {
    assert_eq!(bare.len(), theirs.len());
    for (step, (a, b)) in bare.iter().zip(theirs).enumerate() {
        let dt = (a.translation.vector - b.translation.vector).norm();
        let dr = a.rotation.angle_to(&b.rotation);
        assert!(
            dt < tolerance && dr < tolerance,
            "step {step}: {dt:e} m, {dr:e} rad"
        );
    }
}

#[test]
fn act_predicts_what_zm_infer_predicts() {
    let config = ActConfig::small();
    let ckpt = saved(|dir| {
        let model = Act::new(&config, &Device::flex()).unwrap();
        save_act(dir, &meta(NetworkConfig::Act(config.clone())), &model).unwrap();
    });
    let ours = BarePolicy::from_static(&ckpt.config_json, ckpt.weights).unwrap();
    let theirs = Policy::load(&ckpt.dir).unwrap();
    let (a, b) = (frame(1), frame(2));
    let got = ours.predict(bare(&a), bare(&b), &pose()).unwrap();
    let want = theirs.predict(&a, &b, &pose()).unwrap();
    assert_eq!(got.len(), config.chunk_size);
    // zm-infer runs ACT through its fused CPU kernels; this core runs burn's reference ops.
    assert_same_poses(&got, &want.poses, 1e-4);
}

#[test]
fn diffusion_predicts_what_zm_infer_predicts() {
    let config = DiffusionConfig {
        num_inference_steps: Some(4),
        image_shape: [3, H as usize, W as usize],
        ..DiffusionConfig::small()
    };
    let ckpt = saved(|dir| {
        let model = DiffusionPolicy::new(config.clone(), &Device::flex()).unwrap();
        save_diffusion(dir, &meta(NetworkConfig::Diffusion(config.clone())), &model).unwrap();
    });
    let seed = 7;
    let ours = BarePolicy::from_static(&ckpt.config_json, ckpt.weights)
        .unwrap()
        .with_seed(seed);
    let options = LoadOptions {
        seed,
        ..LoadOptions::default()
    };
    let theirs = Policy::load_with(&ckpt.dir, &options).unwrap();
    let (a, b) = (frame(3), frame(4));
    let got = ours.predict(bare(&a), bare(&b), &pose()).unwrap();
    let want = theirs.predict(&a, &b, &pose()).unwrap();
    assert_eq!(got.len(), config.n_action_steps);
    assert_same_poses(&got, &want.poses, 1e-4);
}

#[test]
fn bad_checkpoints_and_frames_are_refused() {
    let config = ActConfig::small();
    let ckpt = saved(|dir| {
        let model = Act::new(&config, &Device::flex()).unwrap();
        save_act(dir, &meta(NetworkConfig::Act(config.clone())), &model).unwrap();
    });
    let truncated = leak_aligned(&ckpt.weights[..ckpt.weights.len() / 3]);
    let err = BarePolicy::from_static(&ckpt.config_json, truncated).unwrap_err();
    assert!(
        matches!(err, BareError::Checkpoint(CheckpointError::Weights { .. })),
        "{err}"
    );

    let shifted = leak_aligned(&[&[0u8][..], ckpt.weights].concat());
    let err = BarePolicy::from_static(&ckpt.config_json, &shifted[1..]).unwrap_err();
    assert!(err.to_string().contains("aligned"), "{err}");

    let newer = ckpt.config_json.replace(
        &format!("\"format_version\": {FORMAT_VERSION}"),
        "\"format_version\": 2",
    );
    let err = BarePolicy::from_static(&newer, ckpt.weights).unwrap_err();
    assert!(
        matches!(
            &err,
            BareError::Checkpoint(e) if matches!(e.root(), CheckpointError::Version { found: 2 })
        ),
        "{err}"
    );

    let ours = BarePolicy::from_static(&ckpt.config_json, ckpt.weights).unwrap();
    let small = RgbImage::new(W / 2, H / 2);
    let small = RgbFrame {
        rgb: small.as_raw(),
        width: (W / 2) as usize,
        height: (H / 2) as usize,
    };
    let err = ours.predict(small, bare(&frame(0)), &pose()).unwrap_err();
    assert!(
        matches!(
            err,
            BareError::Image {
                name: "current",
                ..
            }
        ),
        "{err}"
    );
    let short = RgbFrame {
        rgb: &[0u8; 10],
        width: W as usize,
        height: H as usize,
    };
    let err = ours.predict(bare(&frame(0)), short, &pose()).unwrap_err();
    assert!(
        matches!(err, BareError::Image { name: "goal", .. }),
        "{err}"
    );
}
