//! Parity with LeRobot 0.4.4's Diffusion Policy (see /work/notes/parity.md).
//!
//! The fixture dirs hold LeRobot's `config.json`, the state-dict key list and the peer's outputs
//! for parameters and inputs filled by the shared formula (`zm_model::fill`). The test rebuilds
//! the checkpoint from the formula, imports it with the real LeRobot importer, and compares.
//!
//! Regenerate the fixtures with
//! `/root/.cache/zm-ref-venv/bin/python model/tests/parity/make_fixtures.py diffusion {small,full}`.
//!
//! The full-size fixture (263 M parameters) also runs in CI: about 20 s in the debug profile on
//! the (shared) 2-core dev box (checkpoint write + import 5 s, batch-2 conditioning + 16 DDIM
//! steps 5 s), 2 GB peak RSS and a 1 GB temporary checkpoint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;
use zm_model::diffusion::DiffusionObservation;
use zm_model::diffusion::rgb_encoder::resnet18_feature_hw;
use zm_model::diffusion::spatial_softmax::pos_grid_values;
use zm_model::fill::{max_abs_diff, noise_values, signed_values, unit_values};
use zm_model::lerobot::diffusion::{load_diffusion, parse_diffusion_config};
use zm_test_support::parity::{Checksum, KeyEntry, read_expected, write_lerobot_checkpoint};

const TOLERANCE: f32 = 1e-4;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// Build the checkpoint from the fixture, import it, run the forward passes and compare.
fn check_parity(name: &str) {
    let dir = fixture(name);
    let config_text = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let parsed = parse_diffusion_config(&config_text, &dir.join("config.json")).unwrap();
    let config = parsed.config;
    assert_eq!(
        parsed.camera_keys,
        ["observation.images.current", "observation.images.goal"]
    );

    // The only unfilled float buffers are the SpatialSoftmax grids: recompute them and check them
    // against the peer's checksum.
    let feature_hw = resnet18_feature_hw(config.encoder_input_hw());
    let grid = pos_grid_values(feature_hw[0], feature_hw[1]);
    let recompute = |entry: &KeyEntry| {
        if !entry.key.ends_with("pos_grid") {
            return None;
        }
        if let Some(peer) = &entry.checksum {
            let diff = Checksum::of(&grid).max_abs_diff(peer, grid.len());
            assert!(
                diff < 1e-7,
                "{}: pos_grid differs from the peer's by {diff}",
                entry.key
            );
        }
        Some(grid.clone())
    };
    let ckpt = tempfile::tempdir().unwrap();
    write_lerobot_checkpoint(&dir, ckpt.path(), &recompute).unwrap();

    let device = Device::flex();
    let started = Instant::now();
    let imported = load_diffusion(ckpt.path(), &device).unwrap();
    let policy = imported.policy;
    let load_s = started.elapsed().as_secs_f64();
    let expected = read_expected(&dir).unwrap();
    let meta = |k: &str| expected.meta[k].clone();
    assert_eq!(
        policy.num_params() as u64,
        meta("params").as_u64().unwrap(),
        "parameter count"
    );
    let b = meta("batch").as_u64().unwrap() as usize;
    let checks = meta("checksums");
    let timesteps: Vec<usize> = serde_json::from_value(checks["train_timesteps"].clone()).unwrap();
    assert_eq!(timesteps.len(), b);

    // The formula inputs, laid out as make_fixtures.py builds them.
    let [c, h, w] = config.image_shape;
    let image = |name: &str| {
        let values = unit_values(&format!("input.observation.images.{name}"), b * c * h * w);
        Tensor::<5>::from_data(TensorData::new(values, [b, 1, c, h, w]), &device)
    };
    let observation = DiffusionObservation {
        state: Tensor::from_data(
            TensorData::new(signed_values("input.observation.state", b * 6), [b, 1, 6]),
            &device,
        ),
        images: Tensor::stack(vec![image("current"), image("goal")], 2),
    };
    let (horizon, adim) = (config.horizon, config.action_dim);
    let n = b * horizon * adim;
    let tensor3 = |values: Vec<f32>| {
        Tensor::<3>::from_data(TensorData::new(values, [b, horizon, adim]), &device)
    };

    // Image path alone: layer4 features and SpatialSoftmax keypoints of the 2·B images.
    let encoder = &policy.rgb_encoders[0];
    let flat = observation.images.clone().reshape([b * 2, c, h, w]);
    let features = encoder.backbone.forward(flat);
    let feature_values = to_vec(features.clone());
    let keypoints = to_vec(encoder.pool.forward(features));
    let peer_features: Checksum =
        serde_json::from_value(checks["backbone_features"].clone()).unwrap();
    let d_features =
        Checksum::of(&feature_values).max_abs_diff(&peer_features, feature_values.len());

    let started = Instant::now();
    let cond = policy.global_conditioning(&observation, &[]);
    let cond_values = to_vec(cond.clone());
    let action =
        to_vec(policy.conditional_sample(cond.clone(), tensor3(noise_values("input.noise", n))));
    let sample_s = started.elapsed().as_secs_f64();

    let train_noise = tensor3(noise_values("input.train_noise", n));
    let noisy = policy.schedule().add_noise(
        tensor3(signed_values("input.action", n)),
        train_noise.clone(),
        &timesteps,
    );
    let pred = policy.unet.forward(noisy, &timesteps, cond);
    let loss = (pred.clone() - train_noise)
        .square()
        .mean()
        .into_scalar::<f32>();
    let pred = to_vec(pred);

    let out = |k: &str| &expected.outputs[k];
    assert_eq!(out("action").shape, [b, horizon, adim]);
    let d_keypoints = max_abs_diff(&keypoints, &out("keypoints").values);
    let d_cond = max_abs_diff(&cond_values, &out("global_cond").values);
    let d_pred = max_abs_diff(&pred, &out("train_pred").values);
    let d_action = max_abs_diff(&action, &out("action").values);
    let d_loss = (f64::from(loss) - expected.scalars["train_loss"]).abs();
    println!(
        "{name}: max-abs backbone checksum {d_features:.3e}, keypoints {d_keypoints:.3e}, \
         global_cond {d_cond:.3e}, train_pred {d_pred:.3e}, action {d_action:.3e}, loss {d_loss:.3e} \
         (import {load_s:.1} s, conditioning + {}-step sampling of batch {b}: {sample_s:.1} s)",
        policy.sampler().timesteps().len()
    );
    assert!(
        d_features <= f64::from(TOLERANCE),
        "layer4 features differ by {d_features}"
    );
    assert!(
        d_keypoints <= TOLERANCE,
        "keypoints differ by {d_keypoints}"
    );
    assert!(
        d_cond <= TOLERANCE,
        "global conditioning differs by {d_cond}"
    );
    assert!(d_pred <= TOLERANCE, "U-Net prediction differs by {d_pred}");
    assert!(
        d_action <= TOLERANCE,
        "sampled actions differ by {d_action}"
    );
    assert!(
        d_loss <= f64::from(TOLERANCE),
        "training loss differs by {d_loss}"
    );
}

#[test]
fn diffusion_small_matches_lerobot() {
    check_parity("diffusion_small");
}

#[test]
fn diffusion_full_matches_lerobot() {
    check_parity("diffusion_full");
}
