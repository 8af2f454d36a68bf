//! The core of multi-head attention while training on flex with a packed ISA, per head
//! `dropout(softmax(q·kᵀ/√d_head + key_bias)) · v`, as one op with a hand-written backward.
//!
//! Why one op: step by step, each head's `q`, `k` and `v` were first transposed out of the
//! projections' `[B, L, D]` rows into `[B, H, L, d_head]` copies, then burn's batched products
//! copied their transposed operands again and zeroed their outputs, and the scale, the
//! softmax, the dropout and every backward step were whole passes of their own; the heads were
//! then transposed back. Here every head reads its columns of the projections in place
//! (zm-sgemm reads rows at any stride), its weights stay in cache from the scores to the
//! product with `v`, and the heads are written straight into the merged `[B, Lq, D]` output.
//! The backward keeps only the softmax weights and draws the dropout mask again from its
//! seed.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::{Bool, Tensor};
use rayon::prelude::*;
use zm_sgemm::{Epilogue, Lhs, PackedRhs, Run, gemm_on_this_thread};

use crate::channels_last::{contiguous_f32, f32_tensor};
use crate::dropout::KeepDraws;

/// The fused attention core; see the module docs.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait AttentionCoreOps: burn::backend::Backend {
    /// For `q [B, Lq, D]`, `k` and `v [B, Lk, D]` split into `n_heads` heads of `D / n_heads`
    /// columns: per head `dropout(softmax(q·kᵀ/√d_head + key_bias)) · v`, merged back into
    /// `[B, Lq, D]`. `key_bias [B, Lk]` is 0, or −∞ for a padding key (no gradient flows into
    /// it); dropout keeps a weight with probability `keep`, drawn from `seed`.
    fn zm_attention(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        key_bias: FloatTensor<Self>,
        n_heads: usize,
        keep: f64,
        seed: u64,
    ) -> FloatTensor<Self>;
}

/// Whether this CPU runs the op (its products are zm-sgemm's packed kernel).
pub fn available() -> bool {
    crate::device::packed_available()
}

/// The attention core on [`AttentionCoreOps`]; the caller checks [`available`], the device
/// (flex) and that dropout is active. `key_padding_mask [B, Lk]` is `true` at padding keys.
pub fn attention_core(
    (q, k, v): (Tensor<3>, Tensor<3>, Tensor<3>),
    key_padding_mask: Option<Tensor<2, Bool>>,
    n_heads: usize,
    (keep, seed): (f64, u64),
) -> Tensor<3> {
    let [b, lk, _] = k.dims();
    let zeros = Tensor::<2>::zeros([b, lk], &k.device());
    let key_bias = match key_padding_mask {
        Some(mask) => zeros.mask_fill(mask, f32::NEG_INFINITY),
        None => zeros,
    };
    Tensor::from_dispatch(<burn::backend::Dispatch as AttentionCoreOps>::zm_attention(
        q.into_dispatch(),
        k.into_dispatch(),
        v.into_dispatch(),
        key_bias.into_dispatch(),
        n_heads,
        keep,
        seed,
    ))
}

const ACCEPTED: &str = "zm_attention takes f32 [B, L, D] inputs whose D splits into the heads";
const AVX512: &str =
    "zm_attention runs only under a packed ISA of zm-sgemm (attention_core::available)";

/// The sizes of one call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    batch: usize,
    lq: usize,
    lk: usize,
    d: usize,
    heads: usize,
    head_dim: usize,
}

impl Dims {
    /// Where row `i` of head `t`'s columns starts in a `[B, len, D]` buffer.
    fn rows(&self, t: usize, len: usize) -> Vec<usize> {
        let (b, h) = (t / self.heads, t % self.heads);
        (0..len)
            .map(|i| (b * len + i) * self.d + h * self.head_dim)
            .collect()
    }

    /// Head `t`'s `len × d_head` block of a `[B, len, D]` buffer, packed as a product's
    /// right-hand side.
    fn pack(&self, values: &[f32], t: usize, len: usize) -> PackedRhs {
        let rows = self.rows(t, len);
        PackedRhs::from_rows(len, self.head_dim, |p, row| {
            row.copy_from_slice(&values[rows[p]..rows[p] + self.head_dim]);
        })
        .expect(AVX512)
    }

    /// The transpose of head `t`'s block (`d_head × len`), packed.
    fn pack_transposed(&self, values: &[f32], t: usize, len: usize) -> PackedRhs {
        let rows = self.rows(t, len);
        PackedRhs::from_fn(self.head_dim, len, |p, j| values[rows[j] + p]).expect(AVX512)
    }

    fn scale(&self) -> f32 {
        1.0 / (self.head_dim as f32).sqrt()
    }
}

/// `c = A·B` where `A`'s rows start at `rows` in `data` and are `B.k()` long.
fn product(data: &[f32], rows: &[usize], rhs: &PackedRhs) -> Vec<f32> {
    let mut c = vec![0.0; rows.len() * rhs.n()];
    accumulate_product(data, rows, rhs, &mut c);
    c
}

/// `c += A·B` for [`product`]'s `A`, into a dense `c` of `B.n()` columns.
fn accumulate_product(data: &[f32], rows: &[usize], rhs: &PackedRhs, c: &mut [f32]) {
    let runs = [Run {
        offset: 0,
        rhs_row: 0,
    }];
    let lhs = Lhs {
        data,
        row_offsets: rows,
        runs: &runs,
        run_len: rhs.k(),
    };
    gemm_on_this_thread(&lhs, rhs, c, rhs.n(), Epilogue::default());
}

/// `c += A·B` for a dense row-major `A` of `a.len() / B.k()` rows (the callers' `c` are fresh
/// zeroed blocks, so this is the product itself).
fn dense_product_into(a: &[f32], rhs: &PackedRhs, c: &mut [f32]) {
    accumulate_product(a, &Lhs::dense_offsets(a.len() / rhs.k(), rhs.k()), rhs, c);
}

/// The `cols × rows` transpose of a dense `rows × cols` matrix.
#[cfg(feature = "autodiff")]
fn transposed(a: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; a.len()];
    for (i, row) in a.chunks_exact(cols).enumerate() {
        for (j, &x) in row.iter().enumerate() {
            t[j * rows + i] = x;
        }
    }
    t
}

/// Head `t`'s dropout factors (`1 / keep` or 0), one per weight of its `Lq × Lk` weights in
/// row-major order; head `t` is head `t % H` of batch item `t / H`.
pub fn keep_factors(len: usize, keep: f64, seed: u64, t: usize) -> Vec<f32> {
    let scale = (1.0 / keep) as f32;
    let mut kept = KeepDraws::new(keep, seed, t);
    (0..len)
        .map(|_| if kept.next_kept() { scale } else { 0.0 })
        .collect()
}

/// Copy each head's `len × d_head` block into its columns of a `[B, len, D]` buffer.
fn merge_heads(blocks: &[f32], dims: &Dims, len: usize) -> Vec<f32> {
    let (hd, heads) = (dims.head_dim, dims.heads);
    let mut out = vec![0.0; dims.batch * len * dims.d];
    out.par_chunks_mut(dims.d)
        .enumerate()
        .for_each(|(row, out)| {
            let (b, i) = (row / len, row % len);
            for (h, out) in out.chunks_exact_mut(hd).enumerate() {
                let block = (b * heads + h) * len * hd;
                out.copy_from_slice(&blocks[block + i * hd..][..hd]);
            }
        });
    out
}

/// The inputs of one call as dense f32 values, with their sizes.
struct Inputs {
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    key_bias: FlexTensor,
    dims: Dims,
}

impl Inputs {
    fn new(
        q: &FlexTensor,
        k: &FlexTensor,
        v: &FlexTensor,
        bias: &FlexTensor,
        heads: usize,
    ) -> Self {
        let ([batch, lq, d], q) = contiguous_f32::<3>(q).expect(ACCEPTED);
        let ([_, lk, _], k) = contiguous_f32::<3>(k).expect(ACCEPTED);
        let (_, v) = contiguous_f32::<3>(v).expect(ACCEPTED);
        let (_, key_bias) = contiguous_f32::<2>(bias).expect(ACCEPTED);
        assert!(heads > 0 && d.is_multiple_of(heads), "{ACCEPTED}");
        let dims = Dims {
            batch,
            lq,
            lk,
            d,
            heads,
            head_dim: d / heads,
        };
        Self {
            q,
            k,
            v,
            key_bias,
            dims,
        }
    }

    fn values(t: &FlexTensor) -> &[f32] {
        t.as_slice().expect(ACCEPTED)
    }
}

/// `(output [B, Lq, D], softmax weights [B·H, Lq, Lk])`.
fn forward(x: &Inputs, keep: f64, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let Dims {
        lq,
        lk,
        head_dim,
        heads,
        batch,
        ..
    } = x.dims;
    let (q, k, v) = (
        Inputs::values(&x.q),
        Inputs::values(&x.k),
        Inputs::values(&x.v),
    );
    let key_bias = Inputs::values(&x.key_bias);
    let mut weights = vec![0.0; batch * heads * lq * lk];
    let mut blocks = vec![0.0; batch * heads * lq * head_dim];
    weights
        .par_chunks_mut(lq * lk)
        .zip(blocks.par_chunks_mut(lq * head_dim))
        .enumerate()
        .for_each(|(t, (weights, block))| {
            let scores = product(q, &x.dims.rows(t, lq), &x.dims.pack_transposed(k, t, lk));
            let bias = &key_bias[(t / heads) * lk..][..lk];
            for (w, s) in weights.chunks_exact_mut(lk).zip(scores.chunks_exact(lk)) {
                softmax_row(w, s, bias, x.dims.scale());
            }
            let mut dropped = keep_factors(lq * lk, keep, seed, t);
            dropped
                .iter_mut()
                .zip(weights.iter())
                .for_each(|(m, w)| *m *= w);
            dense_product_into(&dropped, &x.dims.pack(v, t, lk), block);
        });
    (merge_heads(&blocks, &x.dims, lq), weights)
}

/// `w = softmax(s·scale + bias)`.
fn softmax_row(w: &mut [f32], s: &[f32], bias: &[f32], scale: f32) {
    for ((w, &s), &b) in w.iter_mut().zip(s).zip(bias) {
        *w = s * scale + b;
    }
    let max = w.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for w in w.iter_mut() {
        *w = (*w - max).exp();
        sum += *w;
    }
    w.iter_mut().for_each(|w| *w /= sum);
}

/// Gradients of `q`, `k` and `v`, each `[B, L, D]`, from the output gradient `dy [B, Lq, D]`.
#[cfg(feature = "autodiff")]
fn backward(x: &Inputs, weights: &[f32], dy: &[f32], keep: f64, seed: u64) -> [Vec<f32>; 3] {
    let dims = x.dims;
    let Dims {
        lq,
        lk,
        head_dim,
        heads,
        batch,
        ..
    } = dims;
    let (q, k, v) = (
        Inputs::values(&x.q),
        Inputs::values(&x.k),
        Inputs::values(&x.v),
    );
    let mut dq = vec![0.0; batch * heads * lq * head_dim];
    let mut dk = vec![0.0; batch * heads * lk * head_dim];
    let mut dv = vec![0.0; batch * heads * lk * head_dim];
    dq.par_chunks_mut(lq * head_dim)
        .zip(dk.par_chunks_mut(lk * head_dim))
        .zip(dv.par_chunks_mut(lk * head_dim))
        .enumerate()
        .for_each(|(t, ((dq, dk), dv))| {
            let w = &weights[t * lq * lk..][..lq * lk];
            let factors = keep_factors(lq * lk, keep, seed, t);
            let dropped: Vec<f32> = w.iter().zip(&factors).map(|(w, m)| w * m).collect();
            // dv = dropped weightsᵀ · dy; d(dropped) = dy · vᵀ.
            let dy_rows = dims.rows(t, lq);
            dense_product_into(&transposed(&dropped, lq, lk), &dims.pack(dy, t, lq), dv);
            let mut ds = product(dy, &dy_rows, &dims.pack_transposed(v, t, lk));
            // Through the dropout and the softmax, with the score scale folded in.
            let scale = dims.scale();
            for ((ds, w), m) in ds
                .chunks_exact_mut(lk)
                .zip(w.chunks_exact(lk))
                .zip(factors.chunks_exact(lk))
            {
                ds.iter_mut().zip(m).for_each(|(g, m)| *g *= m);
                let dot: f32 = ds.iter().zip(w).map(|(g, w)| g * w).sum();
                ds.iter_mut()
                    .zip(w)
                    .for_each(|(g, w)| *g = w * (*g - dot) * scale);
            }
            dense_product_into(&ds, &dims.pack(k, t, lk), dq);
            dense_product_into(&transposed(&ds, lq, lk), &dims.pack(q, t, lq), dk);
        });
    [
        merge_heads(&dq, &dims, lq),
        merge_heads(&dk, &dims, lk),
        merge_heads(&dv, &dims, lk),
    ]
}

impl AttentionCoreOps for Flex {
    fn zm_attention(
        q: FlexTensor,
        k: FlexTensor,
        v: FlexTensor,
        key_bias: FlexTensor,
        n_heads: usize,
        keep: f64,
        seed: u64,
    ) -> FlexTensor {
        let x = Inputs::new(&q, &k, &v, &key_bias, n_heads);
        let (y, _) = forward(&x, keep, seed);
        f32_tensor(y, [x.dims.batch, x.dims.lq, x.dims.d])
    }
}

#[cfg(feature = "autodiff")]
mod autodiff {
    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};

    use super::*;

    impl<C: CheckpointStrategy> AttentionCoreOps for Autodiff<Flex, C> {
        fn zm_attention(
            q: FloatTensor<Self>,
            k: FloatTensor<Self>,
            v: FloatTensor<Self>,
            key_bias: FloatTensor<Self>,
            n_heads: usize,
            keep: f64,
            seed: u64,
        ) -> FloatTensor<Self> {
            let (q, q_node) = q.into_parts();
            let (k, k_node) = k.into_parts();
            let (v, v_node) = v.into_parts();
            let (key_bias, _) = key_bias.into_parts();
            let x = Inputs::new(&q, &k, &v, &key_bias, n_heads);
            let (y, weights) = forward(&x, keep, seed);
            let y = f32_tensor(y, [x.dims.batch, x.dims.lq, x.dims.d]);
            let prep = AttentionBackward
                .prepare::<C>([q_node, k_node, v_node])
                .compute_bound()
                .stateful();
            match prep {
                OpsKind::Tracked(prep) => {
                    let state = State {
                        inputs: (x.q, x.k, x.v, x.key_bias),
                        weights: f32_tensor(
                            weights,
                            [x.dims.batch * n_heads, x.dims.lq, x.dims.lk],
                        ),
                        n_heads,
                        keep,
                        seed,
                    };
                    prep.finish(state, y)
                }
                OpsKind::UnTracked(prep) => prep.finish(y),
            }
        }
    }

    /// The inputs, the softmax weights and the dropout's parameters.
    #[derive(Debug, Clone)]
    struct State {
        inputs: (FlexTensor, FlexTensor, FlexTensor, FlexTensor),
        weights: FlexTensor,
        n_heads: usize,
        keep: f64,
        seed: u64,
    }

    #[derive(Debug)]
    struct AttentionBackward;

    impl Backward<Flex, 3> for AttentionBackward {
        type State = State;

        fn backward(self, ops: Ops<State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
            let dy = grads.consume::<Flex>(&ops.node);
            let s = &ops.state;
            let (q, k, v, key_bias) = &s.inputs;
            let x = Inputs::new(q, k, v, key_bias, s.n_heads);
            let (_, dy) = contiguous_f32::<3>(&dy).expect(ACCEPTED);
            let grads_qkv = backward(
                &x,
                Inputs::values(&s.weights),
                Inputs::values(&dy),
                s.keep,
                s.seed,
            );
            let Dims {
                batch, lq, lk, d, ..
            } = x.dims;
            let shapes = [[batch, lq, d], [batch, lk, d], [batch, lk, d]];
            for ((node, grad), shape) in ops.parents.into_iter().zip(grads_qkv).zip(shapes) {
                if let Some(node) = node {
                    grads.register::<Flex>(node.id, f32_tensor(grad, shape));
                }
            }
        }
    }
}
