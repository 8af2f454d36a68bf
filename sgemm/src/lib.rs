//! zeromimic-rs's own single-precision matrix product, `C = epilogue(C, A·B)`, with a register
//! tile for each of AVX-512, AVX2 + FMA and aarch64 NEON ([`Isa`], chosen at run time).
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
//! - One 6×64 tile per call (on AVX-512, 24 zmm accumulators, 10 loads per 24 FMAs; on AVX2
//!   and NEON, four 6×16 sub-tiles), blocked so that a `KC×64` weight panel stays in L1 while
//!   a block of rows passes over it. The panels are the same for every ISA.
//! - The epilogue (bias, residual, ReLU) is applied as the tile is stored, so the output is
//!   written once instead of being initialized, accumulated and clamped in three passes.
//!
//! The ISA is the best the CPU has, or the one `ZM_ISA` forces ([`active_isa`]). With
//! [`Isa::Scalar`] (forced, or a CPU with none of the three), [`PackedRhs::new`] returns `None`
//! and the callers keep their reference paths (the `gemm` crate, burn's ops).

#![deny(clippy::undocumented_unsafe_blocks, clippy::missing_safety_doc)]

mod driver;
mod isa;
mod operands;
mod out;
mod pack;
mod tile;
#[cfg(target_arch = "aarch64")]
mod tile_neon;
#[cfg(target_arch = "x86_64")]
mod tile_x86;

pub use driver::{gemm, gemm_on_this_thread};
pub use isa::{
    ISA_ENV, Isa, IsaError, active_isa, init_isa, on_each_isa, packed_available, set_isa,
};
pub use operands::{Epilogue, Lhs, Run};
pub use out::Out;
pub use pack::PackedRhs;

/// Columns per packed panel: four AVX-512 vectors, four 16-column sub-tiles elsewhere.
pub const NR: usize = 64;
/// Rows per register tile.
pub const MR: usize = 6;
/// Depth of one pass over a weight panel: `KC × NR` floats (32 KiB) fit in L1 beside the rows.
const KC: usize = 128;
/// Depth of one pass when `B` is a single panel: its `NARROW_KC × NR` block (512 KiB) sits in
/// L2 while each row streams 8 KiB at a time. Measured on a 2048 × 10240 × 16 product
/// (`examples/gflops.rs`): 57 ms at `KC`'s depth, 25 ms at the whole depth, 9.2 ms here (one
/// thread, AVX-512).
const NARROW_KC: usize = 2048;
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
