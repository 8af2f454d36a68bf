//! The project checkpoint format: round trip, and every refusal (truncated weights, wrong arch,
//! wrong shapes, wrong version, wrong representation, statistics that do not fit).

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use zm_core::action::ActionRepr;
use zm_model::act::{Act, ActConfig, ActObservation};
use zm_model::checkpoint::{
    self, CheckpointError, CheckpointMeta, FeatureStats, ImageSize, NetworkConfig, Normalization,
};
use zm_model::diffusion::{DiffusionConfig, DiffusionPolicy};

fn meta(config: &ActConfig) -> CheckpointMeta {
    let chunk = config.chunk_size * config.action_dim;
    CheckpointMeta {
        format_version: checkpoint::FORMAT_VERSION,
        network: NetworkConfig::Act(config.clone()),
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization {
            state: Some(FeatureStats::MeanStd {
                shape: vec![config.state_dim],
                mean: vec![0.1; config.state_dim],
                std: vec![2.0; config.state_dim],
            }),
            action: Some(FeatureStats::MeanStd {
                shape: vec![config.chunk_size, config.action_dim],
                mean: vec![0.0; chunk],
                std: vec![0.5; chunk],
            }),
        },
        image_size: ImageSize {
            height: 32,
            width: 32,
        },
        metadata: [("skill".to_owned(), serde_json::json!("hinge_opening"))].into(),
    }
}

fn small_model(device: &Device) -> (Act, ActConfig) {
    let config = ActConfig::small();
    (Act::new(&config, device).unwrap(), config)
}

fn observation(config: &ActConfig, device: &Device) -> ActObservation {
    ActObservation {
        state: Some(Tensor::random(
            [1, config.state_dim],
            Distribution::Default,
            device,
        )),
        images: Tensor::random(
            [1, config.n_cameras, 3, 32, 32],
            Distribution::Default,
            device,
        ),
    }
}

fn saved(dir: &Path, device: &Device) -> (Act, ActConfig) {
    let (model, config) = small_model(device);
    checkpoint::save_act(dir, &meta(&config), &model).unwrap();
    (model, config)
}

fn edit_config(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(checkpoint::CONFIG_FILE);
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut json);
    std::fs::write(path, serde_json::to_string(&json).unwrap()).unwrap();
}

#[test]
fn round_trip_gives_identical_outputs() {
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("ckpt");
    let (model, config) = saved(&dir, &device);
    let (loaded, meta_back) =
        checkpoint::load_act(&dir, &device, Some(ActionRepr::RelTRelO)).unwrap();
    assert_eq!(meta_back, meta(&config));
    let obs = observation(&config, &device);
    let a = model
        .forward_inference(obs.clone())
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let b = loaded
        .forward_inference(obs)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(a, b);
    // Saving again over it replaces it and leaves no temporary directories behind.
    checkpoint::save_act(&dir, &meta(&config), &loaded).unwrap();
    let names: Vec<_> = std::fs::read_dir(root.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["ckpt"]);
}

#[test]
fn non_finite_weights_are_refused_naming_the_tensor() {
    use burn_store::ModuleSnapshot;
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    let (mut model, config) = small_model(&device);
    let mut nan = vec![0.5f32; 64 * 3 * 7 * 7];
    nan[7] = f32::NAN;
    let poisoned = burn_store::bridge::from_data(
        burn::tensor::TensorData::new(nan, [64, 3, 7, 7]),
        "backbone.conv1.weight".into(),
        None,
    );
    let applied = model.apply(vec![poisoned], None, None, true);
    assert_eq!(applied.applied, ["backbone.conv1.weight"]);
    checkpoint::save_act(root.path(), &meta(&config), &model).unwrap();
    let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
    assert!(matches!(err, CheckpointError::Weights { .. }), "{err}");
    let message = err.to_string();
    assert!(
        message.contains("NaN") && message.contains("backbone.conv1.weight"),
        "{message}"
    );
}

#[test]
fn truncated_weights_are_an_error() {
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    saved(root.path(), &device);
    let weights = root.path().join(checkpoint::WEIGHTS_FILE);
    let bytes = std::fs::read(&weights).unwrap();
    for keep in [bytes.len() - 1, bytes.len() / 2, 16] {
        std::fs::write(&weights, &bytes[..keep]).unwrap();
        let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
        assert!(
            matches!(err, CheckpointError::Weights { .. }),
            "{keep} bytes: {err}"
        );
    }
}

#[test]
fn wrong_arch_is_an_error() {
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    saved(root.path(), &device);
    edit_config(root.path(), |j| {
        j["arch"] = "diffusion".into();
        j["model"] = serde_json::to_value(DiffusionConfig::small()).unwrap();
        j["normalization"] = serde_json::json!({"state": null, "action": null});
    });
    let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
    assert!(
        matches!(
            err,
            CheckpointError::WrongArch {
                expected: "act",
                found: "diffusion"
            }
        ),
        "{err}"
    );
    // Loading it as what it claims to be fails on the weights, which are ACT's.
    let err = checkpoint::load(root.path(), &device).unwrap_err();
    assert!(matches!(err, CheckpointError::Weights { .. }), "{err}");
    edit_config(root.path(), |j| j["arch"] = "transformer".into());
    assert!(matches!(
        checkpoint::load(root.path(), &device),
        Err(CheckpointError::Json { .. })
    ));
}

#[test]
fn wrong_shapes_are_an_error() {
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    saved(root.path(), &device);
    edit_config(root.path(), |j| j["model"]["dim_feedforward"] = 96.into());
    let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
    let CheckpointError::Weights { message, .. } = &err else {
        panic!("{err}")
    };
    assert!(message.contains("linear1"), "{message}");
    edit_config(root.path(), |j| {
        j["model"]["dim_feedforward"] = 128.into();
        j["model"]["n_encoder_layers"] = 3.into();
    });
    let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
    assert!(matches!(err, CheckpointError::Weights { .. }), "{err}");
    edit_config(root.path(), |j| {
        j["model"]["n_encoder_layers"] = 1.into();
    });
    let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
    assert!(
        matches!(err, CheckpointError::Weights { .. }),
        "partial load passed: {err}"
    );
}

#[test]
fn version_representation_and_stats_are_checked() {
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    saved(root.path(), &device);
    let err =
        checkpoint::load_act(root.path(), &device, Some(ActionRepr::ZeromimicEuler)).unwrap_err();
    assert!(
        matches!(err, CheckpointError::WrongRepresentation { .. }),
        "{err}"
    );
    edit_config(root.path(), |j| j["format_version"] = 2.into());
    let err = checkpoint::load(root.path(), &device).err().unwrap();
    assert!(
        matches!(err.root(), CheckpointError::Version { found: 2 }),
        "{err}"
    );
    assert!(
        err.to_string().contains("config.json"),
        "names the file: {err}"
    );

    let (model, config) = small_model(&device);
    let mut bad = meta(&config);
    bad.normalization.state = Some(FeatureStats::MinMax {
        shape: vec![5],
        min: vec![0.0; 5],
        max: vec![1.0; 5],
    });
    let err = checkpoint::save_act(&root.path().join("bad"), &bad, &model).unwrap_err();
    assert!(matches!(err, CheckpointError::Stats { .. }), "{err}");
    let mut zero_std = meta(&config);
    if let Some(FeatureStats::MeanStd { std, .. }) = &mut zero_std.normalization.state {
        std[0] = 0.0;
    }
    assert!(checkpoint::save_act(&root.path().join("bad2"), &zero_std, &model).is_err());
}

#[test]
fn stats_normalize_and_invert() {
    let stats = FeatureStats::MinMax {
        shape: vec![2],
        min: vec![-1.0, 0.0],
        max: vec![3.0, 10.0],
    };
    let x = [3.0, 0.0, -1.0, 5.0];
    let n = stats.normalize(&x);
    assert_eq!(n, vec![1.0, -1.0, -1.0, 0.0]);
    assert_eq!(stats.denormalize(&n), x.to_vec());
}

#[test]
fn diffusion_round_trip_keeps_every_weight() {
    let device = Device::flex();
    let root = tempfile::tempdir().unwrap();
    let config = DiffusionConfig::small();
    let model = DiffusionPolicy::new(config.clone(), &device).unwrap();
    let meta = CheckpointMeta {
        format_version: checkpoint::FORMAT_VERSION,
        network: NetworkConfig::Diffusion(config),
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization::default(),
        image_size: ImageSize {
            height: 256,
            width: 456,
        },
        metadata: Default::default(),
    };
    checkpoint::save_diffusion(root.path(), &meta, &model).unwrap();
    let (loaded, meta_back) = checkpoint::load(root.path(), &device)
        .unwrap()
        .into_diffusion()
        .unwrap();
    assert_eq!(meta_back, meta);
    let bytes = |m: DiffusionPolicy| m.into_record().into_bytes().unwrap().to_vec();
    assert!(
        bytes(model) == bytes(loaded),
        "weights differ after the round trip"
    );
    let err = checkpoint::load_act(root.path(), &device, None).unwrap_err();
    assert!(
        matches!(
            err,
            CheckpointError::WrongArch {
                expected: "act",
                ..
            }
        ),
        "{err}"
    );
}
