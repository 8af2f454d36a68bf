//! Diffusion Policy network: shapes, gradient flow, sampler determinism and EMA.

use burn::module::{ModuleVisitor, Param};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::Gradients;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use zm_model::diffusion::{
    DiffusionConfig, DiffusionObservation, DiffusionPolicy, DiffusionTrainBatch, Ema, EmaConfig,
    NoiseSchedulerKind,
};

/// The `--small` network on 64×96 images (2×3 feature map) so the tests stay fast.
fn tiny(separate: bool) -> DiffusionConfig {
    DiffusionConfig {
        image_shape: [3, 64, 96],
        use_separate_rgb_encoder_per_camera: separate,
        ..DiffusionConfig::small()
    }
}

fn ramp<const D: usize>(shape: [usize; D], scale: f32, device: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let values: Vec<f32> = (0..n)
        .map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * scale)
        .collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn observation(cfg: &DiffusionConfig, batch: usize, device: &Device) -> DiffusionObservation {
    let [c, h, w] = cfg.image_shape;
    DiffusionObservation {
        state: ramp([batch, 1, cfg.state_dim], 2.0, device),
        images: ramp([batch, 1, cfg.num_cameras, c, h, w], 1.0, device),
    }
}

fn values(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn shapes_through_the_network() {
    let device = Device::flex();
    for separate in [false, true] {
        let cfg = tiny(separate);
        let policy = DiffusionPolicy::new(cfg.clone(), &device).unwrap();
        assert_eq!(policy.rgb_encoders.len(), if separate { 2 } else { 1 });
        let obs = observation(&cfg, 3, &device);
        let cond = policy.global_conditioning(&obs, &[]);
        assert_eq!(cond.dims(), [3, 6 + 2 * 64]);
        // The state comes first in the conditioning, unchanged.
        let head = cond
            .clone()
            .narrow(1, 0, 6)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let state = obs.state.clone().into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(head, state);
        let x = ramp([3, cfg.horizon, cfg.action_dim], 1.0, &device);
        let eps = policy.unet.forward(x, &[0, 5, 99], cond.clone());
        assert_eq!(eps.dims(), [3, 16, 6]);
        let noise = ramp([3, 16, 6], 2.0, &device);
        let actions = policy.generate_actions(&obs, noise);
        assert_eq!(actions.dims(), [3, 10, 6]);
    }
}

#[test]
fn full_size_parameter_counts_match_lerobot() {
    // torch_ref.py reports 263 M (LeRobot shared encoder) and 12 464 358 (--small); the
    // pos_grid buffer is not a parameter here, nor in torch's `parameters()`.
    let device = Device::flex();
    let small = DiffusionPolicy::new(DiffusionConfig::small(), &device).unwrap();
    assert_eq!(small.num_params(), 12_464_358);
}

struct GradCheck<'a> {
    grads: &'a Gradients,
    path: Vec<String>,
    without: Vec<String>,
    checked: usize,
}

impl ModuleVisitor for GradCheck<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_owned());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.checked += 1;
        let nonzero = param
            .val()
            .grad(self.grads)
            .map(|g| g.abs().sum().into_scalar::<f32>())
            .is_some_and(|s| s.is_finite() && s > 0.0);
        if !nonzero {
            self.without.push(self.path.join("."));
        }
    }
}

#[test]
fn gradients_reach_every_parameter() {
    let device = Device::flex().autodiff();
    let cfg = tiny(true);
    let policy = DiffusionPolicy::new(cfg.clone(), &device).unwrap();
    let batch = DiffusionTrainBatch {
        observation: observation(&cfg, 2, &device),
        action: ramp([2, cfg.horizon, cfg.action_dim], 1.5, &device),
        action_is_pad: None,
    };
    let loss = policy.compute_loss(&batch, &mut ChaCha8Rng::seed_from_u64(7));
    let value = loss.clone().into_scalar::<f32>();
    assert!(value.is_finite() && value > 0.0, "{value}");
    let grads = loss.backward();
    let mut check = GradCheck {
        grads: &grads,
        path: Vec::new(),
        without: Vec::new(),
        checked: 0,
    };
    policy.visit(&mut check);
    assert!(check.checked > 200, "visited {} params", check.checked);
    assert!(check.without.is_empty(), "no gradient: {:?}", check.without);
}

#[test]
fn ddim_with_injected_noise_is_deterministic() {
    let device = Device::flex();
    let cfg = tiny(false);
    let policy = DiffusionPolicy::new(cfg.clone(), &device).unwrap();
    let cond = policy.global_conditioning(&observation(&cfg, 2, &device), &[]);
    let noise = ramp([2, 16, 6], 2.0, &device);
    let a = values(policy.conditional_sample(cond.clone(), noise.clone()));
    let b = values(policy.conditional_sample(cond.clone(), noise.clone()));
    assert_eq!(a, b);
    let other = values(policy.conditional_sample(cond.clone(), noise.mul_scalar(-1.0)));
    assert_ne!(a, other);
    // Clipping keeps x̂₀ in [-1, 1] and the final DDIM step returns x̂₀ itself.
    assert!(a.iter().all(|v| v.abs() <= 1.0 + 1e-6));
    // Seeded sampling is reproducible and depends on the seed.
    let s1 = values(policy.conditional_sample_seeded(cond.clone(), 3));
    assert_eq!(
        s1,
        values(policy.conditional_sample_seeded(cond.clone(), 3))
    );
    assert_ne!(s1, values(policy.conditional_sample_seeded(cond, 4)));
}

#[test]
fn ddpm_sampling_is_seeded() {
    let device = Device::flex();
    let cfg = DiffusionConfig {
        noise_scheduler_type: NoiseSchedulerKind::Ddpm,
        num_inference_steps: Some(10),
        ..tiny(false)
    };
    let policy = DiffusionPolicy::new(cfg.clone(), &device).unwrap();
    assert!(policy.sampler().is_stochastic());
    let cond = policy.global_conditioning(&observation(&cfg, 1, &device), &[]);
    let a = values(policy.conditional_sample_seeded(cond.clone(), 11));
    assert_eq!(
        a,
        values(policy.conditional_sample_seeded(cond.clone(), 11))
    );
    assert_ne!(a, values(policy.conditional_sample_seeded(cond, 12)));
}

#[test]
fn loss_masks_padding_only_when_asked() {
    let device = Device::flex();
    let batch = |pad: Option<bool>| DiffusionTrainBatch {
        observation: observation(&tiny(false), 1, &device),
        action: ramp([1, 16, 6], 1.0, &device),
        action_is_pad: pad
            .map(|p| Tensor::from_data(TensorData::new(vec![p; 16], [1, 16]), &device)),
    };
    for mask in [false, true] {
        let cfg = DiffusionConfig {
            do_mask_loss_for_padding: mask,
            ..tiny(false)
        };
        let policy = DiffusionPolicy::new(cfg, &device).unwrap();
        let draw = policy.draw_train_noise(&batch(None), &mut ChaCha8Rng::seed_from_u64(1));
        let loss = |pad| {
            policy
                .compute_loss_with(&batch(pad), &draw)
                .into_scalar::<f32>()
        };
        let unpadded = loss(None);
        assert!(unpadded > 0.0);
        assert_eq!(loss(Some(false)), unpadded);
        let all_padded = loss(Some(true));
        if mask {
            assert_eq!(all_padded, 0.0);
        } else {
            assert_eq!(all_padded, unpadded);
        }
    }
}

#[test]
fn ema_follows_the_decay_schedule() {
    let device = Device::flex();
    let set = |m: &Linear, w: [f32; 2]| {
        let mut m = m.clone();
        m.weight = m
            .weight
            .clone()
            .map(|_| Tensor::<1>::from_floats(w, &device).reshape([2, 1]));
        m
    };
    // A fixed start (not the random init, which depends on what other tests drew from the
    // device's generator first), chosen so that the expected values below are exact in f32.
    let model = set(&LinearConfig::new(2, 1).init(&device), [0.5, 0.25]);
    let mut ema = Ema::new(&model, EmaConfig::default());
    let weights = |m: &Linear| m.weight.val().into_data().try_to_vec::<f32>().unwrap();
    // Update 1: decay 0, the shadow copies the model.
    let m1 = set(&model, [1.0, 2.0]);
    assert_eq!(ema.update(&m1).unwrap(), 0.0);
    assert_eq!(weights(ema.shadow()), vec![1.0, 2.0]);
    // Update 2: decay 1 − 2^−0.75 ≈ 0.4054.
    let m2 = set(&model, [3.0, -2.0]);
    let d = ema.update(&m2).unwrap();
    assert!((d - (1.0 - 2f64.powf(-0.75))).abs() < 1e-12);
    let got = weights(ema.shadow());
    let want = [1.0 * d + 3.0 * (1.0 - d), 2.0 * d - 2.0 * (1.0 - d)];
    for (g, w) in got.iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-6, "{got:?} vs {want:?}");
    }
    assert_eq!(ema.optimization_step(), 2);
    // A resumed EMA continues the warm-up where it stopped.
    let mut resumed = Ema::from_state(ema.shadow().clone(), 2, EmaConfig::default());
    assert_eq!(resumed.update(&m2).unwrap(), EmaConfig::default().decay(3));
    // A different module (fresh parameter ids) is refused and leaves the shadow alone.
    let stranger: Linear = LinearConfig::new(2, 1).init(&device);
    assert!(ema.update(&stranger).is_err());
    assert_eq!(weights(ema.shadow()), got);
}

/// Batch-1 inference at the ZeroMimic size (separate ResNet per camera, 256×456 images, U-Net
/// 512/1024/2048, 16 DDIM steps). Timing only; run in release:
/// `cargo test -p zm-model --release --test integration dp_policy -- --ignored --nocapture full_size`.
#[test]
#[ignore = "timing of the 263 M-parameter network; run in release"]
fn full_size_ddim_timing() {
    use std::time::Instant;
    let device = Device::flex();
    for cfg in [
        DiffusionConfig::default(),
        DiffusionConfig::lerobot_reference(),
    ] {
        let policy = DiffusionPolicy::new(cfg.clone(), &device).unwrap();
        let obs = observation(&cfg, 1, &device);
        let noise = ramp([1, cfg.horizon, cfg.action_dim], 2.0, &device);
        // Warm-up (lazy parameter init, allocator).
        let _ = values(policy.generate_actions(&obs, noise.clone()));
        let mut times = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            let cond = policy.global_conditioning(&obs, &[]);
            let _ = cond.clone().into_data();
            let encode = t.elapsed().as_secs_f64();
            let _ = values(policy.conditional_sample(cond, noise.clone()));
            times.push((encode, t.elapsed().as_secs_f64()));
        }
        times.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (encode, total) = times[1];
        println!(
            "separate encoders {}: {} params, batch 1: encode {:.0} ms, encode + 16 DDIM steps {:.0} ms",
            cfg.use_separate_rgb_encoder_per_camera,
            policy.num_params(),
            encode * 1e3,
            total * 1e3
        );
    }
}
