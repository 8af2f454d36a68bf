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
pub(crate) fn transpose_images(src: &[f32], dst: &mut [f32], rows: usize, cols: usize) {
    let per_image = rows * cols;
    if per_image == 0 {
        return;
    }
    assert_eq!(src.len(), dst.len(), "transpose sizes");
    dst.par_chunks_mut(per_image)
        .zip(src.par_chunks(per_image))
        .for_each(|(out, image)| transpose_image(image, out, rows, cols));
}

/// Side of the register tiles.
const T: usize = 8;

fn transpose_image(image: &[f32], out: &mut [f32], rows: usize, cols: usize) {
    transpose_block(image, (rows, cols), out, rows);
}

/// `dst[c·dst_stride + r] = src[r·cols + c]` for `r < rows`, `c < cols`: a `rows × cols` block
/// transposed into rows `dst_stride` apart, in 8×8 tiles held in registers (AVX shuffles where
/// the CPU has them) and the ragged edges one value at a time.
pub(crate) fn transpose_block(
    src: &[f32],
    (rows, cols): (usize, usize),
    dst: &mut [f32],
    dst_stride: usize,
) {
    if rows == 0 || cols == 0 {
        return;
    }
    assert!(src.len() >= rows * cols, "source block size");
    assert!(
        dst_stride >= rows && dst.len() >= (cols - 1) * dst_stride + rows,
        "destination block size"
    );
    let (full_rows, full_cols) = (rows / T * T, cols / T * T);
    #[cfg(target_arch = "x86_64")]
    let tiled = std::arch::is_x86_feature_detected!("avx") && {
        // SAFETY: AVX is present, and every tile lies inside the `rows × cols` source and
        // its transposed place inside `dst` (asserted above).
        unsafe { full_tiles_avx(src, (rows, cols), dst, dst_stride) };
        true
    };
    #[cfg(not(target_arch = "x86_64"))]
    let tiled = false;
    if !tiled {
        for r0 in (0..full_rows).step_by(T) {
            for c0 in (0..full_cols).step_by(T) {
                let mut tile = [[0.0f32; T]; T];
                for (i, line) in tile.iter_mut().enumerate() {
                    line.copy_from_slice(&src[(r0 + i) * cols + c0..][..T]);
                }
                for j in 0..T {
                    let column: [f32; T] = std::array::from_fn(|i| tile[i][j]);
                    dst[(c0 + j) * dst_stride + r0..][..T].copy_from_slice(&column);
                }
            }
        }
    }
    // The ragged right and bottom edges, one value at a time.
    for r in 0..rows {
        let from = if r < full_rows { full_cols } else { 0 };
        for c in from..cols {
            dst[c * dst_stride + r] = src[r * cols + c];
        }
    }
}

/// The whole 8×8 tiles of [`transpose_block`], by [`tile_8x8`].
///
/// # Safety
/// The CPU has AVX; `src` holds `rows × cols` values and `dst` the transposed block with rows
/// `dst_stride` apart.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn full_tiles_avx(
    src: &[f32],
    (rows, cols): (usize, usize),
    dst: &mut [f32],
    dst_stride: usize,
) {
    let (from, to) = (src.as_ptr(), dst.as_mut_ptr());
    let (full_rows, full_cols) = (rows / T * T, cols / T * T);
    // The shorter side goes in the inner loop, so that the lines it touches on both sides
    // (the short side's length of them) stay in L1 and are filled whole before they leave.
    let rows_inner = rows < cols;
    let (outer, inner) = if rows_inner {
        (full_cols, full_rows)
    } else {
        (full_rows, full_cols)
    };
    for o in (0..outer).step_by(T) {
        for i in (0..inner).step_by(T) {
            let (r0, c0) = if rows_inner { (i, o) } else { (o, i) };
            // SAFETY: rows r0..r0+8 < rows and columns c0..c0+8 < cols of the source, and
            // their transposed places in the destination (the caller's contract).
            unsafe {
                tile_8x8(
                    from.add(r0 * cols + c0),
                    cols,
                    to.add(c0 * dst_stride + r0),
                    dst_stride,
                )
            };
        }
    }
}

/// `dst[j·dst_stride + i] = src[i·src_stride + j]` for `i, j < 8`, by AVX shuffles: eight row
/// loads, three rounds of eight shuffles, eight row stores.
///
/// # Safety
/// The CPU has AVX; the eight rows of eight values at `src` (`src_stride` apart) are readable
/// and those at `dst` (`dst_stride` apart) writable, and the two do not overlap.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
pub(crate) unsafe fn tile_8x8(
    src: *const f32,
    src_stride: usize,
    dst: *mut f32,
    dst_stride: usize,
) {
    use std::arch::x86_64::*;
    // SAFETY: every load and store is one of the eight rows the caller vouches for.
    unsafe {
        let row = |i: usize| _mm256_loadu_ps(src.add(i * src_stride));
        let (a0, a1, a2, a3) = (row(0), row(1), row(2), row(3));
        let (a4, a5, a6, a7) = (row(4), row(5), row(6), row(7));
        let (b0, b1) = (_mm256_unpacklo_ps(a0, a1), _mm256_unpackhi_ps(a0, a1));
        let (b2, b3) = (_mm256_unpacklo_ps(a2, a3), _mm256_unpackhi_ps(a2, a3));
        let (b4, b5) = (_mm256_unpacklo_ps(a4, a5), _mm256_unpackhi_ps(a4, a5));
        let (b6, b7) = (_mm256_unpacklo_ps(a6, a7), _mm256_unpackhi_ps(a6, a7));
        let c0 = _mm256_shuffle_ps::<0x44>(b0, b2);
        let c1 = _mm256_shuffle_ps::<0xEE>(b0, b2);
        let c2 = _mm256_shuffle_ps::<0x44>(b1, b3);
        let c3 = _mm256_shuffle_ps::<0xEE>(b1, b3);
        let c4 = _mm256_shuffle_ps::<0x44>(b4, b6);
        let c5 = _mm256_shuffle_ps::<0xEE>(b4, b6);
        let c6 = _mm256_shuffle_ps::<0x44>(b5, b7);
        let c7 = _mm256_shuffle_ps::<0xEE>(b5, b7);
        let store = |j: usize, v: __m256| _mm256_storeu_ps(dst.add(j * dst_stride), v);
        store(0, _mm256_permute2f128_ps::<0x20>(c0, c4));
        store(1, _mm256_permute2f128_ps::<0x20>(c1, c5));
        store(2, _mm256_permute2f128_ps::<0x20>(c2, c6));
        store(3, _mm256_permute2f128_ps::<0x20>(c3, c7));
        store(4, _mm256_permute2f128_ps::<0x31>(c0, c4));
        store(5, _mm256_permute2f128_ps::<0x31>(c1, c5));
        store(6, _mm256_permute2f128_ps::<0x31>(c2, c6));
        store(7, _mm256_permute2f128_ps::<0x31>(c3, c7));
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposes_ragged_images_exactly() {
        for &(n, rows, cols) in &[(1, 1, 1), (2, 8, 8), (3, 17, 9), (2, 5, 70), (1, 64, 24)] {
            let src: Vec<f32> = (0..n * rows * cols).map(|i| i as f32).collect();
            let mut dst = vec![f32::NAN; src.len()];
            transpose_images(&src, &mut dst, rows, cols);
            for img in 0..n {
                for r in 0..rows {
                    for c in 0..cols {
                        let (at, from) = (
                            img * rows * cols + c * rows + r,
                            img * rows * cols + r * cols + c,
                        );
                        assert_eq!(dst[at], src[from], "{n}×{rows}×{cols} at {img},{r},{c}");
                    }
                }
            }
        }
    }
}
