//! The DDPM training objective: per-element MSE between the U-Net output and its target.

use burn::prelude::*;

/// `mean((pred − target)²)`, optionally with padded actions zeroed first.
///
/// Like LeRobot, masking multiplies the padded elements by zero but still divides by the total
/// element count (`loss.mean()` after masking), so a padded batch gives a smaller loss rather than
/// a renormalized one. `action_is_pad` is `[B, T]`, true where the action is a copy past the
/// episode end; it is only used when `mask_padding` is set.
pub fn noise_prediction_loss(
    pred: Tensor<3>,
    target: Tensor<3>,
    action_is_pad: Option<Tensor<2, Bool>>,
    mask_padding: bool,
) -> Tensor<1> {
    let squared = (pred - target).square();
    let squared = match (mask_padding, action_is_pad) {
        (true, Some(pad)) => {
            let keep: Tensor<3> = pad.bool_not().float().unsqueeze_dim(2);
            squared * keep
        }
        _ => squared,
    };
    squared.mean()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masked_loss_divides_by_all_elements() {
        let device = Device::flex();
        let pred = Tensor::<3>::ones([1, 2, 2], &device);
        let target = Tensor::<3>::zeros([1, 2, 2], &device);
        let pad = Tensor::<2, Bool>::from_data(TensorData::new(vec![false, true], [1, 2]), &device);
        let full = noise_prediction_loss(pred.clone(), target.clone(), Some(pad.clone()), false);
        assert_eq!(full.into_scalar::<f32>(), 1.0);
        let masked = noise_prediction_loss(pred, target, Some(pad), true);
        assert_eq!(masked.into_scalar::<f32>(), 0.5);
    }
}
