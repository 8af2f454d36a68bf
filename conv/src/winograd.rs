//! 3×3, stride-1, padding-1 convolutions by Winograd's F(2×2, 3×3) (Lavin & Gray, 2016): every
//! 2×2 block of outputs is 16 products of transformed 4×4 input tiles with transformed
//! filters, instead of 36, so the multiply-adds of these convolutions (84 % of ResNet-18's)
//! drop 2.25×.
//!
//! The tiles go in blocks sized to stay in L2: one block's input transform `V[16][tiles][c_in]`,
//! its 16 products `M[ξ] = V[ξ]·U[ξ]` on [`zm_sgemm`] (the filters `U = G·g·Gᵀ` packed at
//! load time), and its output transform `Aᵀ·M·A` with the bias, residual and ReLU, written once
//! into the channels-last output. The transforms' coefficients are 0, ±1 and ½, exact in
//! binary; the results match the direct convolution to float rounding (the tests below, and zm-infer's `tests/fast_act.rs`).

use rayon::prelude::*;

use zm_sgemm::{self as sgemm, Epilogue, Lhs, Out, PackedRhs, Run};

use crate::buffers::{recycle, take};
use crate::nhwc::{Nhwc, NhwcView};

/// Transformed tile positions.
pub(crate) const XI: usize = 16;
/// Bytes a block's transformed tiles should take (within L2 beside the filters' panels).
const BLOCK_BYTES: usize = 1 << 20;

/// A folded 3×3 convolution in the Winograd domain.
#[derive(Debug, Clone)]
pub struct WinogradConv {
    /// `U[ξ]`, `c_in × c_out` each.
    filters: Vec<PackedRhs>,
    bias: Vec<f32>,
    c_in: usize,
    c_out: usize,
}

impl WinogradConv {
    /// From a folded `[9·c_in, c_out]` weight (row `(ky·3 + kx)·c_in + ci`) and its bias, or
    /// `None` under [`sgemm::Isa::Scalar`].
    pub fn new(weight: &[f32], bias: &[f32], c_in: usize, c_out: usize) -> Option<Self> {
        assert_eq!(weight.len(), 9 * c_in * c_out, "not a 3×3 weight");
        // U = G·g·Gᵀ with G = [[1, 0, 0], [½, ½, ½], [½, -½, ½], [0, 0, 1]].
        const G: [[f32; 3]; 4] = [
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.0, 1.0],
        ];
        // Per input channel (in parallel), the 16 transformed rows over every output channel:
        // the 9 kernel cells of one `ci` are contiguous rows of `c_out`, so the loop over `co`
        // streams.
        let per_channel: Vec<Vec<f32>> = (0..c_in)
            .into_par_iter()
            .map(|ci| {
                let cell =
                    |ky: usize, kx: usize| &weight[((ky * 3 + kx) * c_in + ci) * c_out..][..c_out];
                let g = [0, 1, 2].map(|ky| [0, 1, 2].map(|kx| cell(ky, kx)));
                let mut u = vec![0.0f32; XI * c_out];
                for co in 0..c_out {
                    // t = G·g (4×3), then u = t·Gᵀ (4×4).
                    let t = G.map(|gi| {
                        [0, 1, 2].map(|kx| (0..3).map(|ky| gi[ky] * g[ky][kx][co]).sum::<f32>())
                    });
                    for (i, ti) in t.iter().enumerate() {
                        for (j, gj) in G.iter().enumerate() {
                            u[(i * 4 + j) * c_out + co] =
                                ti[0] * gj[0] + ti[1] * gj[1] + ti[2] * gj[2];
                        }
                    }
                }
                u
            })
            .collect();
        let mut transformed = vec![0.0f32; XI * c_in * c_out];
        for (ci, u) in per_channel.iter().enumerate() {
            for (xi, row) in u.chunks_exact(c_out).enumerate() {
                transformed[(xi * c_in + ci) * c_out..][..c_out].copy_from_slice(row);
            }
        }
        let filters = transformed
            .chunks_exact(c_in * c_out)
            .map(|u| PackedRhs::new(u, c_in, c_out))
            .collect::<Option<Vec<_>>>()?;
        Some(Self {
            filters,
            bias: bias.to_vec(),
            c_in,
            c_out,
        })
    }

    /// `relu?(conv(x) + bias + residual?)`, the output the same size as `x`.
    pub fn forward(&self, x: &NhwcView<'_>, residual: Option<&[f32]>, relu: bool) -> Nhwc {
        assert_eq!(x.c, self.c_in, "input channels");
        let (th, tw) = (x.h.div_ceil(2), x.w.div_ceil(2));
        let tiles = x.n * th * tw;
        let widest = self.c_in.max(self.c_out);
        let fit = (BLOCK_BYTES / (XI * widest * 4)).max(6);
        // Whole rounds of blocks, so that no thread idles through the last one.
        let threads = rayon::current_num_threads().max(1);
        let blocks = (tiles.div_ceil(fit).div_ceil(threads) * threads).max(1);
        let per_block = tiles.div_ceil(blocks).max(1);
        let mut out = take(x.n * x.h * x.w * self.c_out);
        let target = Out::new(&mut out);
        (0..tiles.div_ceil(per_block))
            .into_par_iter()
            .for_each(|block| {
                let first = block * per_block;
                let range = first..(first + per_block).min(tiles);
                let transformed = input_transform(x, range.clone(), (th, tw));
                let products = self.products(&transformed, range.len());
                // SAFETY: every output pixel belongs to exactly one tile and every tile to one
                // block, so the blocks write disjoint pixels of `out`, which outlives them.
                unsafe {
                    self.output_transform(&products, range, (th, tw), x, residual, relu, target)
                };
                recycle(transformed);
                recycle(products);
            });
        Nhwc {
            data: out,
            n: x.n,
            h: x.h,
            w: x.w,
            c: self.c_out,
        }
    }

    /// `M[ξ] = V[ξ]·U[ξ]`, `[16][count][c_out]`.
    fn products(&self, v: &[f32], count: usize) -> Vec<f32> {
        // Written whole by the products (a zero bias: the old contents are never read).
        let mut m = take(XI * count * self.c_out);
        let zero_bias = vec![0.0f32; self.c_out];
        let offsets = Lhs::dense_offsets(count, self.c_in);
        let runs = [Run {
            offset: 0,
            rhs_row: 0,
        }];
        for (xi, filter) in self.filters.iter().enumerate() {
            let lhs = Lhs {
                data: &v[xi * count * self.c_in..(xi + 1) * count * self.c_in],
                row_offsets: &offsets,
                runs: &runs,
                run_len: self.c_in,
            };
            let dst = &mut m[xi * count * self.c_out..(xi + 1) * count * self.c_out];
            let start_at_zero = Epilogue {
                bias: Some(&zero_bias),
                ..Epilogue::default()
            };
            sgemm::gemm_on_this_thread(&lhs, filter, dst, self.c_out, start_at_zero);
        }
        m
    }

    /// `y = Aᵀ·M·A` (Aᵀ = [[1, 1, 1, 0], [0, 1, -1, -1]]) for every tile, plus bias and
    /// residual, clamped, into the output pixels that exist.
    ///
    /// # Safety
    /// `out` is the start of the `[n, h, w, c_out]` output and no other thread writes these
    /// tiles' pixels.
    #[allow(clippy::too_many_arguments)]
    unsafe fn output_transform(
        &self,
        m: &[f32],
        tiles: std::ops::Range<usize>,
        (th, tw): (usize, usize),
        x: &NhwcView<'_>,
        residual: Option<&[f32]>,
        relu: bool,
        out: Out,
    ) {
        let (c, count) = (self.c_out, tiles.len());
        let mut half = vec![0.0f32; 8 * c];
        let mut sums = vec![0.0f32; c];
        for (t, tile) in tiles.enumerate() {
            let (img, ty, tx) = (tile / (th * tw), tile / tw % th, tile % tw);
            let at = |i: usize, j: usize| &m[((i * 4 + j) * count + t) * c..][..c];
            // Aᵀ·M: two rows, per column j, at half[(4·row + j)·c ..].
            for j in 0..4 {
                let (top, bottom) = half.split_at_mut(4 * c);
                at_row(
                    &mut top[j * c..(j + 1) * c],
                    &mut bottom[j * c..(j + 1) * c],
                    [at(0, j), at(1, j), at(2, j), at(3, j)],
                );
            }
            for dy in 0..2 {
                let y = 2 * ty + dy;
                if y >= x.h {
                    continue;
                }
                let r = &half[dy * 4 * c..(dy + 1) * 4 * c];
                let row = [&r[..c], &r[c..2 * c], &r[2 * c..3 * c], &r[3 * c..]];
                for dx in 0..2 {
                    let xx = 2 * tx + dx;
                    if xx >= x.w {
                        continue;
                    }
                    let mut none: [f32; 0] = [];
                    if dx == 0 {
                        at_row(&mut sums, &mut none, row);
                    } else {
                        at_row(&mut none, &mut sums, row);
                    }
                    let pixel = ((img * x.h + y) * x.w + xx) * c;
                    // SAFETY: `pixel..pixel + c` is inside the output, and only this tile
                    // writes it (the caller's contract).
                    let dst = unsafe { std::slice::from_raw_parts_mut(out.get().add(pixel), c) };
                    let skip = residual.map(|r| &r[pixel..pixel + c]);
                    finish(dst, &sums, &self.bias, skip, relu);
                }
            }
        }
    }
}

/// `V[ξ][t][c] = (Bᵀ·d·B)` of every tile `t` in `tiles`, where `d` is the tile's 4×4 input
/// window (zero outside the image) and Bᵀ = [[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0],
/// [0, 1, 0, -1]].
pub(crate) fn input_transform(
    x: &NhwcView<'_>,
    tiles: std::ops::Range<usize>,
    (th, tw): (usize, usize),
) -> Vec<f32> {
    let (c, count) = (x.c, tiles.len());
    // Every value is written below.
    let mut v = take(XI * count * c);
    let zeros = vec![0.0f32; c];
    let mut rows = vec![0.0f32; 16 * c];
    for (t, tile) in tiles.enumerate() {
        let (img, ty, tx) = (tile / (th * tw), tile / tw % th, tile % tw);
        let cell = |dy: usize, dx: usize| -> &[f32] {
            let (y, xx) = ((2 * ty + dy) as isize - 1, (2 * tx + dx) as isize - 1);
            if y < 0 || xx < 0 || y >= x.h as isize || xx >= x.w as isize {
                &zeros
            } else {
                let at = ((img * x.h + y as usize) * x.w + xx as usize) * c;
                &x.data[at..at + c]
            }
        };
        // Bᵀ·d: row i of the result, column dx, at rows[(4·i + dx)·c ..].
        for dx in 0..4 {
            let d = [cell(0, dx), cell(1, dx), cell(2, dx), cell(3, dx)];
            let row = |i: usize| (4 * i + dx) * c..(4 * i + dx + 1) * c;
            bt_row(&mut rows, row, d);
        }
        // (Bᵀ·d)·B: the same combination across the columns.
        for i in 0..4 {
            let r = &rows[i * 4 * c..(i + 1) * 4 * c];
            let d = [&r[..c], &r[c..2 * c], &r[2 * c..3 * c], &r[3 * c..]];
            let slot = |j: usize| {
                let at = ((i * 4 + j) * count + t) * c;
                at..at + c
            };
            bt_row(&mut v, slot, d);
        }
    }
    v
}

/// One row of `Bᵀ·d` (or of `(Bᵀ·d)·B`) for every channel: output `i` of the four inputs
/// `d` (Bᵀ = [[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]]) goes to `slot(i)`.
fn bt_row(dst: &mut [f32], slot: impl Fn(usize) -> std::ops::Range<usize>, d: [&[f32]; 4]) {
    let pairs: [(usize, usize, f32); 4] = [(0, 2, -1.0), (1, 2, 1.0), (2, 1, -1.0), (1, 3, -1.0)];
    for (i, (a, b, sign)) in pairs.into_iter().enumerate() {
        let out = &mut dst[slot(i)];
        for ((o, x), y) in out.iter_mut().zip(d[a]).zip(d[b]) {
            *o = x + sign * y;
        }
    }
}

/// The two rows of `Aᵀ·m` (Aᵀ = [[1, 1, 1, 0], [0, 1, -1, -1]]) for every channel; an empty
/// output is skipped.
fn at_row(first: &mut [f32], second: &mut [f32], m: [&[f32]; 4]) {
    for (((o, a), b), c) in first.iter_mut().zip(m[0]).zip(m[1]).zip(m[2]) {
        *o = a + b + c;
    }
    for (((o, b), c), d) in second.iter_mut().zip(m[1]).zip(m[2]).zip(m[3]) {
        *o = b - c - d;
    }
}

/// `dst = relu?(sums + bias + skip?)`.
fn finish(dst: &mut [f32], sums: &[f32], bias: &[f32], skip: Option<&[f32]>, relu: bool) {
    match skip {
        Some(skip) => {
            for (((o, s), b), r) in dst.iter_mut().zip(sums).zip(bias).zip(skip) {
                let v = s + b + r;
                *o = if relu { v.max(0.0) } else { v };
            }
        }
        None => {
            for ((o, s), b) in dst.iter_mut().zip(sums).zip(bias) {
                let v = s + b;
                *o = if relu { v.max(0.0) } else { v };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 7919 + salt * 104_729) % 1013) as f32 / 1013.0 - 0.5)
            .collect()
    }

    /// The direct 3×3 pad-1 convolution, channels-last, weight row `(ky·3 + kx)·c_in + ci`.
    fn direct(x: &Nhwc, weight: &[f32], bias: &[f32], c_out: usize) -> Vec<f32> {
        let mut out = vec![0.0; x.n * x.h * x.w * c_out];
        for img in 0..x.n {
            for y in 0..x.h {
                for xx in 0..x.w {
                    for co in 0..c_out {
                        let mut s = bias[co];
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let (iy, ix) =
                                    (y as isize + ky as isize - 1, xx as isize + kx as isize - 1);
                                if iy < 0 || ix < 0 || iy >= x.h as isize || ix >= x.w as isize {
                                    continue;
                                }
                                for ci in 0..x.c {
                                    let v = x.data[((img * x.h + iy as usize) * x.w + ix as usize)
                                        * x.c
                                        + ci];
                                    s += v * weight[((ky * 3 + kx) * x.c + ci) * c_out + co];
                                }
                            }
                        }
                        out[((img * x.h + y) * x.w + xx) * c_out + co] = s;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn matches_the_direct_convolution_at_odd_sizes_with_residual_and_relu() {
        sgemm::on_each_isa(matches_the_direct_convolution_on);
    }

    fn matches_the_direct_convolution_on(isa: sgemm::Isa) {
        let (n, h, w, c_in, c_out) = (2, 5, 7, 16, 70);
        let x = Nhwc {
            data: values(n * h * w * c_in, 1),
            n,
            h,
            w,
            c: c_in,
        };
        let (weight, bias) = (values(9 * c_in * c_out, 2), values(c_out, 3));
        let Some(conv) = WinogradConv::new(&weight, &bias, c_in, c_out) else {
            // The reference path: the callers keep the direct convolution.
            assert_eq!(isa, sgemm::Isa::Scalar, "nothing packed under {isa}");
            return;
        };
        zm_test_support::ran_isa("winograd forward", isa.name());
        let residual = Nhwc {
            data: values(n * h * w * c_out, 4),
            n,
            h,
            w,
            c: c_out,
        };
        let want: Vec<f32> = direct(&x, &weight, &bias, c_out)
            .iter()
            .zip(&residual.data)
            .map(|(v, r)| (v + r).max(0.0))
            .collect();
        let got = conv.forward(&x.view(), Some(&residual.data), true);
        assert_eq!((got.h, got.w, got.c), (h, w, c_out));
        let worst = got
            .data
            .iter()
            .zip(&want)
            .map(|(g, w)| (g - w).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-4, "{worst}");
        let plain = conv.forward(&x.view(), None, false);
        let want = direct(&x, &weight, &bias, c_out);
        assert!(
            plain
                .data
                .iter()
                .zip(&want)
                .all(|(g, w)| (g - w).abs() < 1e-4)
        );
    }
}
