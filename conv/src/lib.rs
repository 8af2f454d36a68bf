//! 2-D convolutions on channels-last (NHWC) activations, for the deploy path's ResNet trunk and
//! for training's convolution gradients.
//!
//! - [`Conv`]: the forward with a fused epilogue (bias, residual, ReLU); 3×3 stride-1 through
//!   [`winograd`], others with patches read in place ([`conv`]).
//! - [`backward`]: the input gradient (a convolution with the flipped kernel for stride 1, a
//!   product and a scatter otherwise) and the weight gradient, on [`zm_sgemm`]; for 3×3
//!   stride-1 layers by Winograd ([`winograd_grad`]); the bias and ReLU gradients.
//! - [`Nhwc`] (owned) and [`NhwcView`] (borrowed), [`max_pool_3x3_s2`] and its gradient, and the
//!   per-thread buffer pool ([`take`], [`recycle`]).
//!
//! Everything that needs [`zm_sgemm`]'s packed kernels (AVX-512, AVX2 + FMA or NEON) answers
//! `None` (or falls back to the `gemm` crate) under `ZM_ISA=scalar`, the reference.

#![deny(clippy::undocumented_unsafe_blocks, clippy::missing_safety_doc)]

pub mod backward;
mod buffers;
pub mod conv;
mod max_pool;
mod nhwc;
pub mod winograd;
pub mod winograd_grad;

pub use buffers::{recycle, take};
pub use conv::{Conv, Geometry};
pub use max_pool::{max_pool_3x3_s2, max_pool_3x3_s2_grad};
pub use nhwc::{Nhwc, NhwcView};
