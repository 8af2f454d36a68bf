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

use rayon::prelude::*;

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

/// `B` (`k × n`, row-major) as panels of [`NR`] columns, each `k × NR`, zero-padded.
#[derive(Debug)]
pub struct PackedRhs {
    /// The panels start at `start`, the first 64-byte boundary: unaligned, every one of the
    /// kernel's 64-byte loads would straddle two cache lines.
    data: Vec<f32>,
    start: usize,
    k: usize,
    n: usize,
}

impl PackedRhs {
    /// Pack `b`, or `None` when this CPU has no AVX-512 (use the `gemm` crate instead).
    pub fn new(b: &[f32], k: usize, n: usize) -> Option<Self> {
        assert_eq!(b.len(), k * n, "rhs is not k × n");
        Self::from_rows(k, n, |p, row| row.copy_from_slice(&b[p * n..(p + 1) * n]))
    }

    /// Pack the `k × n` matrix whose element `(p, j)` is `value(p, j)` (a transposed or
    /// strided view, say), or `None` without AVX-512.
    pub fn from_fn(k: usize, n: usize, value: impl Fn(usize, usize) -> f32) -> Option<Self> {
        if !avx512_available() {
            return None;
        }
        let panels = n.div_ceil(NR);
        let mut data = vec![0.0; panels * k * NR + LANES_PER_LINE];
        let start = data.as_ptr().align_offset(64).min(LANES_PER_LINE);
        for panel in 0..panels {
            let cols = NR.min(n - panel * NR);
            for p in 0..k {
                let dst = &mut data[start + (panel * k + p) * NR..][..cols];
                for (j, d) in dst.iter_mut().enumerate() {
                    *d = value(p, panel * NR + j);
                }
            }
        }
        Some(Self { data, start, k, n })
    }

    /// Pack the `k × n` matrix whose row `p` `fill(p, row)` writes (every value of `row`), or
    /// `None` without AVX-512. For rows gathered from several places (convolution patches):
    /// each row is assembled once, then copied into its panels in [`NR`]-wide slices.
    pub fn from_rows(k: usize, n: usize, fill: impl Fn(usize, &mut [f32])) -> Option<Self> {
        Self::from_rows_in(Vec::new(), k, n, fill)
    }

    /// [`PackedRhs::from_rows`] into `buffer`'s allocation (grown when short; its old values
    /// are overwritten), for products repacked block after block: no fresh, zeroed buffer
    /// per block. [`PackedRhs::into_buffer`] gives it back.
    pub fn from_rows_in(
        mut data: Vec<f32>,
        k: usize,
        n: usize,
        fill: impl Fn(usize, &mut [f32]),
    ) -> Option<Self> {
        if !avx512_available() {
            return None;
        }
        let panels = n.div_ceil(NR);
        let len = panels * k * NR + LANES_PER_LINE;
        if data.len() < len {
            data.resize(len, 0.0);
        }
        data.truncate(len);
        let start = data.as_ptr().align_offset(64).min(LANES_PER_LINE);
        if !n.is_multiple_of(NR) {
            // The last panel's columns past `n` only feed output columns that are never
            // stored, but stay zero as in a fresh pack (stale NaNs would be harmless, not clean).
            for p in 0..k {
                data[start + ((panels - 1) * k + p) * NR..][n % NR..NR].fill(0.0);
            }
        }
        let mut row = vec![0.0; n];
        for p in 0..k {
            fill(p, &mut row);
            for (panel, cols) in row.chunks(NR).enumerate() {
                data[start + (panel * k + p) * NR..][..cols.len()].copy_from_slice(cols);
            }
        }
        Some(Self { data, start, k, n })
    }

    /// The buffer, for [`PackedRhs::from_rows_in`].
    pub fn into_buffer(self) -> Vec<f32> {
        self.data
    }

    /// Rows of `B`.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Columns of `B`.
    pub fn n(&self) -> usize {
        self.n
    }

    fn panels(&self) -> &[f32] {
        &self.data[self.start..]
    }
}

impl Clone for PackedRhs {
    /// A fresh buffer has its own alignment, so the panels are laid out again.
    fn clone(&self) -> Self {
        let panels = &self.panels()[..self.data.len() - LANES_PER_LINE];
        let mut data = vec![0.0; self.data.len()];
        let start = data.as_ptr().align_offset(64).min(LANES_PER_LINE);
        data[start..start + panels.len()].copy_from_slice(panels);
        Self {
            data,
            start,
            k: self.k,
            n: self.n,
        }
    }
}

/// Whether this CPU runs the packed product (AVX-512F); without it [`PackedRhs`] is never made.
pub fn avx512_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One stretch of every left-hand row: row `i` reads `data[row_offsets[i] + offset ..][..len]`
/// against rows `rhs_row ..` of `B`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    /// Added to every row's offset.
    pub offset: usize,
    /// First row of `B` it multiplies.
    pub rhs_row: usize,
}

/// The left-hand side: `m` rows that start at `row_offsets` in `data`, each read as `runs`
/// of `run_len` values (a dense `m × k` matrix is one run of `k` at offsets `i·lda`).
#[derive(Debug, Clone, Copy)]
pub struct Lhs<'a> {
    /// The values the rows point into.
    pub data: &'a [f32],
    /// Where each row starts.
    pub row_offsets: &'a [usize],
    /// The stretches each row is read as.
    pub runs: &'a [Run],
    /// Length of every run.
    pub run_len: usize,
}

impl Lhs<'_> {
    /// Offsets of a dense row-major `m × _` matrix with row stride `lda`.
    pub fn dense_offsets(m: usize, lda: usize) -> Vec<usize> {
        (0..m).map(|i| i * lda).collect()
    }
}

/// What `C` becomes: `relu?(start + A·B)`, where `start` is `C`'s own contents, or with
/// `bias`, `bias[j] (+ residual[i, j])` (then `C`'s old contents are never read).
#[derive(Debug, Clone, Copy, Default)]
pub struct Epilogue<'a> {
    /// `[n]`: start from it instead of `C`.
    pub bias: Option<&'a [f32]>,
    /// Laid out as `C` (row stride `ldc`), added to the bias; ignored without one.
    pub residual: Option<&'a [f32]>,
    /// Clamp at 0 at the end.
    pub relu: bool,
}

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
    let n = rhs.n;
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
        assert!(run.rhs_row + lhs.run_len <= rhs.k, "run past B");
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

/// An output buffer's start, shared by threads that each write their own disjoint part of it
/// (rows of a product here, Winograd tiles in `zm-infer`). Whoever dereferences it promises
/// that the parts are disjoint and that the buffer outlives the threads.
#[derive(Debug, Clone, Copy)]
pub struct Out(*mut f32);

// SAFETY: a plain pointer; the dereferencing code upholds the disjointness contract above.
unsafe impl Send for Out {}
// SAFETY: as above.
unsafe impl Sync for Out {}

impl Out {
    /// The start of `buffer`.
    pub fn new(buffer: &mut [f32]) -> Self {
        Self(buffer.as_mut_ptr())
    }

    /// The pointer.
    pub fn get(self) -> *mut f32 {
        self.0
    }
}

/// Where a tile's sums start from.
#[derive(Clone, Copy)]
enum Start {
    /// `C`'s contents.
    Accumulate,
    /// `bias[j]`, plus `residual[i, j]` (laid out as `C`) when there is one.
    Bias {
        bias: *const f32,
        residual: Option<*const f32>,
    },
}

// SAFETY: read-only pointers into slices that outlive the `gemm` call.
unsafe impl Send for Start {}
// SAFETY: as above.
unsafe impl Sync for Start {}

impl Start {
    /// The same start for the part of `C` that begins `offset` values further on.
    ///
    /// # Safety
    /// `offset` stays inside the residual.
    unsafe fn skip(self, offset: usize) -> Self {
        match self {
            Start::Bias { bias, residual } => Start::Bias {
                bias,
                // SAFETY: the caller's contract.
                residual: residual.map(|r| unsafe { r.add(offset) }),
            },
            accumulate => accumulate,
        }
    }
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
    let (k, n) = (rhs.k, rhs.n);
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
    let mut edge = [0.0f32; MR * NR];
    for block in (0..m).step_by(MC) {
        let block_rows = MC.min(m - block);
        for group in (0..panels).step_by(NC_PANELS) {
            for (run_index, run) in lhs.runs.iter().enumerate() {
                for depth in (0..lhs.run_len).step_by(KC) {
                    let kc = KC.min(lhs.run_len - depth);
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
                                    tile_6x64(kc, a, b, c.add(at), ldc, end);
                                } else {
                                    edge.fill(0.0);
                                    let plain = TileEnd {
                                        start: Start::Accumulate,
                                        relu: false,
                                    };
                                    tile_6x64(kc, a, b, edge.as_mut_ptr(), NR, plain);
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

/// What a tile's store does: where its sums start and whether they are clamped.
#[derive(Clone, Copy)]
struct TileEnd {
    start: Start,
    relu: bool,
}

impl TileEnd {
    /// This end for the tile at `at` in `C` (column `col`): the bias and residual pointers
    /// moved to it.
    ///
    /// # Safety
    /// `at` and `col` are inside the residual and the bias.
    unsafe fn at(self, at: usize, col: usize) -> Self {
        let start = match self.start {
            Start::Bias { bias, residual } => Start::Bias {
                // SAFETY: the caller's contract.
                bias: unsafe { bias.add(col) },
                // SAFETY: the caller's contract.
                residual: residual.map(|r| unsafe { r.add(at) }),
            },
            accumulate => accumulate,
        };
        Self { start, ..self }
    }

    /// The store of an edge tile of `rows × cols` whose sums are in `sums` (stride `NR`),
    /// into `c` (stride `ldc`), for the tile at `at` in `C` and column `col`.
    ///
    /// # Safety
    /// `c` holds `rows` rows of `cols` at stride `ldc`; `at`/`col` as for [`TileEnd::at`].
    #[allow(clippy::too_many_arguments)]
    unsafe fn scalar(
        self,
        sums: &[f32],
        rows: usize,
        cols: usize,
        c: *mut f32,
        ldc: usize,
        at: usize,
        col: usize,
    ) {
        for r in 0..rows {
            for j in 0..cols {
                // SAFETY: the caller's contract.
                unsafe {
                    let dst = c.add(r * ldc + j);
                    let from = match self.start {
                        Start::Accumulate => *dst,
                        Start::Bias { bias, residual } => {
                            *bias.add(col + j) + residual.map_or(0.0, |p| *p.add(at + r * ldc + j))
                        }
                    };
                    let v = from + sums[r * NR + j];
                    *dst = if self.relu { v.max(0.0) } else { v };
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

/// `c[r, 0..64] = end(Σ_p a[r][p] · b[p, 0..64])` for the 6 rows.
///
/// # Safety
/// AVX-512F is available; every `a[r]` holds `kc` values, `b` holds `kc × NR`, `c` holds
/// `MR` rows of `NR` at stride `ldc`, and so do `end`'s bias (one row) and residual.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tile_6x64(
    kc: usize,
    a: [*const f32; MR],
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    end: TileEnd,
) {
    use std::arch::x86_64::*;
    let mut acc = [[_mm512_setzero_ps(); 4]; MR];
    for p in 0..kc {
        // SAFETY: the caller's contract.
        unsafe {
            let row = b.add(p * NR);
            let b0 = _mm512_loadu_ps(row);
            let b1 = _mm512_loadu_ps(row.add(16));
            let b2 = _mm512_loadu_ps(row.add(32));
            let b3 = _mm512_loadu_ps(row.add(48));
            for r in 0..MR {
                let av = _mm512_set1_ps(*a[r].add(p));
                acc[r][0] = _mm512_fmadd_ps(av, b0, acc[r][0]);
                acc[r][1] = _mm512_fmadd_ps(av, b1, acc[r][1]);
                acc[r][2] = _mm512_fmadd_ps(av, b2, acc[r][2]);
                acc[r][3] = _mm512_fmadd_ps(av, b3, acc[r][3]);
            }
        }
    }
    let zero = _mm512_setzero_ps();
    for (r, lanes) in acc.iter().enumerate() {
        for (v, sum) in lanes.iter().enumerate() {
            let offset = r * ldc + v * 16;
            // SAFETY: the caller's contract.
            unsafe {
                let from = match end.start {
                    Start::Accumulate => _mm512_loadu_ps(c.add(offset)),
                    Start::Bias { bias, residual } => {
                        let bias = _mm512_loadu_ps(bias.add(v * 16));
                        match residual {
                            Some(res) => _mm512_add_ps(bias, _mm512_loadu_ps(res.add(offset))),
                            None => bias,
                        }
                    }
                };
                let value = _mm512_add_ps(from, *sum);
                let value = if end.relu {
                    _mm512_max_ps(value, zero)
                } else {
                    value
                };
                _mm512_storeu_ps(c.add(offset), value);
            }
        }
    }
}

/// Never called: [`PackedRhs::new`] returns `None` off x86-64.
#[cfg(not(target_arch = "x86_64"))]
unsafe fn tile_6x64(
    _: usize,
    _: [*const f32; MR],
    _: *const f32,
    _: *mut f32,
    _: usize,
    _: TileEnd,
) {
    unreachable!("PackedRhs exists only with AVX-512")
}

#[cfg(test)]
mod tests {
    use super::*;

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
            let Some(rhs) = PackedRhs::new(&b, k, n) else {
                eprintln!("no AVX-512 here: the gemm crate path is used instead");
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
        // A larger earlier pack leaves its values (and a longer length) behind; the new pack
        // must be laid out afresh over them, ragged last panel included.
        let (m, k, n) = (9, 20, 70);
        let (a, b) = (values(m * k, 3), values(k * n, 4));
        let Some(big) = PackedRhs::new(&values(40 * 128, 9), 40, 128) else {
            return;
        };
        let rhs = PackedRhs::from_rows_in(big.into_buffer(), k, n, |p, row| {
            row.copy_from_slice(&b[p * n..(p + 1) * n])
        })
        .expect("AVX-512 was found above");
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
        for &(m, k, n) in &[(5, 7, 70), (300, 200, 128), (13, 1, 64)] {
            let (a, b) = (values(m * k, 5), values(k * n, 6));
            let (bias, residual) = (values(n, 7), values(m * n, 8));
            let Some(rhs) = PackedRhs::new(&b, k, n) else {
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
        // Two runs of 3 over rows 10 apart: the same as the dense 6-column matrix.
        let (m, n) = (9, 70);
        let data = values(200, 3);
        let b = values(6 * n, 4);
        let Some(rhs) = PackedRhs::new(&b, 6, n) else {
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
        let Some(rhs) = PackedRhs::new(&[1.0; 4], 2, 2) else {
            panic!("run past A (no AVX-512 here)");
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
}
