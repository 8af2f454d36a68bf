//! Frozen batch norm folded into ResNet-18's convolutions at load time: each becomes one
//! [`zm_conv::Conv`] (channels-last, fused epilogue, Winograd for 3×3 stride 1 under a packed ISA).
//!
//! Why not burn flex's conv2d: it spent ~40 % of the ResNet trunk outside its gemm (NCHW↔NHWC
//! copies, weight re-layout and fresh im2col buffers per call, the separate norm passes).

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
pub use zm_conv::{Conv as FoldedConv, Geometry, Nhwc, max_pool_3x3_s2, recycle, take};

use crate::error::InferError;

fn values<const D: usize>(t: burn::tensor::Tensor<D>) -> Result<Vec<f32>, InferError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| InferError::Usage(format!("weights are not f32: {e:?}")))
}

/// Fold `y = conv(x)·scale + shift` (per output channel; `None`: scale 1, shift 0) plus the
/// convolution's own bias. Only square kernels, equal strides, symmetric explicit padding, no
/// dilation and no groups (every ResNet-18 convolution).
pub fn fold(conv: &Conv2d, affine: Option<(Vec<f32>, Vec<f32>)>) -> Result<FoldedConv, InferError> {
    let [c_out, c_in, kh, kw] = conv.weight.val().dims();
    let pad = match conv.padding {
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => t,
        PaddingConfig2d::Valid => 0,
        _ => return Err(unsupported("padding")),
    };
    if kh != kw || conv.stride[0] != conv.stride[1] || conv.dilation != [1, 1] || conv.groups != 1 {
        return Err(unsupported("kernel, stride, dilation or groups"));
    }
    let w = values(conv.weight.val())?;
    let own_bias = match &conv.bias {
        Some(b) => values(b.val())?,
        None => vec![0.0; c_out],
    };
    let (scale, shift) = affine.unwrap_or_else(|| (vec![1.0; c_out], vec![0.0; c_out]));
    let weight = FoldedConv::weight_rows(&w, c_out, c_in, kh, Some(&scale));
    let bias = (0..c_out)
        .map(|co| own_bias[co] * scale[co] + shift[co])
        .collect();
    let geometry = Geometry {
        k: kh,
        stride: conv.stride[0],
        pad,
    };
    Ok(FoldedConv::new(weight, bias, c_in, c_out, geometry))
}

fn unsupported(what: &str) -> InferError {
    InferError::Usage(format!("fast convolution: unsupported {what}"))
}
