//! The feed-forward block's `dropout(relu(h + bias))` as one op while training on flex:
//! forward, and with the `autodiff` feature a hand-written backward.
//!
//! Why one op: the hidden activation is the transformer's largest (`rows × 3200`, 12.5 MB for
//! a batch of 8 at ZeroMimic's size), and burn passes over it five times forward (the bias,
//! the ReLU, drawing the mask, applying it) and as often backward. Here the forward is one
//! pass that draws the mask as it goes (the same draws as [`crate::dropout::scaled_keep_mask`]), and the
//! backward another, which reads only the output: a value is kept and positive exactly where
//! the output is positive, and there its gradient is the output gradient times `1 / keep`.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::channels_last::{contiguous_f32, f32_tensor};
use crate::dropout::{CHUNK, KeepDraws};

/// The fused activation; see the module docs.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait BiasReluDropoutOps: burn::backend::Backend {
    /// `max(h + bias, 0) / keep` where the mask of `seed` keeps a value, else 0, for `h`
    /// `[rows, n]` and `bias` `[n]`.
    fn zm_bias_relu_dropout(
        h: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        keep: f64,
        seed: u64,
    ) -> FloatTensor<Self>;
}

/// [`BiasReluDropoutOps`] on `[rows, n]` f32 tensors; the caller checks the device and that
/// dropout is active (training on flex).
pub fn bias_relu_dropout(h: Tensor<2>, bias: Tensor<1>, keep: f64, seed: u64) -> Tensor<2> {
    Tensor::from_dispatch(
        <burn::backend::Dispatch as BiasReluDropoutOps>::zm_bias_relu_dropout(
            h.into_dispatch(),
            bias.into_dispatch(),
            keep,
            seed,
        ),
    )
}

const ACCEPTED: &str = "zm_bias_relu_dropout takes [rows, n] f32 values and an [n] bias";

/// Rows per block of the bias gradient's partial sums.
#[cfg(feature = "autodiff")]
const ROWS: usize = 16;

/// The forward pass over `h` (`rows × bias.len()`).
fn activate(h: &[f32], bias: &[f32], keep: f64, seed: u64) -> Vec<f32> {
    let n = bias.len();
    let scale = (1.0 / keep) as f32;
    let mut out = vec![0.0; h.len()];
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(chunk, out)| {
            let start = chunk * CHUNK;
            let mut kept = KeepDraws::new(keep, seed, chunk);
            let mut column = start % n;
            for (o, &h) in out.iter_mut().zip(&h[start..]) {
                if kept.next_kept() {
                    *o = (h + bias[column]).max(0.0) * scale;
                }
                column += 1;
                if column == n {
                    column = 0;
                }
            }
        });
    out
}

/// `(dh, dbias)` from the output and its gradient.
#[cfg(feature = "autodiff")]
fn activate_grad(out: &[f32], d_out: &[f32], n: usize, keep: f64) -> (Vec<f32>, Vec<f32>) {
    let scale = (1.0 / keep) as f32;
    let mut dh = vec![0.0; out.len()];
    let partials: Vec<Vec<f32>> = dh
        .par_chunks_mut(ROWS * n)
        .enumerate()
        .map(|(block, dh)| {
            let start = block * ROWS * n;
            let mut dbias = vec![0.0; n];
            for (r, dh) in dh.chunks_mut(n).enumerate() {
                let at = start + r * n;
                for (((dh, &o), &g), db) in dh
                    .iter_mut()
                    .zip(&out[at..at + n])
                    .zip(&d_out[at..at + n])
                    .zip(dbias.iter_mut())
                {
                    *dh = if o > 0.0 { g * scale } else { 0.0 };
                    *db += *dh;
                }
            }
            dbias
        })
        .collect();
    let mut dbias = vec![0.0; n];
    for p in &partials {
        dbias.iter_mut().zip(p).for_each(|(a, b)| *a += b);
    }
    (dh, dbias)
}

/// [`activate`] on flex tensors.
fn forward(h: &FlexTensor, bias: &FlexTensor, keep: f64, seed: u64) -> FlexTensor {
    let ([rows, n], h) = contiguous_f32::<2>(h).expect(ACCEPTED);
    let ([n_bias], bias) = contiguous_f32::<1>(bias).expect(ACCEPTED);
    assert_eq!(n, n_bias, "{ACCEPTED}");
    let out = activate(
        h.as_slice().expect(ACCEPTED),
        bias.as_slice().expect(ACCEPTED),
        keep,
        seed,
    );
    f32_tensor(out, [rows, n])
}

impl BiasReluDropoutOps for Flex {
    fn zm_bias_relu_dropout(h: FlexTensor, bias: FlexTensor, keep: f64, seed: u64) -> FlexTensor {
        forward(&h, &bias, keep, seed)
    }
}

#[cfg(feature = "autodiff")]
mod backward {
    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};

    use super::*;

    impl<C: CheckpointStrategy> BiasReluDropoutOps for Autodiff<Flex, C> {
        fn zm_bias_relu_dropout(
            h: FloatTensor<Self>,
            bias: FloatTensor<Self>,
            keep: f64,
            seed: u64,
        ) -> FloatTensor<Self> {
            let (h, h_node) = h.into_parts();
            let (bias, bias_node) = bias.into_parts();
            let out = forward(&h, &bias, keep, seed);
            let prep = BiasReluDropoutBackward
                .prepare::<C>([h_node, bias_node])
                .compute_bound()
                .stateful();
            match prep {
                // The output is also the next linear layer's saved input: one buffer for both.
                OpsKind::Tracked(prep) => prep.finish((out.clone(), keep), out),
                OpsKind::UnTracked(prep) => prep.finish(out),
            }
        }
    }

    #[derive(Debug)]
    struct BiasReluDropoutBackward;

    impl Backward<Flex, 2> for BiasReluDropoutBackward {
        /// The output and the keep probability.
        type State = (FlexTensor, f64);

        fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
            let d_out = grads.consume::<Flex>(&ops.node);
            let [node_h, node_bias] = ops.parents;
            let (out, keep) = &ops.state;
            let ([rows, n], out) = contiguous_f32::<2>(out).expect(ACCEPTED);
            let (_, d_out) = contiguous_f32::<2>(&d_out).expect(ACCEPTED);
            let (dh, dbias) = activate_grad(
                out.as_slice().expect(ACCEPTED),
                d_out.as_slice().expect(ACCEPTED),
                n,
                *keep,
            );
            if let Some(node) = node_bias {
                grads.register::<Flex>(node.id, f32_tensor(dbias, [n]));
            }
            if let Some(node) = node_h {
                grads.register::<Flex>(node.id, f32_tensor(dh, [rows, n]));
            }
        }
    }
}
