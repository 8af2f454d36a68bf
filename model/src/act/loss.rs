//! The ACT training loss, reduced exactly as LeRobot's `ACTPolicy.forward`:
//!
//! - `l1 = mean(|a − â| · !is_pad)` over every element of `[B, chunk, action_dim]` (padded
//!   elements count in the denominator, as in LeRobot);
//! - `kld = mean_b Σ_latent −½ (1 + log σ² − μ² − σ²)`;
//! - `loss = l1 + kl_weight · kld` (just `l1` without a CVAE).

use burn::tensor::{Bool, Tensor};

use super::cvae::LatentParams;

/// The loss and its parts, as 1-element tensors (so `total` can be back-propagated).
#[derive(Debug, Clone)]
pub struct ActLoss {
    /// `l1 + kl_weight · kld`.
    pub total: Tensor<1>,
    /// The masked L1 reconstruction term.
    pub l1: Tensor<1>,
    /// The KL divergence to N(0, I), when there is a latent distribution.
    pub kld: Option<Tensor<1>>,
}

/// Masked L1 between `predicted` and `target` (`[B, chunk, action_dim]`), `action_is_pad
/// [B, chunk]` marking steps past the end of the clip.
pub fn masked_l1(
    predicted: Tensor<3>,
    target: Tensor<3>,
    action_is_pad: Tensor<2, Bool>,
) -> Tensor<1> {
    let [b, t, a] = target.dims();
    let keep = action_is_pad
        .bool_not()
        .float()
        .reshape([b, t, 1])
        .expand([b, t, a]);
    ((target - predicted).abs() * keep).mean()
}

/// `mean_b Σ −½ (1 + log σ² − μ² − exp(log σ²))`.
pub fn kl_divergence(latent: &LatentParams) -> Tensor<1> {
    let lv = latent.log_sigma_x2.clone();
    let per_dim = (lv.clone() + 1.0 - latent.mu.clone().powi_scalar(2) - lv.exp()) * -0.5;
    per_dim.sum_dim(1).mean()
}

/// The full ACT loss.
pub fn act_loss(
    predicted: Tensor<3>,
    target: Tensor<3>,
    action_is_pad: Tensor<2, Bool>,
    latent: Option<&LatentParams>,
    kl_weight: f64,
) -> ActLoss {
    let l1 = masked_l1(predicted, target, action_is_pad);
    let kld = latent.map(kl_divergence);
    let total = match &kld {
        Some(kld) => l1.clone() + kld.clone() * kl_weight,
        None => l1.clone(),
    };
    ActLoss { total, l1, kld }
}
