//! What a product reads and how it finishes: the left-hand rows read in place ([`Lhs`], as
//! [`Run`]s) and the epilogue applied as `C` is stored ([`Epilogue`]).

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
