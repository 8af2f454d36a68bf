//! Gradients of a bias-free convolution `y = conv(x, W)`, channels-last, on [`zm_sgemm`].
//!
//! - Input, stride 1: `dx` is the convolution of `dy` with the kernel flipped in both axes and
//!   its channel axes swapped, padded `k − 1 − p`, so it runs on [`Conv::forward`] and 3×3
//!   layers get Winograd.
//! - Input, other strides: `dpatches = dy · W` per image, then each patch row is added back
//!   onto the input cells it was read from.
//! - Weight: `dW = Σ dy_co(pixel) · patch(pixel)` as products whose left-hand rows are `dy`'s
//!   channel planes, read in place from the channels-first gradient, and whose right-hand side
//!   is a block of patches copied whole from the zero-padded input, `k` runs per patch.
//!
//! Every function returns `None` under `ZM_ISA=scalar` (no packed kernel); callers keep their
//! own convolution then.
//! Weights are in PyTorch's `[c_out, c_in, k, k]` order throughout.

use rayon::prelude::*;
use zm_sgemm::{self as sgemm, Epilogue, Lhs, PackedRhs, Run};

use crate::buffers::{recycle, take};
use crate::conv::{Conv, Geometry};
use std::ops::Deref;

use crate::nhwc::{Nhwc, NhwcView, pad};

/// Bytes of patches one weight-gradient product takes (a few L2s: long enough runs, and the
/// block stays in cache while every output-channel row passes over it).
const PATCH_BLOCK_BYTES: usize = 4 << 20;

/// `dx` `[n, h, w, c_in]` of `conv(x, weight)` from `dy` `[n, ho, wo, c_out]`, where `(h, w)` is
/// the input's size.
pub fn input_grad<D: Deref<Target = [f32]>>(
    weight: &[f32],
    c_in: usize,
    geometry: Geometry,
    dy: &Nhwc<D>,
    (h, w): (usize, usize),
) -> Option<Nhwc> {
    let dy = &dy.view();
    if !sgemm::packed_available() {
        return None;
    }
    let Geometry { k, stride, pad } = geometry;
    assert_eq!(weight.len(), dy.c * c_in * k * k, "weight shape");
    if stride == 1 && pad < k {
        Some(input_grad_by_flipped_conv(weight, c_in, geometry, dy))
    } else {
        input_grad_by_scatter(weight, c_in, geometry, dy, (h, w))
    }
}

fn input_grad_by_flipped_conv(
    weight: &[f32],
    c_in: usize,
    geometry: Geometry,
    dy: &NhwcView<'_>,
) -> Nhwc {
    let Geometry { k, pad, .. } = geometry;
    let c_out = dy.c;
    // The flipped convolution reads `dy`'s channels and writes `x`'s: its weight row
    // `(ky·k + kx)·c_out + co`, column `ci`, is W[co, ci, k−1−ky, k−1−kx].
    let mut rows = vec![0.0; weight.len()];
    rows.par_chunks_mut(c_in)
        .enumerate()
        .for_each(|(row, dst)| {
            let (cell, co) = (row / c_out, row % c_out);
            let flipped_cell = k * k - 1 - cell;
            for (ci, d) in dst.iter_mut().enumerate() {
                *d = weight[(co * c_in + ci) * k * k + flipped_cell];
            }
        });
    let flipped = Geometry {
        k,
        stride: 1,
        pad: k - 1 - pad,
    };
    Conv::new(rows, vec![0.0; c_in], c_out, c_in, flipped).forward(dy, None, false)
}

fn input_grad_by_scatter(
    weight: &[f32],
    c_in: usize,
    geometry: Geometry,
    dy: &NhwcView<'_>,
    (h, w): (usize, usize),
) -> Option<Nhwc> {
    let Geometry { k, stride, pad } = geometry;
    let (c_out, ho, wo) = (dy.c, dy.h, dy.w);
    let patch = k * k * c_in;
    // Column `(ky·k + kx)·c_in + ci` of row `co` is W[co, ci, ky, kx]: a patch row's order.
    let rows: Vec<f32> = weight
        .chunks_exact(c_in * k * k)
        .flat_map(|w_co| crate::nhwc::transposed(w_co, c_in, k * k))
        .collect();
    let rhs = PackedRhs::new(&rows, c_out, patch)?;
    let zeros = vec![0.0; patch];
    let mut dx = Nhwc::zeros(dy.n, h, w, c_in);
    let pixels = ho * wo;
    dx.data
        .par_chunks_mut(h * w * c_in)
        .zip(dy.data.par_chunks(pixels * c_out))
        .for_each(|(dst, dy_image)| {
            let offsets = Lhs::dense_offsets(pixels, c_out);
            let lhs = Lhs {
                data: dy_image,
                row_offsets: &offsets,
                runs: &[Run {
                    offset: 0,
                    rhs_row: 0,
                }],
                run_len: c_out,
            };
            let mut patches = take(pixels * patch);
            let write = Epilogue {
                bias: Some(&zeros),
                residual: None,
                relu: false,
            };
            sgemm::gemm_on_this_thread(&lhs, &rhs, &mut patches, patch, write);
            for (p, grad) in patches.chunks_exact(patch).enumerate() {
                let (oy, ox) = (p / wo, p % wo);
                for ky in 0..k {
                    let Some(iy) = (oy * stride + ky).checked_sub(pad).filter(|&y| y < h) else {
                        continue;
                    };
                    for kx in 0..k {
                        let Some(ix) = (ox * stride + kx).checked_sub(pad).filter(|&x| x < w)
                        else {
                            continue;
                        };
                        let cell = &mut dst[(iy * w + ix) * c_in..][..c_in];
                        let from = &grad[(ky * k + kx) * c_in..][..c_in];
                        cell.iter_mut().zip(from).for_each(|(d, g)| *d += g);
                    }
                }
            }
            recycle(patches);
        });
    Some(dx)
}

/// `dW` `[c_out, c_in, k, k]` of `conv(x, W)` from `x` `[n, h, w, c_in]` and the channels-last
/// output gradient `dy` `[n, ho, wo, c_out]`: by Winograd for 3×3 stride-1 padding-1 layers
/// ([`crate::winograd_grad`], 2.25× fewer multiply-adds), else [`weight_grad`] on `dy`
/// transposed.
pub fn weight_grad_nhwc<D: Deref<Target = [f32]>, E: Deref<Target = [f32]>>(
    x: &Nhwc<D>,
    dy: &Nhwc<E>,
    geometry: Geometry,
) -> Option<Vec<f32>> {
    let winograd = Geometry {
        k: 3,
        stride: 1,
        pad: 1,
    };
    if geometry == winograd {
        return crate::winograd_grad::weight_grad_3x3(&x.view(), &dy.view());
    }
    let dy_nchw = dy.to_nchw();
    let grad = weight_grad(x, &dy_nchw, dy.c, geometry);
    recycle(dy_nchw);
    grad
}

/// `dW` `[c_out, c_in, k, k]` of `conv(x, W)` from `x` `[n, h, w, c_in]` and the channels-first
/// output gradient `dy_nchw` `[n, c_out, ho, wo]`.
pub fn weight_grad<D: Deref<Target = [f32]>>(
    x: &Nhwc<D>,
    dy_nchw: &[f32],
    c_out: usize,
    geometry: Geometry,
) -> Option<Vec<f32>> {
    if !sgemm::packed_available() {
        return None;
    }
    let x = &x.view();
    let Geometry { k, stride, pad: p } = geometry;
    let (ho, wo) = geometry.output_size(x.h, x.w);
    let pixels = ho * wo;
    assert_eq!(dy_nchw.len(), x.n * c_out * pixels, "output gradient shape");
    let c = x.c;
    let patch = k * k * c;
    let padded = pad(x, p);
    let source = padded.as_ref().map_or(*x, Nhwc::view);
    let (hp, wp) = (source.h, source.w);
    // A block is `images` whole images, or one image's pixels `first..first + len`.
    let block_rows = (PATCH_BLOCK_BYTES / (4 * patch)).clamp(128, 4096);
    let images_per_block = (block_rows / pixels.max(1)).max(1);
    let blocks: Vec<(usize, usize, usize, usize)> = if images_per_block > 1 {
        (0..x.n)
            .step_by(images_per_block)
            .map(|img| (img, images_per_block.min(x.n - img), 0, pixels))
            .collect()
    } else {
        (0..x.n)
            .flat_map(|img| {
                (0..pixels)
                    .step_by(block_rows)
                    .map(move |first| (img, 1, first, block_rows.min(pixels - first)))
            })
            .collect()
    };
    // One contiguous share of the blocks per thread, each summed into one accumulator and
    // packed into one reused buffer (a fold per rayon split would allocate, zero and add up a
    // `c_out × patch` accumulator per split).
    let share = blocks
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(1);
    let sum = blocks
        .par_chunks(share)
        .map(|share| {
            let mut acc = vec![0.0f32; c_out * patch];
            let mut buffer = take(0);
            for &(first_image, images, first, len) in share {
                let rhs = PackedRhs::from_rows_in(buffer, images * len, patch, |r, row| {
                    let (img, pixel) = (first_image + r / len, first + r % len);
                    let (oy, ox) = (pixel / wo, pixel % wo);
                    for ky in 0..k {
                        let at = ((img * hp + oy * stride + ky) * wp + ox * stride) * c;
                        row[ky * k * c..(ky + 1) * k * c]
                            .copy_from_slice(&source.data[at..at + k * c]);
                    }
                })
                .expect("the packed kernels were checked");
                let offsets: Vec<usize> = (0..c_out)
                    .map(|co| (first_image * c_out + co) * pixels + first)
                    .collect();
                let runs: Vec<Run> = (0..images)
                    .map(|i| Run {
                        offset: i * c_out * pixels,
                        rhs_row: i * len,
                    })
                    .collect();
                let lhs = Lhs {
                    data: dy_nchw,
                    row_offsets: &offsets,
                    runs: &runs,
                    run_len: len,
                };
                let accumulate = Epilogue {
                    bias: None,
                    residual: None,
                    relu: false,
                };
                sgemm::gemm_on_this_thread(&lhs, &rhs, &mut acc, patch, accumulate);
                buffer = rhs.into_buffer();
            }
            recycle(buffer);
            acc
        })
        .reduce_with(|mut a, b| {
            a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
            a
        })
        .unwrap_or_else(|| vec![0.0f32; c_out * patch]);
    if let Some(p) = padded {
        recycle(p.data);
    }
    // From patch order `[co][(ky·k + kx)·c_in + ci]` to `[co][ci][ky][kx]`.
    let mut grad = vec![0.0; sum.len()];
    for co in 0..c_out {
        for cell in 0..k * k {
            for ci in 0..c {
                grad[(co * c + ci) * k * k + cell] = sum[(co * k * k + cell) * c + ci];
            }
        }
    }
    Some(grad)
}

/// `Σ dy` over images and pixels, per channel: the gradient of a convolution's bias.
pub fn bias_grad<D: Deref<Target = [f32]> + Sync>(dy: &Nhwc<D>) -> Vec<f32> {
    let c = dy.c;
    // A few thousand pixels per task, each task summing into its own row of sums.
    dy.data
        .par_chunks(c * 2048)
        .fold(
            || vec![0.0f32; c],
            |mut sums, pixels| {
                for pixel in pixels.chunks_exact(c) {
                    sums.iter_mut().zip(pixel).for_each(|(s, v)| *s += v);
                }
                sums
            },
        )
        .reduce(
            || vec![0.0f32; c],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        )
}

/// `grad · [out > 0]`: the gradient through a ReLU, from the ReLU's output, in a new buffer.
pub fn relu_grad(grad: &[f32], out: &[f32]) -> Vec<f32> {
    assert_eq!(grad.len(), out.len(), "gradient and output sizes");
    let mut masked = take(grad.len());
    masked
        .par_chunks_mut(1 << 14)
        .zip(grad.par_chunks(1 << 14).zip(out.par_chunks(1 << 14)))
        .for_each(|(m, (g, y))| {
            for ((m, &g), &y) in m.iter_mut().zip(g).zip(y) {
                *m = if y > 0.0 { g } else { 0.0 };
            }
        });
    masked
}

/// `grad ← grad · [out > 0]`: the gradient through a ReLU, from the ReLU's output.
pub fn relu_grad_in_place(grad: &mut [f32], out: &[f32]) {
    assert_eq!(grad.len(), out.len(), "gradient and output sizes");
    grad.par_chunks_mut(1 << 14)
        .zip(out.par_chunks(1 << 14))
        .for_each(|(g, y)| {
            g.iter_mut()
                .zip(y)
                .for_each(|(g, &y)| *g = if y > 0.0 { *g } else { 0.0 });
        });
}

/// `sum ← sum + other`, elementwise.
pub fn add_in_place(sum: &mut [f32], other: &[f32]) {
    assert_eq!(sum.len(), other.len(), "summand sizes");
    sum.par_chunks_mut(1 << 14)
        .zip(other.par_chunks(1 << 14))
        .for_each(|(s, o)| s.iter_mut().zip(o).for_each(|(s, o)| *s += o));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (((i * 7919 + salt * 104_729) % 2003) as f32 / 1001.5 - 1.0) * 0.5)
            .collect()
    }

    /// `y[n, oy, ox, co]` by the definition, NHWC in and out, PyTorch-order weight.
    fn direct(x: &Nhwc, weight: &[f32], c_out: usize, g: Geometry) -> Nhwc {
        let (ho, wo) = g.output_size(x.h, x.w);
        let mut y = vec![0.0f32; x.n * ho * wo * c_out];
        for n in 0..x.n {
            for oy in 0..ho {
                for ox in 0..wo {
                    for co in 0..c_out {
                        let mut s = 0.0;
                        for ci in 0..x.c {
                            for ky in 0..g.k {
                                for kx in 0..g.k {
                                    let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                                    let ix = (ox * g.stride + kx) as isize - g.pad as isize;
                                    if iy < 0 || ix < 0 || iy >= x.h as isize || ix >= x.w as isize
                                    {
                                        continue;
                                    }
                                    let xv = x.data
                                        [((n * x.h + iy as usize) * x.w + ix as usize) * x.c + ci];
                                    s += xv * weight[((co * x.c + ci) * g.k + ky) * g.k + kx];
                                }
                            }
                        }
                        y[((n * ho + oy) * wo + ox) * c_out + co] = s;
                    }
                }
            }
        }
        Nhwc {
            data: y,
            n: x.n,
            h: ho,
            w: wo,
            c: c_out,
        }
    }

    fn worst(got: &[f32], want: &[f32]) -> f32 {
        assert_eq!(got.len(), want.len());
        got.iter()
            .zip(want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max)
    }

    /// The gradients are checked as the adjoint identities `⟨dy, conv(x)⟩ = ⟨dx, x⟩ =
    /// ⟨dW, W⟩`, each side from the direct convolution, at every stride and padding ResNet
    /// uses plus odd sizes.
    #[test]
    fn gradients_match_the_direct_convolution_adjoint() {
        sgemm::on_each_isa(gradients_match_on);
    }

    fn gradients_match_on(isa: sgemm::Isa) {
        if isa == sgemm::Isa::Scalar {
            // The reference path: the callers keep burn's gradients.
            assert!(
                input_grad(
                    &[0.0; 1],
                    1,
                    Geometry {
                        k: 1,
                        stride: 1,
                        pad: 0
                    },
                    &Nhwc::zeros(1, 1, 1, 1),
                    (1, 1)
                )
                .is_none()
            );
            return;
        }
        zm_test_support::ran_isa("conv gradients match the direct adjoint", isa.name());
        let cases = [
            (3, 1, 1, 5, 7, 9, 6),
            (3, 2, 1, 4, 9, 7, 10),
            (1, 2, 0, 6, 8, 5, 12),
            (1, 1, 0, 3, 5, 4, 8),
            (7, 2, 3, 3, 11, 13, 5),
        ];
        for (k, stride, pad, c_in, h, w, c_out) in cases {
            let g = Geometry { k, stride, pad };
            let n = 2;
            let x = Nhwc {
                data: values(n * h * w * c_in, 1),
                n,
                h,
                w,
                c: c_in,
            };
            let weight = values(c_out * c_in * k * k, 2);
            let (ho, wo) = g.output_size(h, w);
            let dy = Nhwc {
                data: values(n * ho * wo * c_out, 3),
                n,
                h: ho,
                w: wo,
                c: c_out,
            };
            let dx = input_grad(&weight, c_in, g, &dy, (h, w)).unwrap();
            assert_eq!((dx.n, dx.h, dx.w, dx.c), (n, h, w, c_in));
            // dx[i] = Σ dy · ∂y/∂x[i]: probe with one-hot inputs is the direct definition of
            // the adjoint, so compare against conv applied to each unit input.
            let mut want_dx = vec![0.0f32; x.data.len()];
            for (i, slot) in want_dx.iter_mut().enumerate() {
                let mut unit = Nhwc::zeros(n, h, w, c_in);
                unit.data[i] = 1.0;
                let y = direct(&unit, &weight, c_out, g);
                *slot = y.data.iter().zip(&dy.data).map(|(a, b)| a * b).sum();
            }
            assert!(
                worst(&dx.data, &want_dx) < 1e-4,
                "dx, k {k} stride {stride} pad {pad}"
            );
            let dw = weight_grad(&x, &dy.to_nchw(), c_out, g).unwrap();
            let mut want_dw = vec![0.0f32; weight.len()];
            for (i, slot) in want_dw.iter_mut().enumerate() {
                let mut unit = vec![0.0; weight.len()];
                unit[i] = 1.0;
                let y = direct(&x, &unit, c_out, g);
                *slot = y.data.iter().zip(&dy.data).map(|(a, b)| a * b).sum();
            }
            assert!(
                worst(&dw, &want_dw) < 1e-4,
                "dW, k {k} stride {stride} pad {pad}"
            );
        }
    }

    #[test]
    fn nchw_round_trips_through_channels_last() {
        // Whole 8×8 tiles with ragged edges, and shapes smaller than a tile.
        for (n, c, h, w) in [(3, 5, 4, 7), (2, 19, 5, 7), (1, 16, 4, 4)] {
            let nchw = values(n * c * h * w, 4);
            let x = Nhwc::from_nchw(&nchw, n, c, h, w);
            for (img, ch, y, xx) in [
                (n - 1, 1, 2, 3),
                (0, c - 1, h - 1, w - 1),
                (n - 1, c / 2, 0, 1),
            ] {
                assert_eq!(
                    x.data[((img * h + y) * w + xx) * c + ch],
                    nchw[((img * c + ch) * h + y) * w + xx]
                );
            }
            assert_eq!(x.to_nchw(), nchw);
        }
    }
}
