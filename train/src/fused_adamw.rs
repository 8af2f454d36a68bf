//! AdamW with one fused pass per parameter on burn's flex backend (`zm_kernels::adamw`): the
//! optimizer, its state and its one dispatch point; the step itself is the kernel's.
//!
//! The arithmetic is burn's, in the same f32 order, and the state is burn's [`AdamWState`], so
//! checkpoints written by either load in the other. Off flex it is burn's `AdamW` itself.

use burn::optim::{AdamW, AdamWConfig, AdamWState, AdaptiveMomentumState, LearningRate, Optimizer};
use burn::tensor::{Device, Tensor};
use zm_kernels::adamw::{StepScalars, adamw_step};

/// burn's AdamW with the fused step on flex (f32, no AMSGrad), burn's own step elsewhere.
#[derive(Clone)]
pub struct FusedAdamW {
    fallback: AdamW,
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    weight_decay: f32,
}

impl FusedAdamW {
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32, weight_decay: f32) -> Self {
        let fallback = AdamWConfig::new()
            .with_beta_1(beta_1)
            .with_beta_2(beta_2)
            .with_epsilon(epsilon)
            .with_weight_decay(weight_decay)
            .build();
        Self {
            fallback,
            beta_1,
            beta_2,
            epsilon,
            weight_decay,
        }
    }
}

fn on_flex<const D: usize>(t: &Tensor<D>) -> bool {
    matches!(
        t.device().as_dispatch(),
        burn::backend::DispatchDevice::Flex(_)
    )
}

impl Optimizer for FusedAdamW {
    type State<const D: usize> = AdamWState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let fusable = on_flex(&tensor)
            && tensor.dtype() == burn::tensor::DType::F32
            && state
                .as_ref()
                .is_none_or(|s| s.momentum.max_moment_2.is_none());
        if !fusable {
            return self.fallback.step(lr, tensor, grad, state);
        }
        // No state yet is zero moments at time 0: `0·β + x` is exactly burn's `x`.
        let (time, m, v) = match state {
            Some(s) => (s.momentum.time, s.momentum.moment_1, s.momentum.moment_2),
            None => (0, tensor.zeros_like(), tensor.zeros_like()),
        };
        let time = time + 1;
        let decay_rate = lr * f64::from(self.weight_decay);
        let scalars = StepScalars {
            beta_1: self.beta_1,
            beta_2: self.beta_2,
            epsilon: self.epsilon,
            corrections: [
                1.0 - self.beta_1.powi(time as i32),
                1.0 - self.beta_2.powi(time as i32),
            ],
            lr: lr as f32,
            decay: (decay_rate != 0.0).then_some((1.0 - decay_rate) as f32),
        };
        let (p, m, v) = adamw_step(tensor, grad, (m, v), scalars);
        let momentum = AdaptiveMomentumState {
            time,
            moment_1: m,
            moment_2: v,
            max_moment_2: None,
        };
        (p, Some(AdamWState { momentum }))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        <AdamW as Optimizer>::to_device(state, device)
    }
}

#[cfg(test)]
mod tests {
    use burn::module::Param;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::{GradientsParams, ModuleOptimizer};
    use burn::tensor::{Device, Tensor};

    use super::*;

    /// Fixed values (not the device's generator, which other tests draw from concurrently).
    fn values(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 37 + salt * 11) % 19) as f32 / 9.5 - 1.0)
            .collect()
    }

    fn start(device: &Device) -> Linear {
        let mut layer: Linear = LinearConfig::new(13, 21).init(device);
        let weight = Tensor::<1>::from_floats(&values(273, 1)[..], device).reshape([13, 21]);
        layer.weight = Param::from_tensor(weight);
        layer.bias = Some(Param::from_tensor(Tensor::<1>::from_floats(
            &values(21, 2)[..],
            device,
        )));
        layer
    }

    fn run(mut optimizer: ModuleOptimizer, lr: f64, device: &Device) -> Vec<f32> {
        let mut layer = start(device);
        let x = Tensor::<1>::from_floats(&values(52, 3)[..], device).reshape([4, 13]);
        for _ in 0..4 {
            let loss = layer.forward(x.clone()).powi_scalar(2).sum();
            let grads = GradientsParams::from_grads(loss.backward(), &layer);
            layer = optimizer.step(lr, layer, grads);
        }
        let mut values = layer
            .weight
            .val()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        values.extend(
            layer
                .bias
                .unwrap()
                .val()
                .into_data()
                .try_into_vec::<f32>()
                .unwrap(),
        );
        values
    }

    /// Four steps from the same start: the fused step is burn's AdamW, to the last bit, with
    /// and without weight decay.
    #[test]
    fn matches_burns_adamw() {
        let device = Device::flex().autodiff();
        for weight_decay in [0.0, 0.1] {
            let fused = ModuleOptimizer::from(FusedAdamW::new(0.9, 0.999, 1e-8, weight_decay));
            let burn = AdamWConfig::new()
                .with_beta_1(0.9)
                .with_beta_2(0.999)
                .with_epsilon(1e-8)
                .with_weight_decay(weight_decay)
                .init();
            let (got, want) = (run(fused, 1e-2, &device), run(burn, 1e-2, &device));
            assert_eq!(got, want, "weight decay {weight_decay}");
            let start = start(&device)
                .weight
                .val()
                .into_data()
                .try_into_vec::<f32>()
                .unwrap();
            assert_ne!(got[..start.len()], start[..], "the parameters moved");
        }
    }
}
