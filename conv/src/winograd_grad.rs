//! The weight gradient of a 3×3, stride-1, padding-1 convolution by Winograd's F(2×2, 3×3), the
//! transpose of [`crate::winograd`]'s forward.
//!
//! The forward is, per 2×2 output tile, `Y = Aᵀ·[Σ_ci U ⊙ V_ci]·A` with `U = G·g·Gᵀ` and
//! `V = Bᵀ·d·B`. So with `dM = A·dY·Aᵀ` (per tile and output channel), `dU[ξ] = Σ_tiles dM[ξ]ᵀ ·
//! V[ξ]`, sixteen products of `c_out × tiles` by `tiles × c_in`, and `dg = Gᵀ·dU·G`. That is 16
//! multiply-adds per tile and channel pair where the direct gradient has 36 (9 taps × 4
//! pixels): 2.25× fewer, as in the forward. Tiles go in blocks; each thread sums its share of
//! blocks into its own sixteen accumulators, reduced at the end.

use rayon::prelude::*;
use zm_sgemm::{self as sgemm, Epilogue, Lhs, PackedRhs, Run};

use crate::buffers::{recycle, take};
use crate::nhwc::{NhwcView, transpose_block};
use crate::winograd::{XI, input_transform};

/// Bytes of one block's transformed input tiles.
const BLOCK_BYTES: usize = 4 << 20;

/// `dW` `[c_out, c_in, 3, 3]` of a 3×3, stride-1, padding-1 convolution from its input `x`
/// `[n, h, w, c_in]` and output gradient `dy` `[n, h, w, c_out]`, or `None` under
/// [`sgemm::Isa::Scalar`].
pub fn weight_grad_3x3(x: &NhwcView<'_>, dy: &NhwcView<'_>) -> Option<Vec<f32>> {
    if !sgemm::packed_available() {
        return None;
    }
    assert_eq!(
        (x.n, x.h, x.w),
        (dy.n, dy.h, dy.w),
        "input and gradient sizes"
    );
    let (c_in, c_out) = (x.c, dy.c);
    let (th, tw) = (x.h.div_ceil(2), x.w.div_ceil(2));
    let tiles = x.n * th * tw;
    let per_block = (BLOCK_BYTES / (XI * c_in.max(c_out) * 4)).clamp(64, 2048);
    let blocks: Vec<std::ops::Range<usize>> = (0..tiles)
        .step_by(per_block)
        .map(|first| first..(first + per_block).min(tiles))
        .collect();
    let share = blocks
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(1);
    let grad_u = blocks
        .par_chunks(share)
        .map(|share| {
            let mut acc = vec![0.0f32; XI * c_out * c_in];
            let mut packed = take(0);
            for range in share {
                let v = input_transform(x, range.clone(), (th, tw));
                let dm = output_grad_transform(dy, range.clone(), (th, tw));
                packed = accumulate(&mut acc, &v, &dm, range.len(), (c_in, c_out), packed);
                recycle(v);
                recycle(dm);
            }
            recycle(packed);
            acc
        })
        .reduce_with(|mut a, b| {
            a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
            a
        })
        .unwrap_or_else(|| vec![0.0f32; XI * c_out * c_in]);
    Some(kernel_grad(&grad_u, c_in, c_out))
}

/// `dM[ξ][co][t] = (A·dY·Aᵀ)` for every tile `t` in `tiles` (channel-major, so that each
/// output channel is one contiguous left-hand row of the products), where `dY` is the tile's
/// 2×2 output gradient (zero past the image) and A = [[1, 0], [1, 1], [1, -1], [0, -1]].
fn output_grad_transform(
    dy: &NhwcView<'_>,
    tiles: std::ops::Range<usize>,
    (th, tw): (usize, usize),
) -> Vec<f32> {
    let (c, count) = (dy.c, tiles.len());
    let zeros = vec![0.0f32; c];
    let mut dm = take(XI * c * count);
    // Tiles go in groups of 16 through a small `[ξ][16][c]` buffer (in cache), transposed from
    // there into the channel rows, 16 tiles (a cache line) at a time.
    let mut group = vec![0.0f32; XI * c * GROUP];
    let mut t_rows = vec![0.0f32; 8 * c];
    let first = tiles.start;
    for start in tiles.clone().step_by(GROUP) {
        let len = GROUP.min(tiles.end - start);
        for (slot, tile) in (start..start + len).enumerate() {
            let (img, ty, tx) = (tile / (th * tw), tile / tw % th, tile % tw);
            let pixel = |py: usize, px: usize| -> &[f32] {
                let (y, xx) = (2 * ty + py, 2 * tx + px);
                if y >= dy.h || xx >= dy.w {
                    &zeros
                } else {
                    &dy.data[((img * dy.h + y) * dy.w + xx) * c..][..c]
                }
            };
            // T = A·dY (4×2): rows dY₀, dY₀ + dY₁, dY₀ − dY₁, −dY₁; column b at t_rows[(2i + b)·c].
            for b in 0..2 {
                let (top, bottom) = (pixel(0, b), pixel(1, b));
                for (i, combine) in A_ROWS.iter().enumerate() {
                    let dst = &mut t_rows[(2 * i + b) * c..][..c];
                    for ((d, &p), &q) in dst.iter_mut().zip(top).zip(bottom) {
                        *d = combine[0] * p + combine[1] * q;
                    }
                }
            }
            // dM = T·Aᵀ: row i of T gives dM[i][j] = A[j]·T[i].
            for i in 0..4 {
                let (left, right) = (&t_rows[2 * i * c..][..c], &t_rows[(2 * i + 1) * c..][..c]);
                for (j, combine) in A_ROWS.iter().enumerate() {
                    let dst = &mut group[((i * 4 + j) * GROUP + slot) * c..][..c];
                    for ((d, &p), &q) in dst.iter_mut().zip(left).zip(right) {
                        *d = combine[0] * p + combine[1] * q;
                    }
                }
            }
        }
        // Each ξ's `len × c` block, transposed into the channel rows.
        for xi in 0..XI {
            let block = &group[xi * GROUP * c..][..len * c];
            let rows = &mut dm[xi * c * count + start - first..];
            transpose_block(block, (len, c), rows, count);
        }
    }
    dm
}

/// Tiles per group in [`output_grad_transform`]: a cache line of f32.
const GROUP: usize = 16;

/// The rows of A (4×2).
const A_ROWS: [[f32; 2]; 4] = [[1.0, 0.0], [1.0, 1.0], [1.0, -1.0], [0.0, -1.0]];

/// `acc[ξ] += dM[ξ] · V[ξ]` (`c_out × count` by `count × c_in`) for the sixteen ξ, packing each
/// `V[ξ]` into `packed`'s allocation; returns the allocation.
fn accumulate(
    acc: &mut [f32],
    v: &[f32],
    dm: &[f32],
    count: usize,
    (c_in, c_out): (usize, usize),
    mut packed: Vec<f32>,
) -> Vec<f32> {
    let offsets = Lhs::dense_offsets(c_out, count);
    let runs = [Run {
        offset: 0,
        rhs_row: 0,
    }];
    for xi in 0..XI {
        let v_xi = &v[xi * count * c_in..][..count * c_in];
        let rhs = PackedRhs::from_rows_in(packed, count, c_in, |t, row| {
            row.copy_from_slice(&v_xi[t * c_in..][..c_in]);
        })
        .expect("the packed kernels were checked");
        let lhs = Lhs {
            data: &dm[xi * c_out * count..][..c_out * count],
            row_offsets: &offsets,
            runs: &runs,
            run_len: count,
        };
        let sums = &mut acc[xi * c_out * c_in..][..c_out * c_in];
        sgemm::gemm_on_this_thread(&lhs, &rhs, sums, c_in, Epilogue::default());
        packed = rhs.into_buffer();
    }
    packed
}

/// `dg = Gᵀ·dU·G` per channel pair, from `dU[ξ][co][ci]` to `[co][ci][ky][kx]`.
fn kernel_grad(grad_u: &[f32], c_in: usize, c_out: usize) -> Vec<f32> {
    // G = [[1, 0, 0], [½, ½, ½], [½, -½, ½], [0, 0, 1]]; dg[ky][kx] = Σᵢⱼ G[i][ky]·dU[i][j]·G[j][kx].
    const G: [[f32; 3]; 4] = [
        [1.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.5, -0.5, 0.5],
        [0.0, 0.0, 1.0],
    ];
    let mut grad = vec![0.0f32; c_out * c_in * 9];
    grad.par_chunks_mut(c_in * 9)
        .enumerate()
        .for_each(|(co, out)| {
            // Per cell, over every input channel (contiguous in dU), then into `[ci][cell]`.
            let mut cells = vec![0.0f32; 9 * c_in];
            for i in 0..4 {
                for j in 0..4 {
                    let row = &grad_u[((i * 4 + j) * c_out + co) * c_in..][..c_in];
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let weight = G[i][ky] * G[j][kx];
                            if weight == 0.0 {
                                continue;
                            }
                            let dst = &mut cells[(ky * 3 + kx) * c_in..][..c_in];
                            dst.iter_mut().zip(row).for_each(|(d, &u)| *d += weight * u);
                        }
                    }
                }
            }
            for cell in 0..9 {
                for ci in 0..c_in {
                    out[ci * 9 + cell] = cells[cell * c_in + ci];
                }
            }
        });
    grad
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Geometry;
    use crate::nhwc::Nhwc;

    fn values(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + salt * 104_729) % 2003) as f32 / 1001.5 - 1.0) * 0.5)
            .collect()
    }

    #[test]
    fn matches_the_direct_weight_gradient() {
        sgemm::on_each_isa(matches_the_direct_weight_gradient_on);
    }

    fn matches_the_direct_weight_gradient_on(isa: sgemm::Isa) {
        // Odd sizes (ragged tiles), channel counts off the kernel widths, several blocks.
        for &(n, h, w, c_in, c_out) in &[(2, 7, 9, 5, 6), (1, 10, 6, 70, 3), (3, 16, 20, 64, 66)] {
            let x = Nhwc {
                data: values(n * h * w * c_in, 1),
                n,
                h,
                w,
                c: c_in,
            };
            let dy = Nhwc {
                data: values(n * h * w * c_out, 2),
                n,
                h,
                w,
                c: c_out,
            };
            let Some(got) = weight_grad_3x3(&x.view(), &dy.view()) else {
                // The reference path: the callers keep burn's weight gradient.
                assert_eq!(isa, sgemm::Isa::Scalar, "nothing computed under {isa}");
                return;
            };
            zm_test_support::ran_isa("winograd weight gradient", isa.name());
            let geometry = Geometry {
                k: 3,
                stride: 1,
                pad: 1,
            };
            let dy_nchw = dy.to_nchw();
            let want =
                crate::backward::weight_grad(&x, &dy_nchw, c_out, geometry).expect("packed above");
            let worst = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "{n}x{h}x{w}, {c_in}→{c_out}: {worst}");
        }
    }
}
