//! Inference convolutions owned by the deploy path: channels-last (NHWC) activations, frozen
//! batch norm folded into the weights at load time, and the epilogue (bias, residual, ReLU)
//! fused into the product, so each output is written once.
//!
//! With AVX-512 the product is [`super::sgemm`] on weights packed at load time: 3×3 stride-1
//! convolutions go through [`super::winograd`], and the others read their patches in place from
//! the zero-padded input, one run of `k·c_in` values per kernel row, with no im2col (the
//! 3-channel stem's 7 runs of 21 included). Without AVX-512
//! the `gemm` crate multiplies im2col patches, into an output that starts as bias (+ residual).
//!
//! Why not burn flex's conv2d: it spent ~40 % of the ResNet trunk outside its gemm (NCHW↔NHWC
//! copies, weight re-layout and fresh im2col buffers per call, the separate norm passes).

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use gemm::{Parallelism, gemm};
use rayon::prelude::*;

use super::sgemm::{self, Epilogue, Lhs, PackedRhs, Run};
use super::winograd::WinogradConv;
use crate::error::InferError;

thread_local! {
    /// Buffers of earlier calls on this thread: the trunk's large activations and patch
    /// matrices are reused instead of freshly mapped (first-touch page faults were a fifth of
    /// the ACT forward's time).
    static POOL: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Buffers kept per thread.
const POOL_LEN: usize = 8;

/// A buffer of `len` values with unspecified contents (the caller overwrites every value).
pub(super) fn take(len: usize) -> Vec<f32> {
    let reused = POOL.with(|p| {
        let mut p = p.borrow_mut();
        let best = (0..p.len())
            .filter(|&i| p[i].capacity() >= len)
            .min_by_key(|&i| p[i].capacity());
        best.map(|i| p.swap_remove(i))
    });
    let mut v = reused.unwrap_or_default();
    v.resize(len, 0.0);
    v.truncate(len);
    v
}

/// Return a buffer for reuse on this thread.
pub fn recycle(v: Vec<f32>) {
    POOL.with(|p| {
        let mut p = p.borrow_mut();
        p.push(v);
        if p.len() > POOL_LEN {
            // Drop the smallest: the large ones are what is worth keeping.
            if let Some(i) = (0..p.len()).min_by_key(|&i| p[i].capacity()) {
                p.swap_remove(i);
            }
        }
    });
}

/// A batch of channels-last activations `[n, h, w, c]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Nhwc {
    /// Row-major values.
    pub data: Vec<f32>,
    /// Images.
    pub n: usize,
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
    /// Channels.
    pub c: usize,
}

impl Nhwc {
    /// From channels-first `[n, c, h, w]` values.
    pub fn from_nchw(values: &[f32], n: usize, c: usize, h: usize, w: usize) -> Self {
        let mut data = take(values.len());
        data.par_chunks_mut(h * w * c)
            .enumerate()
            .for_each(|(img, out)| {
                let src = &values[img * c * h * w..(img + 1) * c * h * w];
                for (ch, plane) in src.chunks_exact(h * w).enumerate() {
                    for (i, &v) in plane.iter().enumerate() {
                        out[i * c + ch] = v;
                    }
                }
            });
        Self { data, n, h, w, c }
    }
}

/// A convolution with its norm folded in, ready for [`FoldedConv::forward`].
#[derive(Debug, Clone)]
pub struct FoldedConv {
    weights: Weights,
    /// `[c_out]`.
    bias: Vec<f32>,
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

/// The folded weights in the one form the forward uses (one copy kept, not three).
#[derive(Debug, Clone)]
enum Weights {
    /// `[k·k·c_in, c_out]`, row `(ky·k + kx)·c_in + ci`, for the `gemm` crate (no AVX-512).
    Plain(Vec<f32>),
    /// The same, packed for [`sgemm::gemm`].
    Packed(PackedRhs),
    /// 3×3 stride-1 padding-1 convolutions, in the Winograd domain (on AVX-512).
    Winograd(WinogradConv),
}

fn values<const D: usize>(t: burn::tensor::Tensor<D>) -> Result<Vec<f32>, InferError> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| InferError::Usage(format!("weights are not f32: {e:?}")))
}

impl FoldedConv {
    /// Fold `y = conv(x)·scale + shift` (per output channel; `None`: scale 1, shift 0) plus the
    /// convolution's own bias. Only square kernels, equal strides, symmetric explicit padding,
    /// no dilation and no groups (every ResNet-18 convolution).
    pub fn fold(conv: &Conv2d, affine: Option<(Vec<f32>, Vec<f32>)>) -> Result<Self, InferError> {
        let [c_out, c_in, kh, kw] = conv.weight.val().dims();
        let pad = match conv.padding {
            PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => t,
            PaddingConfig2d::Valid => 0,
            _ => return Err(unsupported("padding")),
        };
        if kh != kw
            || conv.stride[0] != conv.stride[1]
            || conv.dilation != [1, 1]
            || conv.groups != 1
        {
            return Err(unsupported("kernel, stride, dilation or groups"));
        }
        let w = values(conv.weight.val())?;
        let own_bias = match &conv.bias {
            Some(b) => values(b.val())?,
            None => vec![0.0; c_out],
        };
        let (scale, shift) = affine.unwrap_or_else(|| (vec![1.0; c_out], vec![0.0; c_out]));
        let k = kh;
        let mut weight = vec![0.0; k * k * c_in * c_out];
        for co in 0..c_out {
            for ci in 0..c_in {
                for ky in 0..k {
                    for kx in 0..k {
                        let src = ((co * c_in + ci) * k + ky) * k + kx;
                        let row = (ky * k + kx) * c_in + ci;
                        weight[row * c_out + co] = w[src] * scale[co];
                    }
                }
            }
        }
        let bias: Vec<f32> = (0..c_out)
            .map(|co| own_bias[co] * scale[co] + shift[co])
            .collect();
        let winograd = (k == 3 && conv.stride[0] == 1 && pad == 1)
            .then(|| WinogradConv::new(&weight, &bias, c_in, c_out))
            .flatten();
        let weights = match winograd {
            Some(w) => Weights::Winograd(w),
            None => match PackedRhs::new(&weight, k * k * c_in, c_out) {
                Some(packed) => Weights::Packed(packed),
                None => Weights::Plain(weight),
            },
        };
        Ok(Self {
            weights,
            bias,
            c_in,
            c_out,
            k,
            stride: conv.stride[0],
            pad,
        })
    }

    /// Output channels.
    pub fn c_out(&self) -> usize {
        self.c_out
    }

    /// `relu?(conv(x) + bias + residual?)`. The residual, when given, has the output's shape.
    pub fn forward(&self, x: &Nhwc, residual: Option<&Nhwc>, relu: bool) -> Nhwc {
        let (k, s, p) = (self.k, self.stride, self.pad);
        let ho = (x.h + 2 * p - k) / s + 1;
        let wo = (x.w + 2 * p - k) / s + 1;
        let epilogue = Epilogue {
            bias: Some(&self.bias),
            residual: residual.map(|r| &r.data[..]),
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
        x: &Nhwc,
        (ho, wo): (usize, usize),
        out: &mut [f32],
        epilogue: Epilogue<'_>,
    ) {
        let (k, s, c) = (self.k, self.stride, x.c);
        let padded = pad(x, self.pad);
        let source = padded.as_ref().unwrap_or(x);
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
            data: &source.data,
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
        x: &Nhwc,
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
            data: patches.as_deref().unwrap_or(&x.data),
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

    /// `out = relu?(patches · weight + bias + residual?)` on the `gemm` crate (CPUs without
    /// AVX-512): the output starts as bias (+ residual) and the gemm accumulates into it.
    fn with_gemm_crate(
        &self,
        weight: &[f32],
        x: &Nhwc,
        (ho, wo): (usize, usize),
        out: &mut [f32],
        residual: Option<&Nhwc>,
        relu: bool,
    ) {
        let m = x.n * ho * wo;
        let kk = self.k * self.k * self.c_in;
        out.par_chunks_mut(self.c_out)
            .enumerate()
            .for_each(|(i, row)| {
                row.copy_from_slice(&self.bias);
                if let Some(r) = residual {
                    for (o, v) in row
                        .iter_mut()
                        .zip(&r.data[i * self.c_out..(i + 1) * self.c_out])
                    {
                        *o += v;
                    }
                }
            });
        let patches = if self.is_pointwise() {
            None
        } else {
            Some(self.im2col(x, ho, wo))
        };
        let lhs = patches.as_deref().unwrap_or(&x.data);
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
    fn im2col(&self, x: &Nhwc, ho: usize, wo: usize) -> Vec<f32> {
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

/// `x` with `p` zero cells around every image (`None` when `p` is 0).
fn pad(x: &Nhwc, p: usize) -> Option<Nhwc> {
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

fn unsupported(what: &str) -> InferError {
    InferError::Usage(format!("fast convolution: unsupported {what}"))
}

/// 3×3 stride-2 max-pool with padding 1 (padding never wins), as ResNet's.
pub fn max_pool_3x3_s2(x: &Nhwc) -> Nhwc {
    let (ho, wo, c) = ((x.h + 2 - 3) / 2 + 1, (x.w + 2 - 3) / 2 + 1, x.c);
    let mut out = take(x.n * ho * wo * c);
    out.fill(f32::NEG_INFINITY);
    out.par_chunks_mut(wo * c)
        .enumerate()
        .for_each(|(row, dst)| {
            let (img, oy) = (row / ho, row % ho);
            for ky in 0..3 {
                let iy = (2 * oy + ky) as isize - 1;
                if iy < 0 || iy >= x.h as isize {
                    continue;
                }
                let src_row = &x.data[(img * x.h + iy as usize) * x.w * c..][..x.w * c];
                for ox in 0..wo {
                    let d = &mut dst[ox * c..(ox + 1) * c];
                    for kx in 0..3 {
                        let ix = (2 * ox + kx) as isize - 1;
                        if ix < 0 || ix >= x.w as isize {
                            continue;
                        }
                        let s = &src_row[ix as usize * c..(ix as usize + 1) * c];
                        for (o, v) in d.iter_mut().zip(s) {
                            *o = o.max(*v);
                        }
                    }
                }
            }
        });
    Nhwc {
        data: out,
        n: x.n,
        h: ho,
        w: wo,
        c,
    }
}
