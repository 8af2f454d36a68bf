//! The aarch64 Advanced SIMD tile: the panel's four 16-column quarters in turn, each a 6×16
//! sub-tile in 24 q-register accumulators (32 registers: 24 sums, 4 panel loads, the
//! broadcasts). One fused multiply-add per product in the same order over `p`, as on x86-64.

use std::arch::aarch64::*;

use crate::tile::{SUB, TileEnd, lanes, store_lanes};
use crate::{MR, NR};

/// The NEON tile.
///
/// # Safety
/// NEON is available; the rest as [`crate::tile::Tile`].
#[target_feature(enable = "neon")]
pub(crate) unsafe fn tile_6x64_neon(
    kc: usize,
    a: [*const f32; MR],
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    end: TileEnd,
    blocks: usize,
) {
    for quarter in 0..blocks.min(NR / SUB) {
        let col = quarter * SUB;
        let mut acc = [[vdupq_n_f32(0.0); 4]; MR];
        for p in 0..kc {
            // SAFETY: the caller's contract.
            unsafe {
                let row = b.add(p * NR + col);
                let b0 = vld1q_f32(row);
                let b1 = vld1q_f32(row.add(4));
                let b2 = vld1q_f32(row.add(8));
                let b3 = vld1q_f32(row.add(12));
                for r in 0..MR {
                    let av = vld1q_dup_f32(a[r].add(p));
                    acc[r][0] = vfmaq_f32(acc[r][0], av, b0);
                    acc[r][1] = vfmaq_f32(acc[r][1], av, b1);
                    acc[r][2] = vfmaq_f32(acc[r][2], av, b2);
                    acc[r][3] = vfmaq_f32(acc[r][3], av, b3);
                }
            }
        }
        for (r, lanes) in acc.iter().enumerate() {
            for (v, &sum) in lanes.iter().enumerate() {
                let at = col + v * 4;
                // SAFETY: the caller's contract.
                unsafe { store_lanes(end, sum, c, r * ldc + at, at) };
            }
        }
    }
}

lanes!(
    float32x4_t,
    vld1q_f32,
    vaddq_f32,
    vmaxq_f32,
    vdupq_n_f32(0.0),
    vst1q_f32
);
