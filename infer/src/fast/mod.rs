//! The deploy path's own fast pieces, each checked against the burn module it replaces.
//!
//! - [`sgemm`]: the packed matrix product (AVX-512, AVX2 + FMA, NEON) on pre-packed weights that the others run on.
//! - [`conv`]: frozen batch norm folded into [`zm_conv`]'s channels-last convolutions.
//! - [`trunk`]: ACT's frozen-BN ResNet-18 on them.
//! - [`transformer`]: ACT's encoder, decoder and action head on it (the packed pieces are
//!   [`zm_kernels::packed`]; this module reads the ACT module into them).
//! - [`act`]: ACT inference with that trunk ([`ActNetwork`]).

pub use zm_sgemm as sgemm;

pub mod act;
pub mod conv;
pub mod transformer;
pub mod trunk;

pub use act::ActNetwork;
