//! The seam between the networks' math and the CPU kernels: one module per op, each with
//!
//! - `reference`: the op on burn's standard ops, written as its formula (what every device but
//!   flex runs, and what the kernels are checked against), and
//! - `forward`: the one dispatch point, which runs the op's kernel in [`zm_kernels`] when the
//!   device and the CPU allow it (see each op) and otherwise the reference.
//!
//! The kernels sit behind the default `kernels` feature; without it (a GPU-only build) every
//! `forward` is its reference.
//!
//! - [`linear`], `x·W + b`, and the plain product DP's temporal convolutions run on.
//! - [`dropout`], `x ⊙ mask / keep`.
//! - [`attention`], per head `dropout(softmax(q·kᵀ/√d_head + mask)) · v`.
//! - [`residual_norm`], post-norm's `norm(x + dropout(branch))`.
//! - [`feed_forward`], `linear2(dropout(relu(linear1(x))))`.
//! - [`conv`], `conv2d(x)`, and `conv2d(x)·scale + shift` (a frozen batch norm after it).
//! - [`basic_block`], ResNet's `relu(conv2(relu(conv1(x))) + skip(x))`.
//! - [`stem`], ResNet's `max_pool(relu(conv(x)))`.

pub mod attention;
pub mod basic_block;
pub mod conv;
pub mod dropout;
pub mod feed_forward;
pub mod linear;
pub mod residual_norm;
pub mod stem;

use burn::tensor::Device;

/// Whether `device` is flex (autodiff over flex too, with the `autodiff` feature): where the
/// kernels run.
#[cfg(feature = "kernels")]
pub fn on_flex(device: &Device) -> bool {
    zm_kernels::device::is_flex(device)
}

/// Without the `kernels` feature no kernel runs anywhere.
#[cfg(not(feature = "kernels"))]
pub fn on_flex(_device: &Device) -> bool {
    false
}

/// Whether `device` trains on flex (autodiff over flex): where the training kernels run.
pub fn trains_on_flex(device: &Device) -> bool {
    device.is_autodiff() && on_flex(device)
}

/// Whether the packed kernels (the attention core and ResNet's convolutions) run on `device`:
/// flex, under a packed ISA (AVX-512, AVX2 + FMA or NEON; not `ZM_ISA=scalar`).
#[cfg(feature = "kernels")]
pub fn packed_on_flex(device: &Device) -> bool {
    zm_kernels::device::packed_available() && on_flex(device)
}

/// Without the `kernels` feature no kernel runs anywhere.
#[cfg(not(feature = "kernels"))]
pub fn packed_on_flex(_device: &Device) -> bool {
    false
}
