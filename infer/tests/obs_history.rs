//! Batch files with LeRobot Diffusion Policy's observation-history axis `[B, T, ...]`: a
//! one-step policy takes `[B, 1, ...]` as it takes `[B, ...]`, a DP observing two steps is fed
//! both in order, and a `T` other than the policy's `n_obs_steps` is refused naming the file,
//! the key and the expected `T`.

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use burn::tensor::{Device, Tensor};
use zm_core::action::ActionRepr;
use zm_infer::batch_io::write_outputs;
use zm_infer::network::host_tensor;
use zm_infer::predict_file::predict_batch_file;
use zm_infer::{InferError, LoadOptions, Policy};
use zm_model::checkpoint::{
    CheckpointMeta, FORMAT_VERSION, ImageSize, NetworkConfig, Normalization, save_diffusion,
};
use zm_model::diffusion::{DiffusionConfig, DiffusionObservation, DiffusionPolicy};
use zm_model::fill::{noise_values, signed_values, unit_values};
use zm_model::lerobot::{RawTensor, read_safetensors};

type Tensors = BTreeMap<String, RawTensor>;

fn write(path: &Path, tensors: &Tensors) {
    let list: Vec<(&str, Vec<usize>, Vec<f32>)> = tensors
        .iter()
        .map(|(k, t)| (k.as_str(), t.shape.clone(), t.values.clone()))
        .collect();
    write_outputs(path, &list).expect("write batch");
}

/// `tensors` with every observation key given a history axis of `t` copies of its one step.
fn with_history(tensors: &Tensors, t: usize) -> Tensors {
    tensors
        .iter()
        .map(|(key, raw)| {
            if !key.starts_with("observation.") {
                return (key.clone(), raw.clone());
            }
            let b = raw.shape[0];
            let per_item = raw.values.len() / b;
            let values = raw
                .values
                .chunks(per_item)
                .flat_map(|item| item.repeat(t))
                .collect();
            let shape = [&raw.shape[..1], &[t], &raw.shape[1..]].concat();
            (key.clone(), RawTensor { shape, values })
        })
        .collect()
}

#[test]
fn act_takes_a_one_step_history_axis_and_refuses_two() {
    let tmp = tempfile::tempdir().unwrap();
    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint("act_small", &lerobot);
    let flat = tmp.path().join("flat.safetensors");
    common::write_formula_inputs(&common::expected("act_small"), None, &flat);
    let tensors = read_safetensors(&flat).unwrap();

    let one = tmp.path().join("t1.safetensors");
    write(&one, &with_history(&tensors, 1));
    let out = tmp.path().join("out.safetensors");
    let a = predict_batch_file(
        &lerobot,
        &flat,
        &out,
        0,
        false,
        &burn::tensor::Device::flex(),
    )
    .expect("[B, 3, H, W]");
    let b = predict_batch_file(
        &lerobot,
        &one,
        &out,
        0,
        false,
        &burn::tensor::Device::flex(),
    )
    .expect("[B, 1, 3, H, W]");
    assert_eq!(a, b, "the history axis of one step changes nothing");

    let two = tmp.path().join("t2.safetensors");
    write(&two, &with_history(&tensors, 2));
    let err = predict_batch_file(
        &lerobot,
        &two,
        &out,
        0,
        false,
        &burn::tensor::Device::flex(),
    )
    .unwrap_err();
    let InferError::Batch { path, source } = &err else {
        panic!("not a batch error: {err}");
    };
    assert_eq!(path, &two);
    assert!(
        matches!(
            **source,
            InferError::ObservationSteps {
                steps: 2,
                expected: 1,
                ..
            }
        ),
        "{err}"
    );
    let text = err.to_string();
    for part in [
        "t2.safetensors",
        "observation.images.current",
        "n_obs_steps = 1",
    ] {
        assert!(text.contains(part), "`{part}` not in: {text}");
    }

    // The command line: `[B, 1, 3, H, W]` is no longer "expected 4 dimensions".
    let run = |inputs: &Path| {
        Command::new(env!("CARGO_BIN_EXE_zm-infer"))
            .args(["predict", "--checkpoint"])
            .arg(&lerobot)
            .arg("--inputs")
            .arg(inputs)
            .arg("--output")
            .arg(&out)
            .output()
            .expect("run zm-infer")
    };
    let ok = run(&one);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let refused = run(&two);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(
        stderr.contains("n_obs_steps = 1") && stderr.contains("t2.safetensors"),
        "{stderr}"
    );
}

/// A DP observing two steps, saved as a project checkpoint.
fn two_step_dp(dir: &Path) -> DiffusionPolicy {
    let config = DiffusionConfig {
        image_shape: [3, 32, 48],
        n_obs_steps: 2,
        num_inference_steps: Some(2),
        ..DiffusionConfig::small()
    };
    let model = DiffusionPolicy::new(config.clone(), &Device::flex()).unwrap();
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        network: NetworkConfig::Diffusion(config),
        action_representation: ActionRepr::RelTRelO,
        normalization: Normalization::default(),
        image_size: ImageSize {
            height: 32,
            width: 48,
        },
        metadata: Default::default(),
    };
    save_diffusion(dir, &meta, &model).unwrap();
    model
}

#[test]
fn diffusion_is_fed_its_whole_observation_history() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("dp");
    let model = two_step_dp(&dir);
    let (b, t, h, w) = (1, 2, 32, 48);
    let image = |key: &str| RawTensor {
        shape: vec![b, t, 3, h, w],
        values: unit_values(key, b * t * 3 * h * w),
    };
    let mut tensors = Tensors::new();
    tensors.insert(
        "observation.state".into(),
        RawTensor {
            shape: vec![b, t, 6],
            values: signed_values("state", b * t * 6),
        },
    );
    for cam in ["current", "goal"] {
        let key = format!("observation.images.{cam}");
        tensors.insert(key.clone(), image(&key));
    }
    let noise = noise_values("noise", b * 16 * 6);
    tensors.insert(
        "noise".into(),
        RawTensor {
            shape: vec![b, 16, 6],
            values: noise.clone(),
        },
    );
    let inputs = tmp.path().join("in.safetensors");
    write(&inputs, &tensors);
    let out = tmp.path().join("out.safetensors");
    let got = predict_batch_file(&dir, &inputs, &out, 0, false, &burn::tensor::Device::flex())
        .expect("[B, 2, ...] batch");
    assert_eq!(got.shape, [b, 16, 6]);

    // The model called directly: steps oldest first, cameras stacked after the step axis.
    let device = Device::flex();
    let cameras: Vec<Tensor<5>> = ["current", "goal"]
        .iter()
        .map(|cam| {
            let raw = &tensors[&format!("observation.images.{cam}")];
            host_tensor(raw.values.clone(), [b, t, 3, h, w], &device)
        })
        .collect();
    let observation = DiffusionObservation {
        state: host_tensor(
            tensors["observation.state"].values.clone(),
            [b, t, 6],
            &device,
        ),
        images: Tensor::stack(cameras, 2),
    };
    let cond = model.global_conditioning(&observation, &[]);
    let want = model
        .conditional_sample(cond, host_tensor(noise, [b, 16, 6], &device))
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(got.values, want);

    // Both steps count: the same frames in the other order give another sample.
    let mut swapped = tensors.clone();
    for (key, raw) in swapped.iter_mut() {
        if key.starts_with("observation.") {
            // B = 1: the two halves are the two steps.
            let half = raw.values.len() / 2;
            raw.values.rotate_left(half);
        }
    }
    let swapped_file = tmp.path().join("swapped.safetensors");
    write(&swapped_file, &swapped);
    let other = predict_batch_file(
        &dir,
        &swapped_file,
        &out,
        0,
        false,
        &burn::tensor::Device::flex(),
    )
    .unwrap();
    assert_ne!(other.values, got.values);

    // One step, or three, is not the history this policy conditions on.
    for (steps, name) in [(1, "one"), (3, "three")] {
        let mut wrong = Tensors::new();
        for (key, raw) in &tensors {
            let raw = if key.starts_with("observation.") {
                let per_step = raw.values.len() / t;
                let values = raw.values[..per_step].repeat(steps);
                let shape = if steps == 1 {
                    [&raw.shape[..1], &raw.shape[2..]].concat()
                } else {
                    [&raw.shape[..1], &[steps], &raw.shape[2..]].concat()
                };
                RawTensor { shape, values }
            } else {
                raw.clone()
            };
            wrong.insert(key.clone(), raw);
        }
        let file = tmp.path().join(format!("{name}.safetensors"));
        write(&file, &wrong);
        let err = predict_batch_file(&dir, &file, &out, 0, false, &burn::tensor::Device::flex())
            .unwrap_err();
        let InferError::Batch { source, .. } = &err else {
            panic!("{err}");
        };
        assert!(
            matches!(
                **source,
                InferError::ObservationSteps { steps: s, expected: 2, .. } if s == steps
            ),
            "{err}"
        );
        assert!(err.to_string().contains("[B, 2, 3, H, W]"), "{err}");
    }

    // The image API has one frame: it is repeated over the history, as LeRobot's observation
    // queue is at an episode's start.
    let policy = Policy::load_with(&dir, &LoadOptions::default()).unwrap();
    let frame = image::RgbImage::from_fn(48, 32, |x, y| image::Rgb([x as u8 * 5, y as u8 * 7, 90]));
    let pose = zm_core::pose::Pose::from_parts(
        nalgebra::Translation3::new(0.05, -0.02, 0.45),
        nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    );
    let chunk = policy.predict(&frame, &frame, &pose).expect("predict");
    assert_eq!(chunk.poses.len(), 10);
}
