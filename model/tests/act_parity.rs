//! ACT parity with the PyTorch peer (LeRobot 0.4.4), through the real LeRobot import path.
//!
//! The fixture (`tests/fixtures/act_<size>/`, written by `tests/parity/make_fixtures.py`) holds
//! the peer's config, its state-dict key list and its outputs. Here the checkpoint is rebuilt
//! from the shared fill formula, imported with `zm_model::lerobot::act::load_act`, run on the
//! formula inputs, and compared: eval-mode actions (z = 0), the intermediates, the training path
//! (CVAE latent distribution and actions with injected noise) and the loss.
//!
//! Both sizes run in CI: `small` (torch_ref.py --small) in ~5 s and `full` (the ZeroMimic size,
//! 51.6 M parameters, batch 2 of 256×456 image pairs) in ~8 s of a debug-profile test; `full`
//! writes a ~200 MB temporary checkpoint.

use std::path::{Path, PathBuf};

use burn::tensor::{Bool, Device, Tensor, TensorData};
use zm_model::act::position::sinusoid_1d;
use zm_model::act::{ActConfig, ActObservation, act_loss};
use zm_model::fill::max_abs_diff;
use zm_model::lerobot::act::load_act;
use zm_test_support::parity::{self, Checksum, Expected, KeyEntry};

const TOLERANCE: f32 = 1e-4;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The buffers the peer computes itself, recomputed by our code.
fn recompute(entry: &KeyEntry) -> Option<Vec<f32>> {
    match (entry.key.as_str(), &entry.shape[..]) {
        ("model.vae_encoder_pos_enc", &[1, n, d]) => Some(sinusoid_1d(n, d)),
        _ => None,
    }
}

fn tensor<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn meta_usize(expected: &Expected, key: &str) -> usize {
    expected.meta[key]
        .as_u64()
        .unwrap_or_else(|| panic!("meta.{key}")) as usize
}

fn observation(
    config: &ActConfig,
    b: usize,
    h: usize,
    w: usize,
    device: &Device,
) -> ActObservation {
    let image = |key: &str| {
        tensor(
            zm_model::fill::unit_values(key, b * 3 * h * w),
            [b, 3, h, w],
            device,
        )
    };
    let images = Tensor::stack(
        vec![
            image("input.observation.images.current"),
            image("input.observation.images.goal"),
        ],
        1,
    );
    let state = tensor(
        zm_model::fill::signed_values("input.observation.state", b * config.state_dim),
        [b, config.state_dim],
        device,
    );
    ActObservation {
        state: Some(state),
        images,
    }
}

/// Compare one output, print its max-abs difference, return it.
fn check(expected: &Expected, name: &str, got: Vec<f32>, shape: &[usize]) -> f32 {
    let want = &expected.outputs[name];
    assert_eq!(want.shape, shape, "{name}: shape");
    let diff = max_abs_diff(&got, &want.values);
    let scale = want.values.iter().fold(0f32, |m, v| m.max(v.abs()));
    eprintln!("{name}: max-abs diff {diff:.3e} (peer max |x| {scale:.3})");
    diff
}

fn values<const D: usize>(t: Tensor<D>) -> (Vec<f32>, Vec<usize>) {
    let dims = t.dims().to_vec();
    (t.into_data().try_into_vec::<f32>().expect("f32"), dims)
}

fn run_parity(name: &str) {
    let fx = fixture(name);
    let expected = parity::read_expected(&fx).expect("expected.json");
    for entry in parity::read_keys(&fx)
        .expect("keys.json")
        .iter()
        .filter(|e| !e.filled)
    {
        let (Some(ours), Some(peer)) = (recompute(entry), &entry.checksum) else {
            assert!(
                entry.checksum.is_none(),
                "{}: peer buffer we do not recompute",
                entry.key
            );
            continue;
        };
        let diff = Checksum::of(&ours).max_abs_diff(peer, ours.len());
        assert!(
            diff < 1e-6,
            "{}: recomputed buffer differs from the peer's by {diff}",
            entry.key
        );
    }
    let dir = tempfile::tempdir().expect("tempdir");
    parity::write_lerobot_checkpoint(&fx, dir.path(), &recompute).expect("checkpoint");
    let device = Device::flex();
    let imported = load_act(dir.path(), &device).expect("import");
    let (model, config) = (imported.model, imported.config);
    assert_eq!(
        imported.camera_keys,
        ["observation.images.current", "observation.images.goal"]
    );

    let b = meta_usize(&expected, "batch");
    let hw = &expected.meta["image_hw"];
    let (h, w) = (
        hw[0].as_u64().unwrap() as usize,
        hw[1].as_u64().unwrap() as usize,
    );
    let obs = observation(&config, b, h, w, &device);
    model.check_observation(&obs).expect("observation fits");
    let mut worst = 0f32;

    let (got, shape) = values(model.forward_inference(obs.clone()));
    worst = worst.max(check(&expected, "action", got, &shape));

    let current = obs.images.clone().slice([0..b, 0..1]).reshape([b, 3, h, w]);
    let feats = model.backbone.forward(current);
    let (got, shape) = values(feats.slice([0..b, 0..4]));
    worst = worst.max(check(&expected, "backbone_current_slice", got, &shape));
    let latent = Tensor::zeros([b, config.latent_dim], &device);
    let (memory, _) = model.encode(obs.clone(), latent);
    let (got, shape) = values(memory.slice([0..b, 0..4, 0..64]));
    worst = worst.max(check(&expected, "encoder_out_slice", got, &shape));

    let chunk = config.chunk_size;
    let actions = tensor(
        zm_model::fill::signed_values("input.action", b * chunk * 6),
        [b, chunk, 6],
        &device,
    );
    let pad_tail = meta_usize(&expected, "pad_tail");
    let pad: Vec<bool> = (0..b * chunk)
        .map(|i| i / chunk == b - 1 && i % chunk >= chunk - pad_tail)
        .collect();
    let is_pad = Tensor::<2, Bool>::from_bool(TensorData::new(pad, [b, chunk]), &device);
    let eps = tensor(
        zm_model::fill::noise_values("input.latent_noise", b * config.latent_dim),
        [b, config.latent_dim],
        &device,
    );
    let out = model.forward_train(obs, actions.clone(), is_pad.clone(), eps);
    let latent = out.latent.expect("CVAE output");
    for (key, t) in [
        ("mu", latent.mu.clone()),
        ("log_sigma_x2", latent.log_sigma_x2.clone()),
    ] {
        let (got, shape) = values(t);
        worst = worst.max(check(&expected, key, got, &shape));
    }
    let (got, shape) = values(out.actions.clone());
    worst = worst.max(check(&expected, "train_action", got, &shape));

    let loss = act_loss(
        out.actions,
        actions,
        is_pad,
        Some(&latent),
        config.kl_weight,
    );
    let kld = loss.kld.expect("kld");
    for (key, t) in [
        ("loss", loss.total),
        ("l1_loss", loss.l1),
        ("kld_loss", kld),
    ] {
        let got = t.into_scalar::<f32>();
        let want = expected.scalars[key] as f32;
        let diff = (got - want).abs() / want.abs().max(1.0);
        eprintln!("{key}: {got} vs peer {want} (relative diff {diff:.3e})");
        worst = worst.max(diff);
    }
    eprintln!("{name}: worst difference {worst:.3e}");
    assert!(
        worst <= TOLERANCE,
        "{name}: parity off by {worst:.3e} > {TOLERANCE:e}"
    );
}

#[test]
fn act_small_matches_lerobot() {
    run_parity("act_small");
}

#[test]
fn act_full_matches_lerobot() {
    run_parity("act_full");
}

/// A real `save_pretrained` export of the peer (random init, not the formula):
/// `python /work/shared/ref/torch_ref.py act [--small] --export DIR --no-time`, then
/// `ZM_LEROBOT_ACT_EXPORT=DIR cargo test -p zm-model --test integration act_parity -- --ignored --nocapture`.
#[test]
#[ignore = "needs a torch_ref.py export; set ZM_LEROBOT_ACT_EXPORT"]
fn act_export_from_torch_ref_matches() {
    let Some(dir) = std::env::var_os("ZM_LEROBOT_ACT_EXPORT") else {
        eprintln!("skipped: ZM_LEROBOT_ACT_EXPORT not set");
        return;
    };
    let dir = PathBuf::from(dir);
    let device = Device::flex();
    let imported = load_act(&dir, &device).expect("import");
    let io =
        zm_model::lerobot::read_safetensors(&dir.join("io.safetensors")).expect("io.safetensors");
    let t4 = |key: &str| {
        let raw = &io[key];
        let s = &raw.shape;
        tensor(raw.values.clone(), [s[0], s[1], s[2], s[3]], &device)
    };
    let images = Tensor::stack(
        vec![
            t4("observation.images.current"),
            t4("observation.images.goal"),
        ],
        1,
    );
    let state = &io["observation.state"];
    let state = tensor(
        state.values.clone(),
        [state.shape[0], state.shape[1]],
        &device,
    );
    let obs = ActObservation {
        state: Some(state),
        images,
    };
    let got = imported
        .model
        .forward_inference(obs)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let diff = max_abs_diff(&got, &io["action"].values);
    eprintln!("torch_ref export: max-abs diff {diff:.3e}");
    assert!(diff <= TOLERANCE, "{diff}");
}
