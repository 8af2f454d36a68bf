//! A checkpoint held in memory (what `zm-infer-embedded` bakes in) predicts exactly what the
//! same checkpoint loaded from its directory does; damaged bytes are refused.

use burn::tensor::Device;
use image::{Rgb, RgbImage};
use nalgebra::{Translation3, UnitQuaternion};
use zm_core::action::ActionRepr;
use zm_core::pose::Pose;
use zm_infer::embedded::policy_from_static;
use zm_infer::{InferError, LoadOptions, Policy};
use zm_model::act::{Act, ActConfig};
use zm_model::checkpoint::{
    CheckpointMeta, FORMAT_VERSION, ImageSize, NetworkConfig, Normalization, save_act,
};

fn frame(k: u32) -> RgbImage {
    RgbImage::from_fn(96, 64, |x, y| {
        Rgb([(x * 2 + k) as u8, (y * 3) as u8, (x ^ y) as u8])
    })
}

#[test]
fn static_bytes_match_the_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let config = ActConfig::small();
    let model = Act::new(&config, &Device::flex()).unwrap();
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        network: NetworkConfig::Act(config),
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization::default(),
        image_size: ImageSize {
            height: 64,
            width: 96,
        },
        metadata: Default::default(),
    };
    save_act(&dir, &meta, &model).unwrap();
    let config_json = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let bytes = std::fs::read(dir.join("model.bpk")).unwrap();
    let weights: &'static [u8] = Box::leak(bytes.clone().into_boxed_slice());

    let pose = Pose::from_parts(
        Translation3::new(0.0, 0.1, 0.5),
        UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
    );
    let baked = policy_from_static(&config_json, weights, &LoadOptions::default()).unwrap();
    let from_dir = Policy::load(&dir).unwrap();
    let a = baked.predict(&frame(1), &frame(2), &pose).unwrap();
    let b = from_dir.predict(&frame(1), &frame(2), &pose).unwrap();
    assert_eq!(a.actions, b.actions);

    let truncated: &'static [u8] = Box::leak(bytes[..bytes.len() / 3].to_vec().into_boxed_slice());
    let err = policy_from_static(&config_json, truncated, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, InferError::Checkpoint(_)), "{err}");

    // Misaligned bytes: an error, not a panic in the tensor views.
    let mut shifted = vec![0u8; bytes.len() + 1];
    shifted[1..].copy_from_slice(&bytes);
    let shifted: &'static [u8] = Box::leak(shifted.into_boxed_slice());
    let err = policy_from_static(&config_json, &shifted[1..], &LoadOptions::default()).unwrap_err();
    assert!(err.to_string().contains("aligned"), "{err}");

    // Weights of another size of network: shape errors, not a silent partial load.
    let other = ActConfig {
        dim_model: 32,
        ..ActConfig::small()
    };
    let mut wrong = meta.clone();
    wrong.network = NetworkConfig::Act(other);
    let text = serde_json::to_string(&wrong).unwrap();
    assert!(policy_from_static(&text, weights, &LoadOptions::default()).is_err());
}
