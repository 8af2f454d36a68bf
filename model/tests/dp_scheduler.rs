//! Diffusion Policy schedulers against closed forms computed here, independently of the crate.

use burn::prelude::*;
use zm_model::diffusion::PredictionType;
use zm_model::diffusion::config::DiffusionConfig;
use zm_model::diffusion::scheduler::{Ddim, Ddpm, NoiseSchedule, StepRule};

/// Glide's `f(t) = cos²((t + 0.008)/1.008 · π/2)`.
fn glide_f(t: f64) -> f64 {
    ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
        .cos()
        .powi(2)
}

fn to_vec(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn alphas_cumprod_telescopes_to_the_cosine() {
    // Without the 0.999 cap, ∏(1 − βᵢ) = ∏ f((i+1)/T) / f(i/T) = f((t+1)/T) / f(0). The cap only
    // bites at the very last step, so every earlier ᾱ must match the closed form.
    for (t_total, cap_from) in [(100usize, 99usize), (50, 49)] {
        let cfg = DiffusionConfig {
            num_train_timesteps: t_total,
            ..DiffusionConfig::small()
        };
        let s = NoiseSchedule::from_config(&cfg);
        assert_eq!(s.alphas_cumprod.len(), t_total);
        for t in [0, 1, 7, t_total / 2, t_total - 3, t_total - 2] {
            let want = glide_f((t + 1) as f64 / t_total as f64) / glide_f(0.0);
            let got = f64::from(s.alphas_cumprod[t]);
            assert!(
                (got - want).abs() < 2e-6,
                "T={t_total} t={t}: {got} vs {want}"
            );
        }
        // The last β is capped at 0.999, so ᾱ_last = ᾱ_{last-1} · 0.001 (in f32).
        let last = s.alphas_cumprod[cap_from];
        let prev = s.alphas_cumprod[cap_from - 1];
        assert!((f64::from(last) - f64::from(prev) * 0.001).abs() < 1e-9);
        assert!((s.betas[cap_from] - 0.999).abs() < 1e-6);
    }
}

#[test]
fn add_noise_is_the_forward_process() {
    let device = Device::flex();
    let s = NoiseSchedule::from_config(&DiffusionConfig::small());
    let x0 = Tensor::<3>::ones([2, 1, 1], &device);
    let eps = Tensor::<3>::ones([2, 1, 1], &device).mul_scalar(2.0);
    let got = to_vec(s.add_noise(x0, eps, &[0, 60]));
    for (g, t) in got.iter().zip([0usize, 60]) {
        let a = f64::from(s.alphas_cumprod[t]);
        let want = a.sqrt() + 2.0 * (1.0 - a).sqrt();
        assert!((f64::from(*g) - want).abs() < 1e-6, "t={t}");
    }
}

/// A DDIM step fed the exact ε that made `x_t` from `x₀` must land on the noised `x₀` at the
/// previous timestep (with the same ε): DDIM's defining consistency property.
#[test]
fn ddim_step_with_true_noise_lands_on_the_previous_marginal() {
    let device = Device::flex();
    let cfg = DiffusionConfig::small();
    let schedule = NoiseSchedule::from_config(&cfg);
    let rule = StepRule {
        prediction_type: PredictionType::Epsilon,
        clip_range: Some(1.0),
    };
    let ddim = Ddim::new(schedule.clone(), rule, 16);
    assert_eq!(ddim.timesteps()[0], 90);
    let x0 = Tensor::<3>::from_floats([[[0.3, -0.7], [0.9, 0.0]]], &device);
    let eps = Tensor::<3>::from_floats([[[1.2, -0.4], [0.1, -2.0]]], &device);
    for t in [90usize, 42, 6] {
        let xt = schedule.add_noise(x0.clone(), eps.clone(), &[t]);
        let prev = to_vec(ddim.step(eps.clone(), t, xt));
        let want = to_vec(schedule.add_noise(x0.clone(), eps.clone(), &[t - 6]));
        for (p, w) in prev.iter().zip(&want) {
            assert!((p - w).abs() < 1e-4, "t={t}: {prev:?} vs {want:?}");
        }
    }
    // The last step (t = 0) goes to ᾱ = 1: the clean sample itself.
    let xt = schedule.add_noise(x0.clone(), eps.clone(), &[0]);
    let clean = to_vec(ddim.step(eps, 0, xt));
    for (c, w) in clean.iter().zip(to_vec(x0)) {
        assert!((c - w).abs() < 1e-5);
    }
}

#[test]
fn ddim_clips_the_clean_estimate() {
    let device = Device::flex();
    let schedule = NoiseSchedule::from_config(&DiffusionConfig::small());
    let rule = StepRule {
        prediction_type: PredictionType::Epsilon,
        clip_range: Some(1.0),
    };
    let ddim = Ddim::new(schedule, rule, 16);
    // Zero predicted noise at t = 0 returns x̂₀ = x_t / √ᾱ₀, clipped to [-1, 1].
    let out = to_vec(ddim.step(
        Tensor::zeros([1, 1, 2], &device),
        0,
        Tensor::<3>::from_floats([[[5.0, -0.5]]], &device),
    ));
    assert_eq!(out[0], 1.0);
    assert!(out[1] < 0.0 && out[1] > -1.0);
}

#[test]
fn ddpm_posterior_coefficients_match_ho_et_al() {
    let schedule = NoiseSchedule::from_config(&DiffusionConfig::small());
    let rule = StepRule {
        prediction_type: PredictionType::Epsilon,
        clip_range: Some(1.0),
    };
    // All 100 steps: the previous timestep is t − 1 and eq. (7) applies directly.
    let ddpm = Ddpm::new(schedule.clone(), rule, 100);
    let acp = |t: usize| f64::from(schedule.alphas_cumprod[t]);
    let beta = |t: usize| f64::from(schedule.betas[t]);
    for t in [1usize, 30, 80] {
        let c = ddpm.coefficients(t);
        let want_x0 = acp(t - 1).sqrt() * beta(t) / (1.0 - acp(t));
        let want_xt = (1.0 - beta(t)).sqrt() * (1.0 - acp(t - 1)) / (1.0 - acp(t));
        let want_var = (1.0 - acp(t - 1)) / (1.0 - acp(t)) * beta(t);
        assert!(
            (f64::from(c.original_coeff) - want_x0).abs() < 1e-5,
            "t={t}"
        );
        assert!((f64::from(c.current_coeff) - want_xt).abs() < 1e-5, "t={t}");
        assert!(
            (f64::from(c.std_dev) - want_var.sqrt()).abs() < 1e-5,
            "t={t}"
        );
    }
    assert_eq!(ddpm.coefficients(0).std_dev, 0.0);
}
