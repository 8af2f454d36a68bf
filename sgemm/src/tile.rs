//! The 6×64 AVX-512 register tile and its store: where a tile's sums start ([`Start`]) and
//! how they are finished ([`TileEnd`]), vectorized for full tiles, scalar for edges.

use crate::{MR, NR};

/// Where a tile's sums start from.
#[derive(Clone, Copy)]
pub(crate) enum Start {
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
    pub(crate) unsafe fn skip(self, offset: usize) -> Self {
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

/// What a tile's store does: where its sums start and whether they are clamped.
#[derive(Clone, Copy)]
pub(crate) struct TileEnd {
    pub(crate) start: Start,
    pub(crate) relu: bool,
}

impl TileEnd {
    /// This end for the tile at `at` in `C` (column `col`): the bias and residual pointers
    /// moved to it.
    ///
    /// # Safety
    /// `at` and `col` are inside the residual and the bias.
    pub(crate) unsafe fn at(self, at: usize, col: usize) -> Self {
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
    pub(crate) unsafe fn scalar(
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

/// `c[r, 0..64] = end(Σ_p a[r][p] · b[p, 0..64])` for the 6 rows.
///
/// # Safety
/// AVX-512F is available; every `a[r]` holds `kc` values, `b` holds `kc × NR`, `c` holds
/// `MR` rows of `NR` at stride `ldc`, and so do `end`'s bias (one row) and residual.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(crate) unsafe fn tile_6x64(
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
///
/// # Safety
///
/// None needed: it only panics; it is `unsafe` to match the x86-64 kernel's signature.
#[cfg(not(target_arch = "x86_64"))]
pub(crate) unsafe fn tile_6x64(
    _: usize,
    _: [*const f32; MR],
    _: *const f32,
    _: *mut f32,
    _: usize,
    _: TileEnd,
) {
    unreachable!("PackedRhs exists only with AVX-512")
}
