//! Channels-last convolutions on [`zm_sgemm`] with the epilogue (bias, residual, ReLU) fused
//! into the product, so each output is written once.
//!
//! With a packed ISA (AVX-512, AVX2, NEON) the product is [`zm_sgemm`] on weights packed once per [`Conv`]: 3×3 stride-1
//! convolutions go through [`crate::winograd`], and the others read their patches in place from
//! the zero-padded input, one run of `k·c_in` values per kernel row, with no im2col (the
//! 3-channel stem's 7 runs of 21 included). Under `ZM_ISA=scalar` the `gemm` crate multiplies im2col
//! patches, into an output that starts as bias (+ residual).

use gemm::{Parallelism, gemm};
use rayon::prelude::*;
use zm_sgemm::{self as sgemm, Epilogue, Lhs, PackedRhs, Run};

use crate::buffers::{recycle, take};
use std::ops::Deref;

use crate::nhwc::{Nhwc, NhwcView, pad};
use crate::winograd::WinogradConv;

/// A square-kernel convolution (no dilation, no groups, symmetric padding), ready for
/// [`Conv::forward`].
#[derive(Debug, Clone)]
pub struct Conv {
    weights: Weights,
    /// `[c_out]`.
    bias: Vec<f32>,
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

/// The weights in the one form the forward uses (one copy kept, not three).
#[derive(Debug, Clone)]
enum Weights {
    /// `[k·k·c_in, c_out]`, row `(ky·k + kx)·c_in + ci`, for the `gemm` crate (`ZM_ISA=scalar`).
    Plain(Vec<f32>),
    /// The same, packed for [`sgemm::gemm`].
    Packed(PackedRhs),
    /// 3×3 stride-1 padding-1 convolutions, in the Winograd domain (packed ISAs).
    Winograd(WinogradConv),
}

/// How a convolution slides: square kernel side, stride and padding (all sides).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Geometry {
    /// Kernel side.
    pub k: usize,
    /// Stride, both axes.
    pub stride: usize,
    /// Zero padding on every side.
    pub pad: usize,
}

impl Geometry {
    /// Output rows and columns for an `h × w` input.
    pub fn output_size(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h + 2 * self.pad - self.k) / self.stride + 1,
            (w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }
}

impl Conv {
    /// From `weight` `[k·k·c_in, c_out]` (row `(ky·k + kx)·c_in + ci`) and `bias` `[c_out]`.
    pub fn new(
        weight: Vec<f32>,
        bias: Vec<f32>,
        c_in: usize,
        c_out: usize,
        geometry: Geometry,
    ) -> Self {
        let Geometry { k, stride, pad } = geometry;
        assert_eq!(weight.len(), k * k * c_in * c_out, "weight shape");
        assert_eq!(bias.len(), c_out, "bias shape");
        let winograd = (k == 3 && stride == 1 && pad == 1)
            .then(|| WinogradConv::new(&weight, &bias, c_in, c_out))
            .flatten();
        let weights = match winograd {
            Some(w) => Weights::Winograd(w),
            None => match PackedRhs::new(&weight, k * k * c_in, c_out) {
                Some(packed) => Weights::Packed(packed),
                None => Weights::Plain(weight),
            },
        };
        Self {
            weights,
            bias,
            c_in,
            c_out,
            k,
            stride,
            pad,
        }
    }

    /// The weight of a `[c_out, c_in, k, k]` (PyTorch order) kernel in [`Conv::new`]'s row
    /// order, each output channel scaled by `scale[co]` (`None`: 1).
    pub fn weight_rows(
        w: &[f32],
        c_out: usize,
        c_in: usize,
        k: usize,
        scale: Option<&[f32]>,
    ) -> Vec<f32> {
        assert_eq!(w.len(), c_out * c_in * k * k, "weight shape");
        // Row `(ky·k + kx)·c_in + ci` holds every output channel; rows are filled in parallel.
        let mut rows = vec![0.0; w.len()];
        rows.par_chunks_mut(c_out)
            .enumerate()
            .for_each(|(row, dst)| {
                let (cell, ci) = (row / c_in, row % c_in);
                for (co, d) in dst.iter_mut().enumerate() {
                    *d = w[(co * c_in + ci) * k * k + cell] * scale.map_or(1.0, |s| s[co]);
                }
            });
        rows
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.c_out
    }

    /// `relu?(conv(x) + bias + residual?)`. The residual, when given, holds the output's
    /// `[n, ho, wo, c_out]` values.
    pub fn forward<D: Deref<Target = [f32]>>(
        &self,
        x: &Nhwc<D>,
        residual: Option<&[f32]>,
        relu: bool,
    ) -> Nhwc {
        let x = &x.view();
        let (k, s, p) = (self.k, self.stride, self.pad);
        let ho = (x.h + 2 * p - k) / s + 1;
        let wo = (x.w + 2 * p - k) / s + 1;
        let epilogue = Epilogue {
            bias: Some(&self.bias),
            residual,
            relu,
        };
        let fresh_output = || take(x.n * ho * wo * self.c_out);
        let data = match &self.weights {
            Weights::Winograd(w) => return w.forward(x, residual, relu),
            Weights::Packed(rhs) if self.c_in * k >= MIN_RUN => {
                let mut out = fresh_output();
                self.in_place(rhs, x, (ho, wo), &mut out, epilogue);
                out
            }
            Weights::Packed(rhs) => {
                let mut out = fresh_output();
                self.through_patches(rhs, x, (ho, wo), &mut out, epilogue);
                out
            }
            Weights::Plain(weight) => {
                let mut out = fresh_output();
                self.with_gemm_crate(weight, x, (ho, wo), &mut out, residual, relu);
                out
            }
        };
        Nhwc {
            data,
            n: x.n,
            h: ho,
            w: wo,
            c: self.c_out,
        }
    }

    /// Whether the patches are `x` itself (1×1, stride 1, no padding).
    fn is_pointwise(&self) -> bool {
        self.k == 1 && self.stride == 1 && self.pad == 0
    }

    /// `out = epilogue(conv(x))` reading every patch in place from the zero-padded input:
    /// output pixel rows point at their window's top-left cell, and kernel row `ky` is one run
    /// of `k·c_in` contiguous values `ky` padded rows further on.
    fn in_place(
        &self,
        rhs: &PackedRhs,
        x: &NhwcView<'_>,
        (ho, wo): (usize, usize),
        out: &mut [f32],
        epilogue: Epilogue<'_>,
    ) {
        let (k, s, c) = (self.k, self.stride, x.c);
        let padded = pad(x, self.pad);
        let source = padded.as_ref().map_or(*x, Nhwc::view);
        let (hp, wp) = (source.h, source.w);
        let offsets: Vec<usize> = (0..x.n)
            .flat_map(|img| {
                (0..ho).flat_map(move |oy| {
                    (0..wo).map(move |ox| ((img * hp + oy * s) * wp + ox * s) * c)
                })
            })
            .collect();
        let runs: Vec<Run> = (0..k)
            .map(|ky| Run {
                offset: ky * wp * c,
                rhs_row: ky * k * c,
            })
            .collect();
        let lhs = Lhs {
            data: source.data,
            row_offsets: &offsets,
            runs: &runs,
            run_len: k * c,
        };
        sgemm::gemm(&lhs, rhs, out, self.c_out, epilogue);
        if let Some(p) = padded {
            recycle(p.data);
        }
    }

    /// `out = epilogue(patches · weight)`, for convolutions whose in-place runs would be too
    /// short (the 3-channel stem).
    fn through_patches(
        &self,
        rhs: &PackedRhs,
        x: &NhwcView<'_>,
        (ho, wo): (usize, usize),
        out: &mut [f32],
        epilogue: Epilogue<'_>,
    ) {
        let kk = self.k * self.k * self.c_in;
        let patches = if self.is_pointwise() {
            None
        } else {
            Some(self.im2col(x, ho, wo))
        };
        let offsets = Lhs::dense_offsets(x.n * ho * wo, kk);
        let lhs = Lhs {
            data: patches.as_deref().unwrap_or(x.data),
            row_offsets: &offsets,
            runs: &[Run {
                offset: 0,
                rhs_row: 0,
            }],
            run_len: kk,
        };
        sgemm::gemm(&lhs, rhs, out, self.c_out, epilogue);
        if let Some(p) = patches {
            recycle(p);
        }
    }

    /// `out = relu?(patches · weight + bias + residual?)` on the `gemm` crate
    /// (`ZM_ISA=scalar`): the output starts as bias (+ residual) and the gemm accumulates into it.
    fn with_gemm_crate(
        &self,
        weight: &[f32],
        x: &NhwcView<'_>,
        (ho, wo): (usize, usize),
        out: &mut [f32],
        residual: Option<&[f32]>,
        relu: bool,
    ) {
        let m = x.n * ho * wo;
        let kk = self.k * self.k * self.c_in;
        out.par_chunks_mut(self.c_out)
            .enumerate()
            .for_each(|(i, row)| {
                row.copy_from_slice(&self.bias);
                if let Some(r) = residual {
                    for (o, v) in row.iter_mut().zip(&r[i * self.c_out..(i + 1) * self.c_out]) {
                        *o += v;
                    }
                }
            });
        let patches = if self.is_pointwise() {
            None
        } else {
            Some(self.im2col(x, ho, wo))
        };
        let lhs = patches.as_deref().unwrap_or(x.data);
        // SAFETY: `out` is `m × c_out`, `lhs` is `m × kk` and `weight` is `kk × c_out`, all
        // row-major and contiguous, as the strides passed say; nothing else aliases `out`.
        unsafe {
            gemm(
                m,
                self.c_out,
                kk,
                out.as_mut_ptr(),
                1,
                self.c_out as isize,
                true,
                lhs.as_ptr(),
                1,
                kk as isize,
                weight.as_ptr(),
                1,
                self.c_out as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                Parallelism::Rayon(rayon::current_num_threads()),
            );
        }
        if let Some(p) = patches {
            recycle(p);
        }
        if relu {
            out.par_chunks_mut(4096)
                .for_each(|c| c.iter_mut().for_each(|v| *v = v.max(0.0)));
        }
    }

    /// `[n·ho·wo, k·k·c_in]` patches, zero outside the image.
    fn im2col(&self, x: &NhwcView<'_>, ho: usize, wo: usize) -> Vec<f32> {
        let (k, s, p, c) = (self.k, self.stride, self.pad as isize, x.c);
        let kk = k * k * c;
        let mut patches = take(x.n * ho * wo * kk);
        patches
            .par_chunks_mut(wo * kk)
            .enumerate()
            .for_each(|(row, out)| {
                let (img, oy) = (row / ho, row % ho);
                for ox in 0..wo {
                    let dst = &mut out[ox * kk..(ox + 1) * kk];
                    for ky in 0..k {
                        let iy = (oy * s + ky) as isize - p;
                        let seg = &mut dst[ky * k * c..(ky + 1) * k * c];
                        // Reused buffers hold stale values: padding is written, not assumed.
                        if iy < 0 || iy >= x.h as isize {
                            seg.fill(0.0);
                            continue;
                        }
                        let base = (img * x.h + iy as usize) * x.w;
                        let ix0 = (ox * s) as isize - p;
                        if ix0 >= 0 && ix0 as usize + k <= x.w {
                            let start = (base + ix0 as usize) * c;
                            seg.copy_from_slice(&x.data[start..start + k * c]);
                            continue;
                        }
                        for kx in 0..k {
                            let ix = ix0 + kx as isize;
                            let cell = &mut seg[kx * c..(kx + 1) * c];
                            if ix >= 0 && (ix as usize) < x.w {
                                let start = (base + ix as usize) * c;
                                cell.copy_from_slice(&x.data[start..start + c]);
                            } else {
                                cell.fill(0.0);
                            }
                        }
                    }
                }
            });
        patches
    }
}

/// Runs shorter than this go through im2col: a register tile reloads its sums after every
/// run, which costs too much on runs this short (the stem's runs of 7×3 = 21 are just above).
const MIN_RUN: usize = 16;
