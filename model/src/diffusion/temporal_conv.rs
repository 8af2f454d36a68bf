//! The U-Net's 1-D convolutions as single GEMMs on the PyTorch-layout weights.
//!
//! burn-flex 0.22 runs `conv1d` through its 3-D im2col path, which re-lays out the whole weight
//! on every call (single-threaded) and parallelizes over output tiles, of which a 16-step
//! trajectory has one. For the U-Net's 2048-wide convolutions that copy dominates. Here the
//! input is unfolded instead (it is tiny: `C·k × B·T`) and the weight `[C_out, C_in·k]` is used
//! in place, batch folded into the GEMM's N. The parameters stay in burn's `Conv1d` /
//! `ConvTranspose1d` (same layout as PyTorch), so import, EMA and optimizers are unchanged, and
//! gradients flow through ordinary tensor ops.

use alloc::vec;
use alloc::vec::Vec;

use burn::nn::PaddingConfig1d;
use burn::nn::conv::{Conv1d, ConvTranspose1d};
use burn::prelude::*;

use crate::ops::linear;

/// `[B, C, T]` zero-padded by `pad` on both ends of the time axis.
fn pad_time(x: Tensor<3>, pad: usize) -> Tensor<3> {
    if pad == 0 {
        return x;
    }
    let [b, c, _] = x.dims();
    let zeros = Tensor::<3>::zeros([b, c, pad], &x.device());
    Tensor::cat(vec![zeros.clone(), x, zeros], 2)
}

/// `y = W·cols + bias`, with `cols: [K, B·T]` and `w: [C_out, K]`, back to `[B, C_out, T]`.
fn gemm_to_bct(
    w: Tensor<2>,
    cols: Tensor<2>,
    bias: Option<Tensor<1>>,
    b: usize,
    t: usize,
) -> Tensor<3> {
    let [c_out, _] = w.dims();
    let y = linear::matmul(w, cols)
        .reshape([c_out, b, t])
        .swap_dims(0, 1);
    match bias {
        Some(bias) => y + bias.reshape([1, c_out, 1]),
        None => y,
    }
}

/// `conv.forward(x)`, through [`conv1d_gemm`] for the dilation-1, single-group, symmetrically
/// padded convs the U-Net has, through burn otherwise.
pub fn conv1d_forward(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    let pad = match conv.padding {
        PaddingConfig1d::Valid => Some(0),
        PaddingConfig1d::Explicit(left, right) if left == right => Some(left),
        _ => None,
    };
    match pad {
        Some(pad) if conv.groups == 1 && conv.dilation == 1 => conv1d_gemm(conv, x, pad),
        _ => conv.forward(x),
    }
}

/// `conv.forward(x)` for a dilation-1, single-group Conv1d padded by `pad` on both sides (the
/// U-Net's `k // 2` same convs, its stride-2 down-sampling conv and its 1×1 convs).
pub fn conv1d_gemm(conv: &Conv1d, x: Tensor<3>, pad: usize) -> Tensor<3> {
    let weight = conv.weight.val();
    let [c_out, c_in, k] = weight.dims();
    let [b, _, t_in] = x.dims();
    let stride = conv.stride.max(1);
    let t_out = (t_in + 2 * pad - k) / stride + 1;
    let bias = conv.bias.as_ref().map(|p| p.val());
    if k == 1 && stride == 1 && pad == 0 {
        let cols = x.swap_dims(0, 1).reshape([c_in, b * t_in]);
        return gemm_to_bct(weight.reshape([c_out, c_in]), cols, bias, b, t_in);
    }
    let padded = pad_time(x, pad);
    // Row `c·k + j` of the unfolded input is channel c shifted by kernel tap j, matching the
    // weight's row-major `[C_out, C_in, k]` flattening.
    let taps: Vec<Tensor<3>> = (0..k)
        .map(|j| {
            let end = j + stride * (t_out - 1) + 1;
            padded.clone().slice(s![.., .., j..end; stride as isize])
        })
        .collect();
    let cols: Tensor<4> = Tensor::stack(taps, 2);
    let cols = cols
        .reshape([b, c_in * k, t_out])
        .swap_dims(0, 1)
        .reshape([c_in * k, b * t_out]);
    gemm_to_bct(weight.reshape([c_out, c_in * k]), cols, bias, b, t_out)
}

/// `up.forward(x)` for the U-Net's ConvTranspose1d(kernel 4, stride 2, padding 1), `T → 2T`,
/// as one GEMM `xᵀ·W` (per-tap columns) and an overlap-add of the four taps.
///
/// Output position `2i + j − 1` receives tap `j` of input `i`: even outputs `2m` take tap 1 of
/// input `m` and tap 3 of input `m − 1`; odd outputs `2m + 1` take tap 2 of input `m` and tap 0
/// of input `m + 1`. Any other configuration falls back to burn's implementation.
pub fn conv_transpose1d_gemm(up: &ConvTranspose1d, x: Tensor<3>) -> Tensor<3> {
    let weight = up.weight.val();
    let [c_in, c_out, k] = weight.dims();
    if (
        k,
        up.stride,
        up.padding,
        up.padding_out,
        up.dilation,
        up.groups,
    ) != (4, 2, 1, 0, 1, 1)
    {
        return up.forward(x);
    }
    let [b, _, t] = x.dims();
    let device = x.device();
    // xᵀ·W with the weight in its stored `[C_in, C_out·4]` layout (a transposed weight operand
    // would be copied first): [B·T, C_out·4] → [B, C_out, 4, T].
    let x_rows = x.swap_dims(1, 2).reshape([b * t, c_in]);
    let taps = linear::matmul(x_rows, weight.reshape([c_in, c_out * k]))
        .reshape([b, t, c_out, k])
        .permute([0, 2, 3, 1]);
    let tap = |j: usize| -> Tensor<3> { taps.clone().narrow(2, j, 1).reshape([b, c_out, t]) };
    let zero = Tensor::<3>::zeros([b, c_out, 1], &device);
    let shift_right = |y: Tensor<3>| Tensor::cat(vec![zero.clone(), y.narrow(2, 0, t - 1)], 2);
    let shift_left = |y: Tensor<3>| Tensor::cat(vec![y.narrow(2, 1, t - 1), zero.clone()], 2);
    let even = tap(1) + shift_right(tap(3));
    let odd = tap(2) + shift_left(tap(0));
    let y: Tensor<4> = Tensor::stack(vec![even, odd], 3);
    let y = y.reshape([b, c_out, 2 * t]);
    match up.bias.as_ref() {
        Some(bias) => y + bias.val().reshape([1, c_out, 1]),
        None => y,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::{Conv1dConfig, ConvTranspose1dConfig};

    fn ramp(shape: [usize; 3], device: &Device) -> Tensor<3> {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n)
            .map(|i| ((i * 29 % 97) as f32 / 97.0) - 0.5)
            .collect();
        Tensor::from_data(TensorData::new(v, shape), device)
    }

    fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        assert_eq!(a.dims(), b.dims());
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn matches_burn_conv1d() {
        let device = Device::flex();
        // (c_in, c_out, k, stride, pad, t): same conv, 1×1 conv, stride-2 down-sampling.
        for (cin, cout, k, stride, pad, t) in [
            (6, 16, 5, 1, 2, 16),
            (16, 8, 1, 1, 0, 8),
            (16, 16, 3, 2, 1, 16),
            (8, 8, 5, 1, 2, 4),
        ] {
            let conv = Conv1dConfig::new(cin, cout, k)
                .with_stride(stride)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .init(&device);
            let x = ramp([3, cin, t], &device);
            let d = max_diff(conv1d_forward(&conv, x.clone()), conv.forward(x));
            assert!(d < 1e-5, "conv ({cin}, {cout}, {k}, {stride}): {d}");
        }
    }

    #[test]
    fn matches_burn_conv_transpose1d() {
        let device = Device::flex();
        for (c, t) in [(8, 4), (16, 2), (4, 8)] {
            let up = ConvTranspose1dConfig::new([c, c], 4)
                .with_stride(2)
                .with_padding(1)
                .init(&device);
            let x = ramp([2, c, t], &device);
            let d = max_diff(conv_transpose1d_gemm(&up, x.clone()), up.forward(x));
            assert!(d < 1e-5, "convT ({c}, {t}): {d}");
        }
    }
}
