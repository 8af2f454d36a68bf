//! A 6×64 tile's store: where its sums start ([`Start`]) and how they are finished
//! ([`TileEnd`]), and the register tile of each ISA ([`tile_for`]): `tile_x86` (AVX-512,
//! AVX2), `tile_neon`, and the portable one here, the reference the others are tested against.

use crate::{Isa, MR, NR};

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

/// One SIMD register of `f32` lanes, so that every ISA's tile finishes its sums with the one
/// [`store_lanes`]. Implemented by `tile_x86` and `tile_neon` with their ISA's intrinsics.
pub(crate) trait Lanes: Copy {
    /// `p[0..lanes]`.
    ///
    /// # Safety
    /// The ISA is available and `p` holds a register's worth of values.
    unsafe fn load(p: *const f32) -> Self;
    /// `self + other`, lane by lane.
    ///
    /// # Safety
    /// The ISA is available.
    unsafe fn add(self, other: Self) -> Self;
    /// `max(self, 0)`, lane by lane.
    ///
    /// # Safety
    /// The ISA is available.
    unsafe fn relu(self) -> Self;
    /// `p[0..lanes] = self`.
    ///
    /// # Safety
    /// The ISA is available and `p` has room for a register's worth of values.
    unsafe fn store(self, p: *mut f32);
}

/// Implements [`Lanes`] for `$register` from its ISA's unaligned load, add, max, zero and
/// unaligned store.
macro_rules! lanes {
    ($register:ty, $load:ident, $add:ident, $max:ident, $zero:expr, $store:ident) => {
        impl crate::tile::Lanes for $register {
            #[inline(always)]
            unsafe fn load(p: *const f32) -> Self {
                // SAFETY: the caller's contract.
                unsafe { $load(p) }
            }
            #[inline(always)]
            unsafe fn add(self, other: Self) -> Self {
                // SAFETY: the caller's contract.
                unsafe { $add(self, other) }
            }
            #[inline(always)]
            unsafe fn relu(self) -> Self {
                // SAFETY: the caller's contract.
                unsafe { $max(self, $zero) }
            }
            #[inline(always)]
            unsafe fn store(self, p: *mut f32) {
                // SAFETY: the caller's contract.
                unsafe { $store(p, self) }
            }
        }
    };
}
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
pub(crate) use lanes;

/// `c[offset..] = end(sum)` for one register of a tile's sums, `col` columns into the tile's
/// bias: the start (`C` itself, or the bias plus the residual), then the clamp.
///
/// # Safety
/// The register's ISA is available; `offset` and `col` are inside `c`, the residual and the
/// bias as for [`Tile`].
#[inline(always)]
pub(crate) unsafe fn store_lanes<V: Lanes>(
    end: TileEnd,
    sum: V,
    c: *mut f32,
    offset: usize,
    col: usize,
) {
    // SAFETY: the caller's contract.
    unsafe {
        let from = match end.start {
            Start::Accumulate => V::load(c.add(offset)),
            Start::Bias { bias, residual } => {
                let bias = V::load(bias.add(col));
                match residual {
                    Some(res) => bias.add(V::load(res.add(offset))),
                    None => bias,
                }
            }
        };
        let value = from.add(sum);
        let value = if end.relu { value.relu() } else { value };
        value.store(c.add(offset));
    }
}

/// One ISA's register tile: `c[r, 0..16·blocks] = end(Σ_p a[r][p] · b[p, 0..16·blocks])` for
/// the 6 rows, `blocks` in `1..=4` ([`SUB`]-column blocks of the panel; a narrow product, such
/// as a batch-1 temporal convolution's 16 columns, computes only the blocks it stores).
///
/// # Safety
/// The tile's ISA is available; every `a[r]` holds `kc` values, `b` holds `kc × NR`, `c` holds
/// `MR` rows of `NR` at stride `ldc`, and so do `end`'s bias (one row) and residual.
pub(crate) type Tile =
    unsafe fn(usize, [*const f32; MR], *const f32, *mut f32, usize, TileEnd, usize);

/// The tile `isa` runs (the portable one for [`Isa::Scalar`] and for an ISA of another
/// architecture, which [`Isa::supported`] never reports).
pub(crate) fn tile_for(isa: Isa) -> Tile {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => crate::tile_x86::tile_6x64_avx512,
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => crate::tile_x86::tile_6x64_avx2,
        #[cfg(target_arch = "aarch64")]
        Isa::Neon => crate::tile_neon::tile_6x64_neon,
        _ => tile_6x64_portable,
    }
}

/// Columns per sub-tile of the narrower ISAs: a panel is four of them.
pub(crate) const SUB: usize = 16;

/// The portable tile, in plain multiply-adds, one 6×16 sub-tile at a time.
///
/// # Safety
/// As [`Tile`].
pub(crate) unsafe fn tile_6x64_portable(
    kc: usize,
    a: [*const f32; MR],
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    end: TileEnd,
    blocks: usize,
) {
    for quarter in 0..blocks.min(NR / SUB) {
        let mut acc = [[0.0f32; SUB]; MR];
        for p in 0..kc {
            // SAFETY: the caller's contract.
            let row = unsafe { std::slice::from_raw_parts(b.add(p * NR + quarter * SUB), SUB) };
            for (r, sums) in acc.iter_mut().enumerate() {
                // SAFETY: the caller's contract.
                let av = unsafe { *a[r].add(p) };
                for (s, &bv) in sums.iter_mut().zip(row) {
                    *s += av * bv;
                }
            }
        }
        let mut sums = [0.0f32; MR * NR];
        for (r, lanes) in acc.iter().enumerate() {
            sums[r * NR..][..SUB].copy_from_slice(lanes);
        }
        let col = quarter * SUB;
        // SAFETY: the caller's contract; the sub-tile is the `SUB` columns from `col`.
        unsafe {
            end.at(col, col)
                .shifted_store(&sums, MR, SUB, c.add(col), ldc)
        };
    }
}

impl TileEnd {
    /// [`TileEnd::scalar`] for a tile whose bias and residual pointers already point at it.
    ///
    /// # Safety
    /// As [`TileEnd::scalar`] with `at` = `col` = 0.
    unsafe fn shifted_store(self, sums: &[f32], rows: usize, cols: usize, c: *mut f32, ldc: usize) {
        // SAFETY: the caller's contract.
        unsafe { self.scalar(sums, rows, cols, c, ldc, 0, 0) }
    }
}
