//! zm-kernels: the CPU kernels under ZeroMimic's networks, as burn backend extensions on flex
//! with hand-written backward steps (the `autodiff` feature), on [`zm_sgemm`], [`zm_conv`] and
//! the `gemm` crate.
//!
//! Each module is one op: its forward on `Flex`, and its backward on `Autodiff<Flex>`. The
//! callers (`zm-model`'s `ops`, `zm-train`'s optimizer) decide when an op runs here; every
//! function below takes plain burn tensors (or slices) and assumes the caller checked the
//! device ([`device::is_flex`]) and, where a module says so, the CPU
//! ([`device::packed_available`]).
//!
//! - [`linear`]: a linear layer (and any product of two matrices) as one strided product per
//!   direction.
//! - [`dropout`]: the keep-masks drawn in parallel by ChaCha8, which every fused op draws too.
//! - [`attention_core`]: `dropout(softmax(q·kᵀ/√d_head + key_bias)) · v` over all heads.
//! - [`residual_norm`]: post-norm's `norm(x + mask ⊙ branch)`.
//! - [`bias_relu_dropout`]: the feed-forward block's `dropout(relu(h + bias))`.
//! - [`conv`]: ResNet's convolutions on [`zm_conv`].
//! - [`basic_block`]: ResNet's basic block with folded frozen batch norms.
//! - [`stem`]: ResNet's stem (convolution, ReLU, max-pool) with a folded frozen batch norm.
//! - [`adamw`]: one fused AdamW step per parameter.
//! - [`packed`]: ACT's transformer pieces at inference on zm-sgemm, weights packed once, on
//!   host slices (`zm-infer`'s deploy path).

#![deny(clippy::undocumented_unsafe_blocks, clippy::missing_safety_doc)]

pub mod adamw;
pub mod attention_core;
pub mod basic_block;
pub mod bias_relu_dropout;
mod channels_last;
pub mod conv;
pub mod device;
pub mod dropout;
pub mod linear;
pub mod packed;
pub mod residual_norm;
pub mod stem;
