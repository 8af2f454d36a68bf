//! The product checked against a naive triple loop on every ISA this CPU has: ragged shapes,
//! reused buffers, the epilogue, in-place runs and the bounds checks; and every ISA's tile
//! against the portable one.

use super::*;
use crate::tile::{Start, TileEnd, tile_6x64_portable, tile_for};

/// `b` packed under `isa`: `None` exactly under [`Isa::Scalar`], whose callers keep their
/// reference paths.
fn packed(isa: Isa, b: &[f32], k: usize, n: usize) -> Option<PackedRhs> {
    let rhs = PackedRhs::new(b, k, n);
    assert_eq!(rhs.is_none(), isa == Isa::Scalar, "{isa}");
    if rhs.is_some() {
        zm_test_support::ran_isa("zm-sgemm products", isa.name());
    }
    rhs
}

fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let mut c = vec![0.0; m * n];
    for i in 0..m {
        for p in 0..k {
            for j in 0..n {
                c[i * n + j] += a[i * k + p] * b[p * n + j];
            }
        }
    }
    c
}

fn values(len: usize, salt: usize) -> Vec<f32> {
    (0..len)
        .map(|i| ((i * 7919 + salt * 104_729) % 1013) as f32 / 1013.0 - 0.5)
        .collect()
}

fn worst(got: &[f32], want: &[f32]) -> f32 {
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs())
        .fold(0.0, f32::max)
}

const ONE_RUN: [Run; 1] = [Run {
    offset: 0,
    rhs_row: 0,
}];

#[test]
fn dense_products_match_the_naive_sum_at_ragged_shapes() {
    on_each_isa(dense_products_on);
}

fn dense_products_on(isa: Isa) {
    // Ragged in every dimension: partial tiles, partial panels, several KC, MC and panel
    // group blocks, and shapes large enough to split across threads.
    for &(m, k, n) in &[
        (1, 1, 1),
        (7, 3, 65),
        (37, 130, 100),
        (200, 300, 64),
        (400, 257, 130),
        (50, 40, 600),
    ] {
        let (a, b) = (values(m * k, 1), values(k * n, 2));
        let Some(rhs) = packed(isa, &b, k, n) else {
            return;
        };
        let mut want = naive(&a, &b, m, k, n);
        want.iter_mut().for_each(|v| *v += 1.0);
        let mut got = vec![1.0; m * n];
        let offsets = Lhs::dense_offsets(m, k);
        let lhs = Lhs {
            data: &a,
            row_offsets: &offsets,
            runs: &ONE_RUN,
            run_len: k,
        };
        gemm(&lhs, &rhs.clone(), &mut got, n, Epilogue::default());
        assert!(worst(&got, &want) < 1e-4, "{m}x{k}x{n}");
    }
}

#[test]
fn packing_into_a_used_larger_buffer_gives_the_same_product() {
    on_each_isa(repacking_on);
}

fn repacking_on(isa: Isa) {
    // A larger earlier pack leaves its values (and a longer length) behind; the new pack
    // must be laid out afresh over them, ragged last panel included.
    let (m, k, n) = (9, 20, 70);
    let (a, b) = (values(m * k, 3), values(k * n, 4));
    let Some(big) = packed(isa, &values(40 * 128, 9), 40, 128) else {
        return;
    };
    let rhs = PackedRhs::from_rows_in(big.into_buffer(), k, n, |p, row| {
        row.copy_from_slice(&b[p * n..(p + 1) * n])
    })
    .expect("packed above");
    let mut got = vec![0.0; m * n];
    let offsets = Lhs::dense_offsets(m, k);
    let lhs = Lhs {
        data: &a,
        row_offsets: &offsets,
        runs: &ONE_RUN,
        run_len: k,
    };
    gemm(&lhs, &rhs, &mut got, n, Epilogue::default());
    assert!(worst(&got, &naive(&a, &b, m, k, n)) < 1e-4);
}

#[test]
fn the_epilogue_adds_bias_and_residual_then_clamps() {
    on_each_isa(epilogue_on);
}

fn epilogue_on(isa: Isa) {
    for &(m, k, n) in &[(5, 7, 70), (300, 200, 128), (13, 1, 64)] {
        let (a, b) = (values(m * k, 5), values(k * n, 6));
        let (bias, residual) = (values(n, 7), values(m * n, 8));
        let Some(rhs) = packed(isa, &b, k, n) else {
            return;
        };
        let want: Vec<f32> = naive(&a, &b, m, k, n)
            .iter()
            .enumerate()
            .map(|(i, v)| (v + bias[i % n] + residual[i]).max(0.0))
            .collect();
        // Stale contents must not leak in: C is write-only under a bias.
        let mut got = vec![f32::NAN; m * n];
        let offsets = Lhs::dense_offsets(m, k);
        let lhs = Lhs {
            data: &a,
            row_offsets: &offsets,
            runs: &ONE_RUN,
            run_len: k,
        };
        let epilogue = Epilogue {
            bias: Some(&bias),
            residual: Some(&residual),
            relu: true,
        };
        gemm(&lhs, &rhs, &mut got, n, epilogue);
        assert!(worst(&got, &want) < 1e-4, "{m}x{k}x{n}");
        assert!(got.iter().all(|v| *v >= 0.0));
    }
}

#[test]
fn runs_read_rows_in_place_like_a_strided_matrix() {
    on_each_isa(runs_on);
}

fn runs_on(isa: Isa) {
    // Two runs of 3 over rows 10 apart: the same as the dense 6-column matrix.
    let (m, n) = (9, 70);
    let data = values(200, 3);
    let b = values(6 * n, 4);
    let Some(rhs) = packed(isa, &b, 6, n) else {
        return;
    };
    let offsets: Vec<usize> = (0..m).map(|i| 2 * i).collect();
    let runs = [
        Run {
            offset: 0,
            rhs_row: 0,
        },
        Run {
            offset: 10,
            rhs_row: 3,
        },
    ];
    let dense: Vec<f32> = (0..m)
        .flat_map(|i| {
            let r = &data[2 * i..];
            [r[0], r[1], r[2], r[10], r[11], r[12]]
        })
        .collect();
    let want = naive(&dense, &b, m, 6, n);
    let mut got = vec![0.0; m * n];
    let lhs = Lhs {
        data: &data,
        row_offsets: &offsets,
        runs: &runs,
        run_len: 3,
    };
    gemm(&lhs, &rhs, &mut got, n, Epilogue::default());
    assert!(worst(&got, &want) < 1e-5);
}

#[test]
#[should_panic(expected = "run past A")]
fn a_run_past_the_data_is_refused() {
    // Packed under the best ISA; the bounds are checked before any tile runs.
    let Some(rhs) = PackedRhs::new(&[1.0; 4], 2, 2) else {
        panic!("run past A (ZM_ISA=scalar: nothing packed)");
    };
    let data = [0.0; 3];
    let lhs = Lhs {
        data: &data,
        row_offsets: &[0, 2],
        runs: &ONE_RUN,
        run_len: 2,
    };
    gemm(&lhs, &rhs, &mut [0.0; 4], 2, Epilogue::default());
}

/// Every ISA's tile gives the portable tile's sums (to rounding: the portable one does not
/// fuse its multiply-adds), and the SIMD tiles give each other's bit for bit, for each start
/// and clamp.
#[test]
fn every_tile_matches_the_portable_one() {
    let kc = 37;
    let rows: Vec<Vec<f32>> = (0..MR).map(|r| values(kc, 20 + r)).collect();
    let a: [*const f32; MR] = std::array::from_fn(|r| rows[r].as_ptr());
    let b = values(kc * NR, 30);
    let (ldc, bias, residual) = (NR + 5, values(NR, 31), values(MR * (NR + 5), 32));
    let starts = [
        Start::Accumulate,
        Start::Bias {
            bias: bias.as_ptr(),
            residual: None,
        },
        Start::Bias {
            bias: bias.as_ptr(),
            residual: Some(residual.as_ptr()),
        },
    ];
    for (start, relu, blocks) in starts
        .into_iter()
        .flat_map(|s| [(s, false), (s, true)])
        .flat_map(|(s, relu)| (1..=NR / tile::SUB).map(move |w| (s, relu, w)))
    {
        let end = TileEnd { start, relu };
        let run = |tile: tile::Tile| {
            let mut c = values(MR * ldc, 33);
            // SAFETY: every row holds `kc`, `b` holds `kc × NR`, `c`, the bias and the
            // residual hold `MR` rows of `NR` at stride `ldc`; each tile is run only
            // under an ISA this CPU has.
            unsafe { tile(kc, a, b.as_ptr(), c.as_mut_ptr(), ldc, end, blocks) };
            c
        };
        let want = run(tile_6x64_portable);
        let mut simd: Option<Vec<f32>> = None;
        for isa in Isa::available().into_iter().filter(|&i| i != Isa::Scalar) {
            let got = run(tile_for(isa));
            assert!(
                worst(&got, &want) < 1e-5,
                "{isa} relu={relu} blocks={blocks}"
            );
            // Columns past the blocks are left as they were.
            let untouched = values(MR * ldc, 33);
            for r in 0..MR {
                let past = r * ldc + blocks * tile::SUB..r * ldc + ldc;
                assert_eq!(
                    got[past.clone()],
                    untouched[past],
                    "{isa} wrote past its blocks"
                );
            }
            if let Some(first) = &simd {
                assert_eq!(first, &got, "{isa} differs from the first SIMD tile");
            }
            simd = Some(got);
            zm_test_support::ran_isa("zm-sgemm tiles", isa.name());
        }
        zm_test_support::ran_isa("zm-sgemm tiles", "scalar");
    }
}
