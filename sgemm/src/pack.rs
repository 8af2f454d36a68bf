//! The right-hand side packed once into aligned [`NR`]-column panels ([`PackedRhs`]), made
//! whenever the active ISA has a packed kernel.

use crate::{LANES_PER_LINE, NR, packed_available};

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
    /// Pack `b`, or `None` when the active ISA is [`crate::Isa::Scalar`] (use the
    /// reference path instead).
    pub fn new(b: &[f32], k: usize, n: usize) -> Option<Self> {
        assert_eq!(b.len(), k * n, "rhs is not k × n");
        Self::from_rows(k, n, |p, row| row.copy_from_slice(&b[p * n..(p + 1) * n]))
    }

    /// Pack the `k × n` matrix whose element `(p, j)` is `value(p, j)` (a transposed or
    /// strided view, say), or `None` under [`crate::Isa::Scalar`].
    pub fn from_fn(k: usize, n: usize, value: impl Fn(usize, usize) -> f32) -> Option<Self> {
        if !packed_available() {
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
    /// `None` under [`crate::Isa::Scalar`]. For rows gathered from several places (convolution patches):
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
        if !packed_available() {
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

    pub(crate) fn panels(&self) -> &[f32] {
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
