//! The deploy path's own fast pieces, each checked against the burn module it replaces.
//!
//! - [`sgemm`]: the AVX-512 matrix product on pre-packed weights that the others run on.
//! - [`conv`]: channels-last convolutions with folded norm and fused epilogue.
//! - [`winograd`]: 3×3 stride-1 convolutions by Winograd's F(2×2, 3×3) on it.
//! - [`trunk`]: ACT's frozen-BN ResNet-18 on them.
//! - [`transformer`]: ACT's encoder, decoder and action head on it.
//! - [`act`]: ACT inference with that trunk ([`ActNetwork`]).

pub use zm_sgemm as sgemm;

pub mod act;
pub mod conv;
pub mod transformer;
pub mod trunk;
pub mod winograd;

pub use act::ActNetwork;
