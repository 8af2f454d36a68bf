//! The x86-64 register tiles: AVX-512's 6×64 in 24 zmm accumulators, and AVX2's four 6×16
//! sub-tiles in 12 ymm accumulators each (16 ymm registers: 12 sums, 2 panel loads, 1
//! broadcast). Both do one fused multiply-add per product in the same order over `p`, so
//! they give the same sums bit for bit.

use std::arch::x86_64::*;

use crate::tile::{SUB, TileEnd, lanes, store_lanes};
use crate::{MR, NR};

/// The AVX-512 tile, `blocks` zmm columns wide.
///
/// # Safety
/// AVX-512F is available; the rest as [`crate::tile::Tile`].
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn tile_6x64_avx512(
    kc: usize,
    a: [*const f32; MR],
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    end: TileEnd,
    blocks: usize,
) {
    // SAFETY: the caller's contract.
    unsafe {
        match blocks {
            1 => tile_avx512::<1>(kc, a, b, c, ldc, end),
            2 => tile_avx512::<2>(kc, a, b, c, ldc, end),
            3 => tile_avx512::<3>(kc, a, b, c, ldc, end),
            _ => tile_avx512::<4>(kc, a, b, c, ldc, end),
        }
    }
}

/// The AVX-512 tile with `V` zmm accumulators per row (a constant, so they stay in registers).
///
/// # Safety
/// As [`tile_6x64_avx512`].
#[target_feature(enable = "avx512f")]
unsafe fn tile_avx512<const V: usize>(
    kc: usize,
    a: [*const f32; MR],
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    end: TileEnd,
) {
    let mut acc = [[_mm512_setzero_ps(); V]; MR];
    for p in 0..kc {
        // SAFETY: the caller's contract.
        unsafe {
            let row = b.add(p * NR);
            let mut lanes = [_mm512_setzero_ps(); V];
            for (v, lane) in lanes.iter_mut().enumerate() {
                *lane = _mm512_loadu_ps(row.add(v * 16));
            }
            for (r, sums) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*a[r].add(p));
                for (sum, &lane) in sums.iter_mut().zip(&lanes) {
                    *sum = _mm512_fmadd_ps(av, lane, *sum);
                }
            }
        }
    }
    for (r, lanes) in acc.iter().enumerate() {
        for (v, &sum) in lanes.iter().enumerate() {
            // SAFETY: the caller's contract.
            unsafe { store_lanes(end, sum, c, r * ldc + v * 16, v * 16) };
        }
    }
}

/// The AVX2 tile: the panel's four 16-column quarters in turn, each over all `kc` rows (the
/// six `a` rows stay in L1 between quarters).
///
/// # Safety
/// AVX2 and FMA are available; the rest as [`crate::tile::Tile`].
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn tile_6x64_avx2(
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
        let mut acc = [[_mm256_setzero_ps(); 2]; MR];
        for p in 0..kc {
            // SAFETY: the caller's contract.
            unsafe {
                let row = b.add(p * NR + col);
                let b0 = _mm256_loadu_ps(row);
                let b1 = _mm256_loadu_ps(row.add(8));
                for r in 0..MR {
                    let av = _mm256_broadcast_ss(&*a[r].add(p));
                    acc[r][0] = _mm256_fmadd_ps(av, b0, acc[r][0]);
                    acc[r][1] = _mm256_fmadd_ps(av, b1, acc[r][1]);
                }
            }
        }
        for (r, lanes) in acc.iter().enumerate() {
            for (v, &sum) in lanes.iter().enumerate() {
                let at = col + v * 8;
                // SAFETY: the caller's contract.
                unsafe { store_lanes(end, sum, c, r * ldc + at, at) };
            }
        }
    }
}

lanes!(
    __m512,
    _mm512_loadu_ps,
    _mm512_add_ps,
    _mm512_max_ps,
    _mm512_setzero_ps(),
    _mm512_storeu_ps
);
lanes!(
    __m256,
    _mm256_loadu_ps,
    _mm256_add_ps,
    _mm256_max_ps,
    _mm256_setzero_ps(),
    _mm256_storeu_ps
);
