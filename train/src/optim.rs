//! AdamW, the learning-rate schedule, the backbone's own learning rate, and global-norm
//! gradient clipping (burn's built-in clipping is per tensor; torch's `clip_grad_norm_`, which
//! ACT and LeRobot use, is over all parameters at once).

use burn::lr_scheduler::module_lr_scheduler::{ModuleLearningRate, ModuleLrScheduler};
use burn::module::{Module, ModuleVisitor, Param, ParamGroup};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;

use crate::config::{OptimConfig, Schedule};
use crate::fused_adamw::FusedAdamW;

/// The AdamW of `cfg` (no built-in clipping: see [`clip_global_norm`]).
pub fn adamw(cfg: &OptimConfig) -> ModuleOptimizer {
    ModuleOptimizer::from(FusedAdamW::new(
        cfg.beta1 as f32,
        cfg.beta2 as f32,
        cfg.eps as f32,
        cfg.weight_decay as f32,
    ))
}

/// The factor the schedule applies to the base rates at optimizer step `step` (0-based) of
/// `total`: a linear warm-up to 1, then 1 (constant) or a cosine to 0 at `total`.
pub fn schedule_factor(cfg: &OptimConfig, step: u64, total: u64) -> f64 {
    if step < cfg.warmup_steps {
        return (step + 1) as f64 / cfg.warmup_steps as f64;
    }
    match cfg.schedule {
        Schedule::Constant => 1.0,
        Schedule::Cosine => {
            let span = total.saturating_sub(cfg.warmup_steps).max(1) as f64;
            let progress = ((step - cfg.warmup_steps) as f64 / span).min(1.0);
            0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
        }
    }
}

/// The per-parameter learning rates at one step: `lr · factor`, and `backbone_lr · factor` for
/// parameters under a `backbone` module (when a backbone rate is set).
pub fn learning_rates(cfg: &OptimConfig, factor: f64) -> ModuleLearningRate {
    let mut scheduler = ModuleLrScheduler::new(cfg.lr * factor);
    if let Some(backbone) = cfg.backbone_lr {
        scheduler = scheduler.with_group(ParamGroup::from_predicate("backbone"), backbone * factor);
    }
    scheduler.step()
}

/// The global L2 norm of `grads` over `module`'s parameters; when it exceeds `max_norm` every
/// gradient is scaled by `max_norm / norm`. Returns the norm before clipping (NaN/∞ when a
/// gradient is not finite, which the caller treats as divergence).
pub fn clip_global_norm<M: Module>(
    module: &M,
    grads: &mut GradientsParams,
    max_norm: Option<f64>,
) -> f64 {
    let mut sum = SquaredNorm { grads, sum: None };
    module.visit(&mut sum);
    let Some(total) = sum.sum else { return 0.0 };
    let norm = f64::from(total.sqrt().into_scalar::<f32>());
    if let Some(max) = max_norm
        && norm.is_finite()
        && norm > max
    {
        let mut scale = Scale {
            grads,
            factor: max / (norm + 1e-6),
        };
        module.visit(&mut scale);
    }
    norm
}

struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    sum: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = g.square().sum();
            self.sum = Some(match self.sum.take() {
                Some(acc) => acc + s,
                None => s,
            });
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f64,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::{Device, Distribution};

    fn cfg(schedule: Schedule, warmup: u64) -> OptimConfig {
        OptimConfig {
            schedule,
            warmup_steps: warmup,
            ..OptimConfig::act()
        }
    }

    #[test]
    fn warmup_then_cosine_reaches_zero() {
        let c = cfg(Schedule::Cosine, 10);
        assert!((schedule_factor(&c, 0, 110) - 0.1).abs() < 1e-12);
        assert_eq!(schedule_factor(&c, 9, 110), 1.0);
        assert_eq!(schedule_factor(&c, 10, 110), 1.0);
        assert!((schedule_factor(&c, 60, 110) - 0.5).abs() < 1e-12);
        assert!(schedule_factor(&c, 110, 110).abs() < 1e-12);
        assert_eq!(schedule_factor(&cfg(Schedule::Constant, 0), 500, 110), 1.0);
    }

    #[test]
    fn backbone_parameters_get_their_own_rate() {
        let lr = learning_rates(&OptimConfig::act(), 0.5);
        let id = burn::module::ParamId::new();
        assert_eq!(
            lr.lr_from_param(id, Some("Act.backbone.conv1.weight")),
            0.5e-5
        );
        assert_eq!(
            lr.lr_from_param(id, Some("Act.encoder.layers.0.linear1.weight")),
            3e-5
        );
    }

    #[test]
    fn clipping_scales_the_global_norm() {
        let device = Device::flex().autodiff();
        let layer: Linear = LinearConfig::new(8, 8).init(&device);
        let x = Tensor::<2>::random([4, 8], Distribution::Uniform(10.0, 20.0), &device);
        let loss = layer.forward(x).sum();
        let mut grads = GradientsParams::from_grads(loss.backward(), &layer);
        let before = clip_global_norm(&layer, &mut grads, Some(1.0));
        assert!(before > 1.0);
        let after = clip_global_norm(&layer, &mut grads, None);
        assert!((after - 1.0).abs() < 1e-3, "{after}");
    }
}
