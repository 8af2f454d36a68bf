//! The deploy path's own fast pieces, each checked against the burn module it replaces.
//!
//! - [`conv`]: channels-last convolutions with folded norm and fused epilogue, on `gemm`.
//! - [`trunk`]: ACT's frozen-BN ResNet-18 on them.
//! - [`act`]: ACT inference with that trunk ([`ActNetwork`]).

pub mod act;
pub mod conv;
pub mod trunk;

pub use act::ActNetwork;
