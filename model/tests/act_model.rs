//! ACT network behaviour: shapes, gradient flow, the loss on a hand-computed example, and
//! deterministic z = 0 inference.

use std::collections::BTreeMap;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Bool, Device, Distribution, Gradients, Tensor, TensorData};
use zm_model::act::{
    Act, ActConfig, ActObservation, FeedForwardActivation, LatentParams, act_loss,
};

fn observation(config: &ActConfig, b: usize, hw: [usize; 2], device: &Device) -> ActObservation {
    let images = Tensor::random(
        [b, config.n_cameras, 3, hw[0], hw[1]],
        Distribution::Default,
        device,
    );
    let state = config.has_state().then(|| {
        Tensor::random(
            [b, config.state_dim],
            Distribution::Normal(0.0, 1.0),
            device,
        )
    });
    ActObservation { state, images }
}

fn no_pad(b: usize, t: usize, device: &Device) -> Tensor<2, Bool> {
    Tensor::from_bool(TensorData::new(vec![false; b * t], [b, t]), device)
}

#[test]
fn output_shapes_follow_the_config() {
    let device = Device::flex();
    let variants = [
        ActConfig::small(),
        ActConfig {
            state_dim: 0,
            n_cameras: 1,
            use_vae: false,
            pre_norm: true,
            feedforward_activation: FeedForwardActivation::Gelu,
            n_decoder_layers: 2,
            chunk_size: 4,
            action_dim: 7,
            ..ActConfig::small()
        },
    ];
    for config in variants {
        let model = Act::new(&config, &device).unwrap();
        let obs = observation(&config, 2, [64, 96], &device);
        model.check_observation(&obs).unwrap();
        let out = model.forward_inference(obs.clone());
        assert_eq!(out.dims(), [2, config.chunk_size, config.action_dim]);
        let (memory, pos) =
            model.encode(obs.clone(), Tensor::zeros([2, config.latent_dim], &device));
        let tokens = config.n_1d_tokens() + config.n_cameras * 2 * 3;
        assert_eq!(memory.dims(), [2, tokens, config.dim_model]);
        assert_eq!(pos.dims(), [1, tokens, config.dim_model]);
        let actions = Tensor::random(
            [2, config.chunk_size, config.action_dim],
            Distribution::Default,
            &device,
        );
        let eps = Tensor::random(
            [2, config.latent_dim],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let train = model.forward_train(obs, actions, no_pad(2, config.chunk_size, &device), eps);
        assert_eq!(
            train.actions.dims(),
            [2, config.chunk_size, config.action_dim]
        );
        match (&train.latent, config.use_vae) {
            (Some(l), true) => assert_eq!(l.mu.dims(), [2, config.latent_dim]),
            (None, false) => {}
            _ => panic!("latent present iff use_vae"),
        }
    }
}

#[test]
fn mismatched_observations_are_reported() {
    let device = Device::flex();
    let config = ActConfig::small();
    let model = Act::new(&config, &device).unwrap();
    let mut obs = observation(&config, 1, [32, 32], &device);
    obs.state = None;
    assert!(model.check_observation(&obs).is_err());
    let wrong_cams = observation(
        &ActConfig {
            n_cameras: 3,
            ..config.clone()
        },
        1,
        [32, 32],
        &device,
    );
    assert!(model.check_observation(&wrong_cams).is_err());
}

/// Collects `path → max |grad|` (or `None` without a gradient) for every float parameter.
struct GradProbe<'a> {
    grads: &'a Gradients,
    path: Vec<String>,
    found: BTreeMap<String, Option<f32>>,
}

impl ModuleVisitor for GradProbe<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_owned());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let grad = param
            .val()
            .grad(self.grads)
            .map(|g| g.abs().max().into_scalar::<f32>());
        self.found.insert(self.path.join("."), grad);
    }
}

/// Parameters that cannot receive a gradient, and why:
/// - FrozenBN statistics and affine: frozen by design (no gradient at all);
/// - the first decoder layer's self-attention q/k projections and v weight: its input is all
///   zeros, so every value is the v bias and the output does not depend on the attention
///   weights (q, k) or on the v weight (multiplied by a zero input);
/// - at initialization only, that same self-attention's `out_proj.weight` and the `norm1.gamma`
///   after it: the attention biases start at zero (as in PyTorch), so `out_proj` sees a zero
///   input and `norm1` a zero vector; they get gradients once the biases have moved;
/// - every attention's k bias: it shifts all scores of a query by the same amount, which the
///   softmax cancels (zero in exact arithmetic, rounding noise in f32).
fn exempt(path: &str) -> bool {
    let frozen = path.starts_with("backbone.") && path.contains(".Frozen.");
    let zero_queries = [
        "self_attn.q_proj.weight",
        "self_attn.q_proj.bias",
        "self_attn.k_proj.weight",
        "self_attn.v_proj.weight",
        "self_attn.out_proj.weight",
        "norm1.gamma",
    ]
    .iter()
    .any(|p| path == format!("decoder.layers.0.{p}"));
    frozen || zero_queries || path.ends_with("k_proj.bias")
}

#[test]
fn every_trainable_parameter_gets_a_gradient() {
    let device = Device::flex().autodiff();
    let config = ActConfig::small();
    let model = Act::new(&config, &device).unwrap();
    let obs = observation(&config, 2, [64, 64], &device);
    let actions = Tensor::random(
        [2, config.chunk_size, config.action_dim],
        Distribution::Default,
        &device,
    );
    let is_pad = no_pad(2, config.chunk_size, &device);
    let eps = Tensor::random(
        [2, config.latent_dim],
        Distribution::Normal(0.0, 1.0),
        &device,
    );
    let out = model.forward_train(obs, actions.clone(), is_pad.clone(), eps);
    let loss = act_loss(
        out.actions,
        actions,
        is_pad,
        out.latent.as_ref(),
        config.kl_weight,
    );
    let grads = loss.total.backward();
    let mut probe = GradProbe {
        grads: &grads,
        path: Vec::new(),
        found: BTreeMap::new(),
    };
    model.visit(&mut probe);
    assert_eq!(probe.found.len(), 4 * 20 + count_non_backbone(&probe.found));
    let mut dead = Vec::new();
    for (path, grad) in &probe.found {
        let frozen = path.starts_with("backbone.") && path.contains(".Frozen.");
        if frozen {
            assert!(
                grad.is_none_or(|g| g == 0.0),
                "{path}: frozen BN got a gradient {grad:?}"
            );
        } else if !exempt(path) && !grad.is_some_and(|g| g > 0.0) {
            dead.push(format!("{path}: {grad:?}"));
        }
    }
    assert!(dead.is_empty(), "parameters without gradient: {dead:#?}");
}

/// FrozenBN has 4 tensors in each of its 20 layers; everything else is counted here.
fn count_non_backbone(found: &BTreeMap<String, Option<f32>>) -> usize {
    found
        .keys()
        .filter(|p| !(p.starts_with("backbone.") && p.contains(".Frozen.")))
        .count()
}

#[test]
fn loss_matches_a_hand_computed_value() {
    let device = Device::flex();
    let t = |v: Vec<f32>, s: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, s), &device);
    let predicted = t(vec![0.0, 1.0, 2.0, 3.0], [1, 2, 2]);
    let target = t(vec![1.0, 1.0, 0.0, 0.0], [1, 2, 2]);
    let is_pad = Tensor::<2, Bool>::from_bool(TensorData::new(vec![false, true], [1, 2]), &device);
    let latent = LatentParams {
        mu: Tensor::from_data(TensorData::new(vec![1.0f32, 0.0], [1, 2]), &device),
        log_sigma_x2: Tensor::from_data(TensorData::new(vec![0.0f32, 4f32.ln()], [1, 2]), &device),
    };
    let loss = act_loss(predicted, target, is_pad, Some(&latent), 10.0);
    // L1: |1-0| + |1-1| on the kept step, over all 4 elements: 0.25.
    // KL: -½(1 + 0 - 1 - 1) = 0.5 and -½(1 + ln 4 - 0 - 4) = 1.5 - ln 2; summed, batch of 1.
    let kld = 0.5 + 1.5 - 2f64.ln();
    let want = 0.25 + 10.0 * kld;
    let l1 = loss.l1.into_scalar::<f32>();
    let kl = loss.kld.unwrap().into_scalar::<f32>();
    let total = loss.total.into_scalar::<f32>();
    assert!((l1 - 0.25).abs() < 1e-6, "{l1}");
    assert!((f64::from(kl) - kld).abs() < 1e-6, "{kl}");
    assert!((f64::from(total) - want).abs() < 1e-5, "{total} vs {want}");
}

#[test]
fn zero_latent_inference_is_deterministic() {
    let train_device = Device::flex().autodiff();
    let config = ActConfig::small();
    let model = Act::new(&config, &train_device).unwrap().valid();
    let device = Device::flex();
    let obs = observation(&config, 2, [64, 64], &device);
    let a = model
        .forward_inference(obs.clone())
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let b = model
        .forward_inference(obs.clone())
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(a, b, "two z = 0 passes differ");
    let zero = Tensor::zeros([2, config.latent_dim], &device);
    let c = model
        .forward_with_latent(obs, zero)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(a, c, "inference is not the z = 0 decoder");
}
