//! The driver: [`gemm`]'s bounds checks, the split of rows across rayon's threads, and the
//! serial blocking loop that walks `KC × NR` panels over blocks of rows, tile by tile.

use rayon::prelude::*;

use crate::tile::{SUB, Start, TileEnd, tile_for};
use crate::{
    Epilogue, KC, Lhs, MC, MR, NARROW_KC, NC_PANELS, NR, Out, PARALLEL_MIN_MACS, PackedRhs,
    active_isa,
};

/// `c[i, j] = epilogue(Σ_runs Σ_p lhs(i, run, p) · B[run.rhs_row + p, j])` for the
/// `lhs.row_offsets.len()` rows of `c` (row stride `ldc ≥ n`), on rayon's threads when the
/// product is large. [`Epilogue::default`] accumulates: `c += A·B`.
///
/// Panics when a run reads past `lhs.data` or past `B`, or `c`, the bias or the residual is
/// too short: the callers build these from shapes they have checked, so a violation is a bug,
/// not bad input.
pub fn gemm(lhs: &Lhs<'_>, rhs: &PackedRhs, c: &mut [f32], ldc: usize, epilogue: Epilogue<'_>) {
    gemm_with(lhs, rhs, c, ldc, epilogue, true);
}

/// [`gemm`] without splitting it across threads: for callers that already run on every thread
/// (one product per attention head, per Winograd block).
pub fn gemm_on_this_thread(
    lhs: &Lhs<'_>,
    rhs: &PackedRhs,
    c: &mut [f32],
    ldc: usize,
    epilogue: Epilogue<'_>,
) {
    gemm_with(lhs, rhs, c, ldc, epilogue, false);
}

fn gemm_with(
    lhs: &Lhs<'_>,
    rhs: &PackedRhs,
    c: &mut [f32],
    ldc: usize,
    epilogue: Epilogue<'_>,
    split: bool,
) {
    let m = lhs.row_offsets.len();
    let n = rhs.n();
    let c_len = m.saturating_sub(1) * ldc + n;
    assert!(ldc >= n && c.len() >= c_len, "c too short");
    assert!(
        epilogue.bias.is_none_or(|b| b.len() == n),
        "bias is not n long"
    );
    assert!(
        epilogue.residual.is_none_or(|r| r.len() >= c_len),
        "residual too short"
    );
    for run in lhs.runs {
        assert!(run.rhs_row + lhs.run_len <= rhs.k(), "run past B");
    }
    let reach = lhs.runs.iter().map(|r| r.offset).max().unwrap_or(0) + lhs.run_len;
    assert!(
        lhs.row_offsets.iter().all(|&o| o + reach <= lhs.data.len()),
        "run past A"
    );
    if m == 0 || n == 0 {
        return;
    }
    let start = match epilogue.bias {
        Some(bias) => Start::Bias {
            bias: bias.as_ptr(),
            residual: epilogue.residual.map(<[f32]>::as_ptr),
        },
        None => Start::Accumulate,
    };
    let out = Out::new(c);
    let empty = lhs.run_len == 0 || lhs.runs.is_empty();
    let macs = m * n * lhs.run_len * lhs.runs.len();
    let threads = rayon::current_num_threads();
    if empty || !split || threads == 1 || macs < PARALLEL_MIN_MACS {
        let target = Target {
            c: out.get(),
            ldc,
            start,
            relu: epilogue.relu,
        };
        // SAFETY: bounds checked above; `c` is borrowed mutably for the call.
        unsafe { serial(lhs, rhs, target) };
        return;
    }
    let per = m.div_ceil(threads).div_ceil(MR) * MR;
    (0..m.div_ceil(per)).into_par_iter().for_each(|t| {
        let rows = per * t..(per * (t + 1)).min(m);
        let part = Lhs {
            row_offsets: &lhs.row_offsets[rows.clone()],
            ..*lhs
        };
        let skip = rows.start * ldc;
        // SAFETY: `skip` is inside `c` and the residual (checked above); the threads write
        // disjoint row ranges of `c`.
        let target = unsafe {
            Target {
                c: out.get().add(skip),
                ldc,
                start: start.skip(skip),
                relu: epilogue.relu,
            }
        };
        // SAFETY: as above.
        unsafe { serial(&part, rhs, target) };
    });
}

/// The output a [`serial`] call writes.
#[derive(Clone, Copy)]
struct Target {
    c: *mut f32,
    ldc: usize,
    start: Start,
    relu: bool,
}

/// [`gemm`] on the calling thread.
///
/// # Safety
/// The bounds `gemm` checks hold for `target`, and nothing else writes its rows meanwhile.
unsafe fn serial(lhs: &Lhs<'_>, rhs: &PackedRhs, target: Target) {
    let m = lhs.row_offsets.len();
    let (k, n) = (rhs.k(), rhs.n());
    let panels = n.div_ceil(NR);
    let base = lhs.data.as_ptr();
    let Target {
        c,
        ldc,
        start,
        relu,
    } = target;
    if lhs.run_len == 0 || lhs.runs.is_empty() {
        // No products: the epilogue alone.
        // SAFETY: the caller's contract.
        unsafe { epilogue_only(m, n, target) };
        return;
    }
    let last_run = lhs.runs.len() - 1;
    let tile_6x64 = tile_for(active_isa());
    // With one panel nothing reuses a block of rows across panels, and `KC`'s short runs of
    // each row (512 bytes) starve the prefetcher when the rows stream from memory (a batch-1
    // temporal convolution's 84 MB weight): one panel takes deeper passes.
    let depth_step = if panels == 1 { NARROW_KC } else { KC };
    let mut edge = [0.0f32; MR * NR];
    for block in (0..m).step_by(MC) {
        let block_rows = MC.min(m - block);
        for group in (0..panels).step_by(NC_PANELS) {
            for (run_index, run) in lhs.runs.iter().enumerate() {
                for depth in (0..lhs.run_len).step_by(depth_step) {
                    let kc = depth_step.min(lhs.run_len - depth);
                    let first = run_index == 0 && depth == 0;
                    let finish = TileEnd {
                        start: if first { start } else { Start::Accumulate },
                        relu: relu && run_index == last_run && depth + kc == lhs.run_len,
                    };
                    for panel in group..(group + NC_PANELS).min(panels) {
                        let cols = NR.min(n - panel * NR);
                        let b = rhs.panels()[(panel * k + run.rhs_row + depth) * NR..].as_ptr();
                        for tile in (0..block_rows).step_by(MR) {
                            let rows = MR.min(block_rows - tile);
                            let row0 = block + tile;
                            // Rows past the end repeat the last real row; their sums are
                            // dropped.
                            let a: [*const f32; MR] = std::array::from_fn(|r| {
                                let i = row0 + r.min(rows - 1);
                                // SAFETY: in bounds by gemm's `run past A` check.
                                unsafe { base.add(lhs.row_offsets[i] + run.offset + depth) }
                            });
                            let at = row0 * ldc + panel * NR;
                            // SAFETY: `a` rows hold `kc` values and `b` holds `kc × NR`
                            // (checked by gemm); a full tile is MR × NR at stride `ldc` inside
                            // `c` (and the residual), else the local `edge` buffer is used.
                            unsafe {
                                if rows == MR && cols == NR {
                                    let end = finish.at(at, panel * NR);
                                    tile_6x64(kc, a, b, c.add(at), ldc, end, NR / SUB);
                                } else {
                                    edge.fill(0.0);
                                    let plain = TileEnd {
                                        start: Start::Accumulate,
                                        relu: false,
                                    };
                                    let blocks = cols.div_ceil(SUB);
                                    let edge_c = edge.as_mut_ptr();
                                    tile_6x64(kc, a, b, edge_c, NR, plain, blocks);
                                    let (c, ldc) = (c.add(at), ldc);
                                    finish.scalar(&edge, rows, cols, c, ldc, at, panel * NR);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `C = epilogue(C)` when there is nothing to multiply (`k` = 0).
///
/// # Safety
/// As [`serial`].
unsafe fn epilogue_only(m: usize, n: usize, target: Target) {
    let zeros = [0.0f32; MR * NR];
    let end = TileEnd {
        start: target.start,
        relu: target.relu,
    };
    for row in (0..m).step_by(MR) {
        for col in (0..n).step_by(NR) {
            let at = row * target.ldc + col;
            let (rows, cols) = (MR.min(m - row), NR.min(n - col));
            // SAFETY: the caller's contract.
            unsafe { end.scalar(&zeros, rows, cols, target.c.add(at), target.ldc, at, col) };
        }
    }
}
