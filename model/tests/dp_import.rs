//! The LeRobot Diffusion Policy importer is all or nothing: every key consumed, every parameter
//! filled, shapes and recomputed buffers checked. Uses the real key list of the `--small`
//! fixture (LeRobot's own state dict) with formula values.

use std::collections::BTreeMap;
use std::path::Path;

use burn::prelude::*;
use zm_model::diffusion::rgb_encoder::resnet18_feature_hw;
use zm_model::diffusion::spatial_softmax::pos_grid_values;
use zm_model::fill::param_values;
use zm_model::lerobot::diffusion::{diffusion_from_tensors, parse_diffusion_config};
use zm_model::lerobot::{LerobotImportError, RawTensor};
use zm_test_support::parity::read_keys;

fn small_checkpoint() -> (
    zm_model::diffusion::DiffusionConfig,
    BTreeMap<String, RawTensor>,
) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/diffusion_small");
    let text = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let config = parse_diffusion_config(&text, &dir.join("config.json"))
        .unwrap()
        .config;
    let [h, w] = resnet18_feature_hw(config.encoder_input_hw());
    let tensors = read_keys(&dir)
        .unwrap()
        .into_iter()
        .map(|entry| {
            let values = if entry.key.ends_with("pos_grid") {
                pos_grid_values(h, w)
            } else {
                param_values(&entry.key, &entry.shape).unwrap()
            };
            let raw = RawTensor {
                shape: entry.shape.clone(),
                values,
            };
            (entry.key, raw)
        })
        .collect();
    (config, tensors)
}

#[test]
fn complete_checkpoint_imports() {
    let (config, tensors) = small_checkpoint();
    let policy = diffusion_from_tensors(config, tensors.clone(), &Device::flex()).unwrap();
    // Spot-check a transposed Linear: LeRobot `out.weight[o][i]` is burn `out.weight[i][o]`.
    let raw = &tensors["diffusion.rgb_encoder.out.weight"];
    let ours = policy.rgb_encoders[0].out.weight.val().into_data();
    let ours = ours.try_to_vec::<f32>().unwrap();
    assert_eq!(raw.shape, [64, 64]);
    assert_eq!(ours[3 * 64 + 5], raw.values[5 * 64 + 3]);
    // A GroupNorm scale lands in `gamma`.
    let gn = &tensors["diffusion.unet.mid_modules.1.conv2.block.1.weight"];
    let gamma = policy.unet.mid[1].conv2.norm.gamma.as_ref().unwrap().val();
    assert_eq!(gamma.into_data().try_to_vec::<f32>().unwrap(), gn.values);
}

#[test]
fn missing_key_is_reported() {
    let (config, mut tensors) = small_checkpoint();
    tensors.remove("diffusion.unet.up_modules.1.2.bias");
    match diffusion_from_tensors(config, tensors, &Device::flex()) {
        Err(LerobotImportError::MissingParameters(paths)) => {
            assert_eq!(paths, ["unet.up.1.upsample.bias"]);
        }
        other => panic!("expected MissingParameters, got {other:?}"),
    }
}

#[test]
fn unused_key_is_reported() {
    let (config, mut tensors) = small_checkpoint();
    let extra = RawTensor {
        shape: vec![2],
        values: vec![0.0, 1.0],
    };
    tensors.insert("diffusion.unet.extra.bias".into(), extra);
    match diffusion_from_tensors(config, tensors, &Device::flex()) {
        Err(LerobotImportError::UnusedKeys(keys)) => {
            assert_eq!(keys, ["diffusion.unet.extra.bias"]);
        }
        other => panic!("expected UnusedKeys, got {other:?}"),
    }
}

#[test]
fn wrong_shape_and_wrong_buffer_are_refused() {
    let (config, tensors) = small_checkpoint();
    let mut bad_shape = tensors.clone();
    let key = "diffusion.unet.final_conv.1.bias";
    bad_shape.insert(
        key.into(),
        RawTensor {
            shape: vec![7],
            values: vec![0.0; 7],
        },
    );
    let err = diffusion_from_tensors(config.clone(), bad_shape, &Device::flex()).unwrap_err();
    assert!(
        matches!(err, LerobotImportError::ShapeMismatch(_)),
        "{err:?}"
    );

    let mut bad_grid = tensors;
    let grid = bad_grid
        .get_mut("diffusion.rgb_encoder.pool.pos_grid")
        .unwrap();
    grid.values[3] += 0.01;
    let err = diffusion_from_tensors(config, bad_grid, &Device::flex()).unwrap_err();
    assert!(
        matches!(err, LerobotImportError::BufferMismatch { .. }),
        "{err:?}"
    );
}
