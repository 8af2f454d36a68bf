//! zeromimic-rs's own single-precision matrix product, `C = epilogue(C, A·B)`, for CPUs
//! with AVX-512.
//!
//! Why not the `gemm` crate (under burn flex): on ACT's shapes it reached only about half of
//! what the PyTorch peer's MKL reaches on the same CPU, and that gap was most of ACT's
//! latency (`infer/bench/ratio.sh act` measures the whole network against the peer). This
//! product closes most of it by four choices:
//!
//! - The right-hand side (the network's weights) is packed once at load time into 64-byte
//!   aligned panels of [`NR`] columns ([`PackedRhs`]); nothing is packed per call.
//! - The left-hand side is never packed: the kernel broadcasts straight from [`MR`] row
//!   pointers. So a row may start anywhere, which lets a convolution read its patches in place
//!   from the (padded) channels-last input, one run per kernel row, with no im2col.
//! - One 6×64 register tile (24 accumulators, 10 loads per 24 FMAs), blocked so that a
//!   `KC×64` weight panel stays in L1 while a block of rows passes over it.
//! - The epilogue (bias, residual, ReLU) is applied as the tile is stored, so the output is
//!   written once instead of being initialized, accumulated and clamped in three passes.
//!
//! Where AVX-512 is missing, [`PackedRhs::new`] returns `None` and the callers keep the
//! `gemm` crate (whose kernels cover NEON and AVX2).

#![deny(clippy::undocumented_unsafe_blocks, clippy::missing_safety_doc)]

mod driver;
mod operands;
mod out;
mod pack;
mod tile;

pub use driver::{gemm, gemm_on_this_thread};
pub use operands::{Epilogue, Lhs, Run};
pub use out::Out;
pub use pack::{PackedRhs, avx512_available};

/// Columns per packed panel: four 16-lane vectors.
pub const NR: usize = 64;
/// Rows per register tile.
pub const MR: usize = 6;
/// Depth of one pass over a weight panel: `KC × NR` floats (32 KiB) fit in L1 beside the rows.
const KC: usize = 128;
/// Rows per block: a block's `KC`-long row slices (96 KiB) stay in L2 while every panel of
/// a group passes over them.
const MC: usize = 192;
/// Panels per group: the C block of a group (`MC × 8·NR`, 384 KiB) stays in L2 across the
/// `KC` steps.
const NC_PANELS: usize = 8;
/// Below this many multiply-adds a product runs on the calling thread (splitting costs more).
const PARALLEL_MIN_MACS: usize = 1 << 21;
/// Floats per 64-byte cache line.
const LANES_PER_LINE: usize = 16;

#[cfg(test)]
mod tests;
