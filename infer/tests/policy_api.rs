//! `Policy::load` + `predict`: the pipeline is training's (checked against a hand-assembled
//! reference), either checkpoint format loads, and bad input gets a typed error.

use crate::common;

use std::path::Path;

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use image::{Rgb, RgbImage};
use nalgebra::{Translation3, UnitQuaternion};
use zm_core::action::ActionRepr;
use zm_core::pose::Pose;
use zm_infer::{Arch, CheckpointFormat, InferError, LoadOptions, Policy, ResizeRule};
use zm_model::act::{Act, ActConfig, ActObservation};
use zm_model::checkpoint::{
    CheckpointMeta, FORMAT_VERSION, FeatureStats, ImageSize, NetworkConfig, Normalization,
    save_act, save_diffusion,
};
use zm_model::diffusion::{DiffusionConfig, DiffusionPolicy};
use zm_model::resnet::imagenet_normalize;

const W: u32 = 96;
const H: u32 = 64;

fn pose() -> Pose {
    Pose::from_parts(
        Translation3::new(0.05, -0.02, 0.45),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    )
}

fn frame(seed: u32) -> RgbImage {
    RgbImage::from_fn(W, H, |x, y| {
        Rgb([
            ((x * 3 + seed * 11) % 256) as u8,
            ((y * 5 + x) % 256) as u8,
            ((x * y + seed) % 256) as u8,
        ])
    })
}

fn act_stats(chunk: usize) -> Normalization {
    Normalization {
        state: Some(FeatureStats::MeanStd {
            shape: vec![6],
            mean: vec![0.02, -0.01, 0.5, 0.1, -0.1, 0.9],
            std: vec![0.1, 0.08, 0.2, 0.5, 0.4, 0.6],
        }),
        action: Some(FeatureStats::MeanStd {
            shape: vec![chunk, 6],
            mean: (0..chunk * 6).map(|i| 0.001 * i as f64).collect(),
            std: (0..chunk * 6).map(|i| 0.01 + 0.002 * i as f64).collect(),
        }),
    }
}

fn meta(network: NetworkConfig, repr: ActionRepr, normalization: Normalization) -> CheckpointMeta {
    CheckpointMeta {
        format_version: FORMAT_VERSION,
        network,
        action_representation: repr,
        normalization,
        image_size: ImageSize {
            height: H as usize,
            width: W as usize,
        },
        metadata: Default::default(),
    }
}

fn small_act(dir: &Path, repr: ActionRepr) -> Act {
    let config = ActConfig::small();
    let model = Act::new(&config, &Device::flex()).expect("ACT");
    let m = meta(NetworkConfig::Act(config), repr, act_stats(10));
    save_act(dir, &m, &model).expect("save");
    model
}

/// Training's pipeline assembled by hand from the model crate's pieces.
fn reference_chunk(
    model: &Act,
    repr: ActionRepr,
    current: &RgbImage,
    goal: &RgbImage,
) -> Vec<Pose> {
    let device = Device::flex();
    let stats = act_stats(10);
    let mut pixels = Vec::new();
    for img in [current, goal] {
        for c in 0..3 {
            pixels.extend(img.pixels().map(|p| f32::from(p.0[c]) / 255.0));
        }
    }
    let images = Tensor::<4>::from_data(
        TensorData::new(pixels, [2, 3, H as usize, W as usize]),
        &device,
    );
    let images = imagenet_normalize(images).reshape([1, 2, 3, H as usize, W as usize]);
    let state = stats.state.unwrap().normalize(&repr.state(&pose()));
    let state: Vec<f32> = state.iter().map(|&v| v as f32).collect();
    let state = Tensor::<2>::from_data(TensorData::new(state, [1, 6]), &device);
    let out = model.forward_inference(ActObservation {
        state: Some(state),
        images,
    });
    let out: Vec<f64> = out
        .into_data()
        .try_into_vec::<f32>()
        .unwrap()
        .iter()
        .map(|&v| f64::from(v))
        .collect();
    let actions = stats.action.unwrap().denormalize(&out);
    let actions: Vec<[f64; 6]> = actions
        .chunks_exact(6)
        .map(|a| std::array::from_fn(|i| a[i]))
        .collect();
    repr.decode_chunk(&pose(), &actions)
}

fn assert_poses_close(a: &[Pose], b: &[Pose], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (p, q) in a.iter().zip(b) {
        let dp = (p.translation.vector - q.translation.vector).norm();
        let dr = p.rotation.angle_to(&q.rotation);
        assert!(dp < tol && dr < tol, "Δp {dp:e}, ΔR {dr:e}");
    }
}

#[test]
fn act_predict_is_trainings_pipeline() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let repr = ActionRepr::RelTRelO;
    let model = small_act(&dir, repr);
    let policy = Policy::load(&dir).expect("load");
    assert_eq!(policy.info().arch, Arch::Act);
    assert_eq!(policy.info().format, CheckpointFormat::Project);
    assert_eq!(policy.info().chunk_len, 10);
    let (current, goal) = (frame(1), frame(2));
    let chunk = policy.predict(&current, &goal, &pose()).expect("predict");
    assert_eq!(chunk.poses.len(), 10);
    assert_eq!(chunk.representation, repr);
    assert!(chunk.ensembled.is_none());
    let want = reference_chunk(&model, repr, &current, &goal);
    assert_poses_close(&chunk.poses, &want, 1e-5);
    // The goal image matters (the two cameras are not swapped or dropped).
    let other = policy.predict(&current, &frame(7), &pose()).unwrap();
    assert_ne!(other.actions, chunk.actions);
}

#[test]
fn policy_is_shared_across_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Policy>();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    small_act(&dir, ActionRepr::RelTRelO);
    let policy = Policy::load(&dir).unwrap();
    let (current, goal) = (frame(1), frame(2));
    let chunks: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|_| s.spawn(|| policy.predict(&current, &goal, &pose()).unwrap()))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_poses_close(&chunks[0].poses, &chunks[1].poses, 1e-9);
}

#[test]
fn temporal_ensembling_option() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    small_act(&dir, ActionRepr::RelTRelO);
    let options = LoadOptions {
        temporal_ensemble_coeff: Some(0.01),
        ..LoadOptions::default()
    };
    let policy = Policy::load_with(&dir, &options).unwrap();
    let first = policy.predict(&frame(1), &frame(2), &pose()).unwrap();
    assert_poses_close(&[first.ensembled.unwrap()], &first.poses[..1], 1e-12);
    // Second step: the executed pose averages the first chunk's step 1 with the new step 0.
    let second = policy.predict(&frame(3), &frame(2), &pose()).unwrap();
    let e = second.ensembled.unwrap();
    let (w0, w1) = (1.0, (-0.01f64).exp());
    let want = (first.poses[1].translation.vector * w0 + second.poses[0].translation.vector * w1)
        / (w0 + w1);
    assert!((e.translation.vector - want).norm() < 1e-9);
    policy.reset();
    let again = policy.predict(&frame(3), &frame(2), &pose()).unwrap();
    assert_poses_close(&[again.ensembled.unwrap()], &again.poses[..1], 1e-12);
}

#[test]
fn diffusion_predict_keeps_the_executed_steps() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("dp");
    let config = DiffusionConfig {
        image_shape: [3, H as usize, W as usize],
        num_inference_steps: Some(4),
        ..DiffusionConfig::small()
    };
    let model = DiffusionPolicy::new(config.clone(), &Device::flex()).unwrap();
    let stats = Normalization {
        state: Some(FeatureStats::MinMax {
            shape: vec![6],
            min: vec![-0.3, -0.3, 0.1, -3.2, -3.2, -3.2],
            max: vec![0.3, 0.3, 1.0, 3.2, 3.2, 3.2],
        }),
        action: Some(FeatureStats::MinMax {
            shape: vec![6],
            min: vec![-0.1, -0.1, -0.1, -0.5, -0.5, -0.5],
            max: vec![0.1, 0.1, 0.1, 0.5, 0.5, 0.5],
        }),
    };
    let m = meta(
        NetworkConfig::Diffusion(config),
        ActionRepr::RelTRelO,
        stats,
    );
    save_diffusion(&dir, &m, &model).unwrap();
    let policy = Policy::load(&dir).unwrap();
    assert_eq!(policy.info().arch, Arch::Diffusion);
    let a = policy.predict(&frame(1), &frame(2), &pose()).unwrap();
    assert_eq!(a.poses.len(), 10, "n_action_steps of the 16-step horizon");
    // Clipped DDIM output in [-1, 1] denormalizes inside the action range.
    assert!(
        a.actions
            .iter()
            .all(|x| x[0].abs() <= 0.1 + 1e-9 && x[3].abs() <= 0.5 + 1e-9)
    );
    // A fixed seed: deterministic.
    let b = policy.predict(&frame(1), &frame(2), &pose()).unwrap();
    assert_eq!(a.actions, b.actions);
    let err = Policy::load_with(
        &dir,
        &LoadOptions {
            expect_arch: Some(Arch::Act),
            ..LoadOptions::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            InferError::WrongArch {
                expected: "act",
                found: "diffusion"
            }
        ),
        "{err}"
    );
}

#[test]
fn bad_inputs_get_typed_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    small_act(&dir, ActionRepr::RelTRelO);
    let policy = Policy::load(&dir).unwrap();
    let (current, goal) = (frame(1), frame(2));

    let mut nan = pose();
    nan.translation.vector.x = f64::NAN;
    let err = policy.predict(&current, &goal, &nan).unwrap_err();
    assert!(matches!(err, InferError::InvalidPose(_)), "{err}");

    let gray = RgbImage::from_fn(W, H, |x, _| Rgb([x as u8; 3]));
    let err = policy.predict(&current, &gray, &pose()).unwrap_err();
    assert!(
        matches!(&err, InferError::Image { name, .. } if name == "goal"),
        "{err}"
    );

    // Twice the trained size, same aspect: resized and accepted.
    let big = image::imageops::resize(
        &current,
        2 * W,
        2 * H,
        image::imageops::FilterType::Triangle,
    );
    assert!(policy.predict(&big, &goal, &pose()).is_ok());
    // Another aspect ratio: refused.
    let square = RgbImage::from_fn(64, 64, |x, y| Rgb([x as u8, y as u8, 9]));
    let err = policy.predict(&square, &goal, &pose()).unwrap_err();
    assert!(
        matches!(&err, InferError::Image { name, .. } if name == "current"),
        "{err}"
    );
    // Exact rule: any other size refused.
    let exact = Policy::load_with(
        &dir,
        &LoadOptions {
            resize: ResizeRule::Exact,
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert!(exact.predict(&big, &goal, &pose()).is_err());

    // The checkpoint's own representation, named: fine. Another: refused.
    let agreeing = LoadOptions {
        representation: Some(ActionRepr::RelTRelO),
        ..LoadOptions::default()
    };
    assert!(Policy::load_with(&dir, &agreeing).is_ok());
    let err = Policy::load_with(
        &dir,
        &LoadOptions {
            representation: Some(ActionRepr::ZeromimicEuler),
            ..LoadOptions::default()
        },
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("zeromimic") || err.to_string().contains("Zeromimic"),
        "{err}"
    );
}

#[test]
fn truncated_weights_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    small_act(&dir, ActionRepr::RelTRelO);
    let weights = dir.join("model.bpk");
    let bytes = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &bytes[..bytes.len() / 2]).unwrap();
    let err = Policy::load(&dir).unwrap_err();
    assert!(matches!(err, InferError::Checkpoint(_)), "{err}");

    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint("act_small", &lerobot);
    let st = lerobot.join("model.safetensors");
    let bytes = std::fs::read(&st).unwrap();
    std::fs::write(&st, &bytes[..bytes.len() - 1000]).unwrap();
    let err = Policy::load(&lerobot).unwrap_err();
    assert!(matches!(err, InferError::Lerobot(_)), "{err}");

    let err = Policy::load(tmp.path()).unwrap_err();
    assert!(matches!(err, InferError::NotACheckpoint { .. }), "{err}");
}

#[test]
fn a_non_finite_chunk_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let config = ActConfig::small();
    let device = Device::flex();
    let mut model = Act::new(&config, &device).unwrap();
    let m = meta(
        NetworkConfig::Act(config),
        ActionRepr::RelTRelO,
        act_stats(10),
    );
    // NaN weights are refused at load, naming the tensor.
    let bias = |v: f32| Some(Param::from_tensor(Tensor::<1>::full([6], v, &device)));
    model.action_head.bias = bias(f32::NAN);
    save_act(&dir, &m, &model).unwrap();
    let err = Policy::load(&dir).unwrap_err();
    assert!(err.to_string().contains("action_head.bias"), "{err}");
    // Finite weights whose output overflows load, and the chunk is refused.
    model.action_head.bias = bias(f32::MAX);
    let weight = model.action_head.weight.val().ones_like() * f32::MAX;
    model.action_head.weight = Param::from_tensor(weight);
    save_act(&dir, &m, &model).unwrap();
    let policy = Policy::load(&dir).unwrap();
    let err = policy.predict(&frame(1), &frame(2), &pose()).unwrap_err();
    assert!(
        matches!(err, InferError::NonFiniteOutput { step: 0, .. }),
        "{err}"
    );
}

/// A LeRobot export: statistics from its normalizer file; with ImageNet image statistics and the
/// same state/action statistics it must predict what the same weights in the project format do.
#[test]
fn lerobot_checkpoint_with_its_normalizer_file() {
    let tmp = tempfile::tempdir().unwrap();
    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint("act_small", &lerobot);
    // LeRobot checkpoints do not record their representation.
    let options = LoadOptions {
        representation: Some(ActionRepr::RelTRelO),
        ..LoadOptions::default()
    };
    let err = Policy::load_with(&lerobot, &options).unwrap_err();
    assert!(matches!(err, InferError::MissingStats { .. }), "{err}");

    let stats = act_stats(10);
    let (
        Some(FeatureStats::MeanStd {
            mean: sm, std: ss, ..
        }),
        _,
    ) = (&stats.state, &stats.action)
    else {
        unreachable!()
    };
    let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let action_mean = vec![0.01f32, 0.0, -0.01, 0.1, 0.0, -0.1];
    let action_std = vec![0.02f32, 0.03, 0.02, 0.2, 0.1, 0.3];
    let imagenet_mean = zm_model::resnet::IMAGENET_MEAN.to_vec();
    let imagenet_std = zm_model::resnet::IMAGENET_STD.to_vec();
    let mut tensors = vec![
        ("observation.state.mean".to_owned(), vec![6], f(sm)),
        ("observation.state.std".to_owned(), vec![6], f(ss)),
        ("action.mean".to_owned(), vec![6], action_mean.clone()),
        ("action.std".to_owned(), vec![6], action_std.clone()),
    ];
    for cam in ["current", "goal"] {
        let key = format!("observation.images.{cam}");
        tensors.push((format!("{key}.mean"), vec![3, 1, 1], imagenet_mean.clone()));
        tensors.push((format!("{key}.std"), vec![3, 1, 1], imagenet_std.clone()));
    }
    zm_infer::batch_io::write_outputs(
        &lerobot.join("policy_preprocessor_step_3_normalizer_processor.safetensors"),
        &tensors,
    )
    .unwrap();
    let from_lerobot = Policy::load_with(&lerobot, &options).expect("LeRobot load");
    assert_eq!(from_lerobot.info().format, CheckpointFormat::Lerobot);
    assert_eq!(from_lerobot.info().image_size, (456, 256));

    // The same weights and statistics as a project checkpoint.
    let loaded = zm_infer::checkpoint::load_network(&lerobot, &Device::flex()).unwrap();
    let zm_infer::Network::Act(model) = loaded.network else {
        unreachable!()
    };
    let project = tmp.path().join("project");
    let mut m = meta(
        NetworkConfig::Act(model.config().clone()),
        ActionRepr::default(),
        Normalization {
            state: stats.state.clone(),
            action: Some(FeatureStats::MeanStd {
                shape: vec![6],
                mean: action_mean.iter().map(|&v| f64::from(v)).collect(),
                std: action_std.iter().map(|&v| f64::from(v)).collect(),
            }),
        },
    );
    m.image_size = ImageSize {
        height: 256,
        width: 456,
    };
    save_act(&project, &m, &model).unwrap();
    let from_project = Policy::load(&project).unwrap();

    let big = |seed| {
        image::imageops::resize(
            &frame(seed),
            456,
            256,
            image::imageops::FilterType::Triangle,
        )
    };
    let (current, goal) = (big(1), big(2));
    let a = from_lerobot.predict(&current, &goal, &pose()).unwrap();
    let b = from_project.predict(&current, &goal, &pose()).unwrap();
    assert_poses_close(&a.poses, &b.poses, 1e-5);
}
