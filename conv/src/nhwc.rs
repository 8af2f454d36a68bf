//! Channels-last (NHWC) activations and the layout changes and padding around them.

use std::ops::Deref;

use rayon::prelude::*;

use crate::buffers::take;

/// A batch of channels-last activations `[n, h, w, c]`, owning its values (`Vec<f32>`, the
/// default) or borrowing them ([`NhwcView`]: another tensor's storage, read in place).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nhwc<D = Vec<f32>> {
    /// Row-major values.
    pub data: D,
    /// Images.
    pub n: usize,
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
    /// Channels.
    pub c: usize,
}

/// Channels-last activations borrowed from elsewhere.
pub type NhwcView<'a> = Nhwc<&'a [f32]>;

impl<D> Nhwc<D> {
    /// Other values of the same shape.
    pub fn with_data<E>(&self, data: E) -> Nhwc<E> {
        Nhwc {
            data,
            n: self.n,
            h: self.h,
            w: self.w,
            c: self.c,
        }
    }
}

impl<D: Deref<Target = [f32]>> Nhwc<D> {
    /// The same activations, borrowed.
    pub fn view(&self) -> NhwcView<'_> {
        Nhwc {
            data: &self.data,
            n: self.n,
            h: self.h,
            w: self.w,
            c: self.c,
        }
    }

    /// The channels-first `[n, c, h, w]` values.
    pub fn to_nchw(&self) -> Vec<f32> {
        let mut out = take(self.data.len());
        transpose_images(&self.data, &mut out, self.h * self.w, self.c);
        out
    }
}

impl Nhwc {
    /// From channels-first `[n, c, h, w]` values.
    pub fn from_nchw(values: &[f32], n: usize, c: usize, h: usize, w: usize) -> Self {
        assert_eq!(values.len(), n * c * h * w, "not n·c·h·w values");
        let mut data = take(values.len());
        transpose_images(values, &mut data, c, h * w);
        Self { data, n, h, w, c }
    }

    /// `[n, h, w, c]` zeros.
    pub fn zeros(n: usize, h: usize, w: usize, c: usize) -> Self {
        let mut data = take(n * h * w * c);
        data.fill(0.0);
        Self { data, n, h, w, c }
    }
}

/// `src` (`rows × cols`, row-major) transposed into a new `cols × rows` matrix.
pub(crate) fn transposed(src: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    assert_eq!(src.len(), rows * cols, "not rows × cols values");
    let mut out = vec![0.0; src.len()];
    transpose_images(src, &mut out, rows, cols);
    out
}

/// Transpose every image of `src` (`rows × cols` each, row-major) into `dst` (`cols × rows`),
/// one image per task, in 8×8 tiles held in registers so that both sides move whole rows of
/// the tile (a plain strided copy was a tenth of the ResNet forward).
fn transpose_images(src: &[f32], dst: &mut [f32], rows: usize, cols: usize) {
    const T: usize = 8;
    let per_image = rows * cols;
    if per_image == 0 {
        return;
    }
    dst.par_chunks_mut(per_image)
        .zip(src.par_chunks(per_image))
        .for_each(|(out, image)| {
            let (full_rows, full_cols) = (rows / T * T, cols / T * T);
            for r0 in (0..full_rows).step_by(T) {
                for c0 in (0..full_cols).step_by(T) {
                    let mut tile = [[0.0f32; T]; T];
                    for (i, line) in tile.iter_mut().enumerate() {
                        line.copy_from_slice(&image[(r0 + i) * cols + c0..][..T]);
                    }
                    for j in 0..T {
                        let column: [f32; T] = std::array::from_fn(|i| tile[i][j]);
                        out[(c0 + j) * rows + r0..][..T].copy_from_slice(&column);
                    }
                }
            }
            // The ragged right and bottom edges, one value at a time.
            for r in 0..rows {
                let from = if r < full_rows { full_cols } else { 0 };
                for c in from..cols {
                    out[c * rows + r] = image[r * cols + c];
                }
            }
        });
}

/// `x` with `p` zero cells around every image (`None` when `p` is 0).
pub(crate) fn pad(x: &NhwcView<'_>, p: usize) -> Option<Nhwc> {
    if p == 0 {
        return None;
    }
    let (hp, wp, c) = (x.h + 2 * p, x.w + 2 * p, x.c);
    let mut data = take(x.n * hp * wp * c);
    data.par_chunks_mut(wp * c)
        .enumerate()
        .for_each(|(row, dst)| {
            let (img, y) = (row / hp, row % hp);
            // Reused buffers hold stale values: the border is written, not assumed.
            if y < p || y >= x.h + p {
                dst.fill(0.0);
                return;
            }
            dst[..p * c].fill(0.0);
            dst[(x.w + p) * c..].fill(0.0);
            let src = &x.data[(img * x.h + y - p) * x.w * c..][..x.w * c];
            dst[p * c..(x.w + p) * c].copy_from_slice(src);
        });
    Some(Nhwc {
        data,
        n: x.n,
        h: hp,
        w: wp,
        c,
    })
}
