//! Exponential moving average of module weights, as the original Diffusion Policy code (and
//! diffusers' `EMAModel` with `use_ema_warmup=True`) keeps it:
//! `decay = 1 − (1 + step / inv_gamma)^(−power)`, clamped to `[min_decay, max_decay]`, with
//! `step = optimization_step − update_after_step − 1` and decay 0 (a plain copy) while `step ≤ 0`.
//!
//! LeRobot 0.4.4 keeps no EMA; the ZeroMimic / DP setting is power 0.75.

use std::collections::HashMap;

use burn::module::{ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The EMA warm-up schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmaConfig {
    /// Exponent of the warm-up (DP: 0.75; diffusers' default 2/3).
    pub power: f64,
    /// Inverse multiplicative factor of the warm-up.
    pub inv_gamma: f64,
    /// Lower clamp of the decay.
    pub min_decay: f64,
    /// Upper clamp of the decay.
    pub max_decay: f64,
    /// Optimization steps before averaging starts (the shadow copies the weights until then).
    pub update_after_step: u64,
}

impl Default for EmaConfig {
    /// Diffusion Policy's `ema` block: power 0.75, inv_gamma 1, decay in `[0, 0.9999]`, from step 0.
    fn default() -> Self {
        Self {
            power: 0.75,
            inv_gamma: 1.0,
            min_decay: 0.0,
            max_decay: 0.9999,
            update_after_step: 0,
        }
    }
}

impl EmaConfig {
    /// The decay used by the update with 1-based index `optimization_step` (the counter is
    /// incremented before the decay is computed, as in diffusers).
    pub fn decay(&self, optimization_step: u64) -> f64 {
        let step = optimization_step.saturating_sub(self.update_after_step + 1);
        if step == 0 {
            return 0.0;
        }
        let value = 1.0 - (1.0 + step as f64 / self.inv_gamma).powf(-self.power);
        value.min(self.max_decay).max(self.min_decay)
    }
}

/// The shadow module and the model it follows do not have the same parameters.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum EmaError {
    /// Shadow parameters with no counterpart (by [`ParamId`] and element count) in the model.
    #[error("{missing} of {total} EMA parameters have no matching parameter in the model")]
    ParamMismatch {
        /// Unmatched shadow parameters.
        missing: usize,
        /// All shadow parameters.
        total: usize,
    },
}

/// An EMA copy of a module, kept without autodiff.
#[derive(Debug, Clone)]
pub struct Ema<M: Module> {
    shadow: M,
    optimization_step: u64,
    config: EmaConfig,
}

impl<M: Module> Ema<M> {
    /// Start averaging from a copy of `model` (its validation snapshot: no autodiff).
    pub fn new(model: &M, config: EmaConfig) -> Self {
        Self {
            shadow: model.valid(),
            optimization_step: 0,
            config,
        }
    }

    /// Resume an EMA (e.g. from a training checkpoint): `shadow` (same parameter ids as the
    /// model it follows) after `optimization_step` updates, so the warm-up schedule continues
    /// where it stopped. The shadow is kept without autodiff.
    pub fn from_state(shadow: M, optimization_step: u64, config: EmaConfig) -> Self {
        Self {
            shadow: shadow.valid(),
            optimization_step,
            config,
        }
    }

    /// The averaged module.
    pub fn shadow(&self) -> &M {
        &self.shadow
    }

    /// The averaged module, consuming the EMA.
    pub fn into_shadow(self) -> M {
        self.shadow
    }

    /// Updates done so far.
    pub fn optimization_step(&self) -> u64 {
        self.optimization_step
    }

    /// The schedule.
    pub fn config(&self) -> &EmaConfig {
        &self.config
    }

    /// Fold the current weights of `model` (the one being optimized, same parameter ids as the
    /// module the EMA was made from) into the shadow; returns the decay used.
    ///
    /// Every parameter is averaged. A parameter that never changes stays exactly itself
    /// (`s − (1 − d)(s − p)` with `s = p`), which is what the original code's special case for
    /// frozen / BatchNorm parameters achieves. On a mismatch nothing is changed.
    pub fn update(&mut self, model: &M) -> Result<f64, EmaError> {
        let mut current = CollectParams::default();
        model.visit(&mut current);
        let mut check = CheckParams {
            current: &current.params,
            missing: 0,
            total: 0,
        };
        self.shadow.visit(&mut check);
        if check.missing > 0 {
            return Err(EmaError::ParamMismatch {
                missing: check.missing,
                total: check.total,
            });
        }
        self.optimization_step += 1;
        let decay = self.config.decay(self.optimization_step);
        let mut blend = BlendParams {
            current: current.params,
            one_minus_decay: 1.0 - decay,
        };
        self.shadow = self.shadow.clone().map(&mut blend);
        Ok(decay)
    }
}

/// Flattened, autodiff-free copies of a module's float parameters, by id.
#[derive(Default)]
struct CollectParams {
    params: HashMap<ParamId, Tensor<1>>,
}

impl ModuleVisitor for CollectParams {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().without_autodiff();
        let n = value.shape().num_elements();
        self.params.insert(param.id, value.reshape([n]));
    }
}

struct CheckParams<'a> {
    current: &'a HashMap<ParamId, Tensor<1>>,
    missing: usize,
    total: usize,
}

impl ModuleVisitor for CheckParams<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.total += 1;
        let n = param.shape().num_elements();
        let matched = self
            .current
            .get(&param.id)
            .is_some_and(|t| t.dims()[0] == n);
        if !matched {
            self.missing += 1;
        }
    }
}

struct BlendParams {
    current: HashMap<ParamId, Tensor<1>>,
    one_minus_decay: f64,
}

impl ModuleMapper for BlendParams {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(current) = self.current.remove(&param.id) else {
            return param;
        };
        let w = self.one_minus_decay;
        param.map(|shadow| {
            let current = current.to_device(&shadow.device()).reshape(shadow.shape());
            // diffusers' in-place form: s ← s − (1 − d)(s − p).
            shadow.clone() - (shadow - current).mul_scalar(w)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decay_schedule_values() {
        let cfg = EmaConfig::default();
        assert_eq!(cfg.decay(1), 0.0);
        // step 1: 1 − 2^−0.75.
        assert!((cfg.decay(2) - (1.0 - 2f64.powf(-0.75))).abs() < 1e-15);
        assert!((cfg.decay(2) - 0.405_396_4).abs() < 1e-6);
        // step 10: 1 − 11^−0.75.
        assert!((cfg.decay(11) - 0.834_440_0).abs() < 1e-6);
        // Clamped at the top.
        assert_eq!(cfg.decay(100_000_000), 0.9999);
        let delayed = EmaConfig {
            update_after_step: 5,
            ..cfg
        };
        assert_eq!(delayed.decay(6), 0.0);
        assert_eq!(delayed.decay(7), cfg.decay(2));
    }
}
