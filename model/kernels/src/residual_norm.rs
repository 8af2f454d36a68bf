//! Post-norm's `norm(x + dropout(branch))` as one op while training on flex: forward, and with
//! the `autodiff` feature a hand-written backward.
//!
//! Why one op: burn composes a layer norm of about ten whole-tensor operations (means,
//! variance, root, divide, scale, shift), each recorded by autodiff and each with its own
//! backward passes, and the dropout and the residual add are two more. ACT has nineteen such
//! sites per training step (two per encoder layer in the transformer and the CVAE encoder,
//! three in the decoder), and they took about a twentieth of the step. Here the forward is one
//! pass over the rows and the backward one more: each row (512 values) stays in L1 from its
//! mean to its output.
//!
//! The arithmetic is the layer norm's: biased variance, `epsilon` under the root, computed in
//! f32 per row; the gradients of `gamma` and `beta` are summed per block of rows, then the
//! blocks in order, so that a seeded run gives the same result on any number of threads.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use crate::channels_last::{contiguous_f32, f32_tensor};

/// The fused residual norm; see the module docs.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait ResidualNormOps: burn::backend::Backend {
    /// The layer norm over the last axis of `x + mask ⊙ branch` (all three `[rows, d]`), scaled
    /// by `gamma` and shifted by `beta` (`[d]`), with `epsilon` under the root. The mask is a
    /// constant: no gradient flows into it.
    fn zm_residual_norm(
        x: FloatTensor<Self>,
        branch: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;
}

/// Whether [`residual_norm`] takes these tensors: f32, of one shape.
pub fn accepts<const D: usize>(x: &Tensor<D>, branch: &Tensor<D>) -> bool {
    x.dtype() == DType::F32 && branch.dtype() == DType::F32 && x.dims() == branch.dims()
}

/// [`ResidualNormOps::zm_residual_norm`] on `[rows, d]` tensors; the caller checks the device
/// (flex) and the tensors ([`accepts`]).
pub fn residual_norm(
    (x, branch, mask): (Tensor<2>, Tensor<2>, Tensor<2>),
    gamma: Tensor<1>,
    beta: Tensor<1>,
    epsilon: f64,
) -> Tensor<2> {
    Tensor::from_dispatch(
        <burn::backend::Dispatch as ResidualNormOps>::zm_residual_norm(
            x.into_dispatch(),
            branch.into_dispatch(),
            mask.into_dispatch(),
            gamma.into_dispatch(),
            beta.into_dispatch(),
            epsilon,
        ),
    )
}

const ACCEPTED: &str = "zm_residual_norm takes f32 [rows, d] values and [d] gamma and beta";

/// Rows per parallel task: a block's rows and outputs (16 × 512 floats each) stay in L1.
const ROWS: usize = 16;

/// The normalized rows `x̂` (before `gamma` and `beta`) and each row's `1 / √(var + ε)`.
struct Normalized {
    y: Vec<f32>,
    x_hat: Vec<f32>,
    inv_std: Vec<f32>,
}

/// `y = x̂ ⊙ gamma + beta` with `x̂` the normalized rows of `x + mask ⊙ branch`.
fn normalize(
    x: &[f32],
    branch: &[f32],
    mask: &[f32],
    (gamma, beta): (&[f32], &[f32]),
    epsilon: f32,
) -> Normalized {
    let d = gamma.len();
    let rows = x.len() / d;
    let mut y = vec![0.0; x.len()];
    let mut x_hat = vec![0.0; x.len()];
    let mut inv_std = vec![0.0; rows];
    y.par_chunks_mut(ROWS * d)
        .zip(x_hat.par_chunks_mut(ROWS * d))
        .zip(inv_std.par_chunks_mut(ROWS))
        .enumerate()
        .for_each(|(block, ((y, x_hat), inv_std))| {
            let start = block * ROWS * d;
            for (r, inv) in inv_std.iter_mut().enumerate() {
                let at = start + r * d;
                let row = r * d..(r + 1) * d;
                let s = &mut x_hat[row.clone()];
                for (((s, &x), &b), &m) in s
                    .iter_mut()
                    .zip(&x[at..at + d])
                    .zip(&branch[at..at + d])
                    .zip(&mask[at..at + d])
                {
                    *s = x + m * b;
                }
                let mean = lane_sum(s, |v| v) / d as f32;
                let var = lane_sum(s, |v| (v - mean) * (v - mean)) / d as f32;
                *inv = 1.0 / (var + epsilon).sqrt();
                for (((y, s), &g), &b) in y[row].iter_mut().zip(s).zip(gamma).zip(beta) {
                    *s = (*s - mean) * *inv;
                    *y = *s * g + b;
                }
            }
        });
    Normalized { y, x_hat, inv_std }
}

impl ResidualNormOps for Flex {
    fn zm_residual_norm(
        x: FlexTensor,
        branch: FlexTensor,
        mask: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
    ) -> FlexTensor {
        forward(&x, &branch, &mask, (&gamma, &beta), epsilon).0
    }
}

/// The output and what the backward keeps: `x̂` and the inverse deviations.
fn forward(
    x: &FlexTensor,
    branch: &FlexTensor,
    mask: &FlexTensor,
    (gamma, beta): (&FlexTensor, &FlexTensor),
    epsilon: f64,
) -> (FlexTensor, FlexTensor, FlexTensor) {
    let dense = |t: &FlexTensor| contiguous_f32::<2>(t).expect(ACCEPTED);
    let ([rows, d], x) = dense(x);
    let (_, branch) = dense(branch);
    let (_, mask) = dense(mask);
    let (_, gamma) = contiguous_f32::<1>(gamma).expect(ACCEPTED);
    let (_, beta) = contiguous_f32::<1>(beta).expect(ACCEPTED);
    let n = normalize(
        x.as_slice().expect(ACCEPTED),
        branch.as_slice().expect(ACCEPTED),
        mask.as_slice().expect(ACCEPTED),
        (
            gamma.as_slice().expect(ACCEPTED),
            beta.as_slice().expect(ACCEPTED),
        ),
        epsilon as f32,
    );
    (
        f32_tensor(n.y, [rows, d]),
        f32_tensor(n.x_hat, [rows, d]),
        f32_tensor(n.inv_std, [rows]),
    )
}

/// Lanes of the sums below: a row's reductions run as this many independent partial sums,
/// which the compiler keeps in vector registers (one running f32 sum is a chain of dependent
/// adds, four times slower than the rest of the pass).
const LANES: usize = 16;

/// `Σ f(value)` over `values`.
fn lane_sum(values: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    lane_sums_of(values.len(), |j| [f(values[j]), 0.0])[0]
}

/// `Σ_j f(j)` of both components for `j < len`, in a fixed order (lanes, then across them).
fn lane_sums_of(len: usize, f: impl Fn(usize) -> [f32; 2]) -> [f32; 2] {
    let (mut first, mut second) = ([0.0f32; LANES], [0.0f32; LANES]);
    let full = len / LANES * LANES;
    for start in (0..full).step_by(LANES) {
        for (lane, (a, b)) in first.iter_mut().zip(second.iter_mut()).enumerate() {
            let [x, y] = f(start + lane);
            *a += x;
            *b += y;
        }
    }
    let mut sums = [first, second].map(|l| l.iter().sum::<f32>());
    for j in full..len {
        let [a, b] = f(j);
        sums[0] += a;
        sums[1] += b;
    }
    sums
}

/// Gradients of [`normalize`]'s inputs.
#[cfg(feature = "autodiff")]
struct NormalizeGrads {
    /// Of `x`; that of `branch` is this times the mask.
    dx: Vec<f32>,
    dgamma: Vec<f32>,
    dbeta: Vec<f32>,
}

/// Through `y = x̂ ⊙ gamma + beta`: per row, `ds = (g − mean(g) − x̂·mean(g ⊙ x̂)) / σ` with
/// `g = dy ⊙ gamma`.
#[cfg(feature = "autodiff")]
fn normalize_grad(dy: &[f32], x_hat: &[f32], inv_std: &[f32], gamma: &[f32]) -> NormalizeGrads {
    let d = gamma.len();
    let mut dx = vec![0.0; dy.len()];
    let partials: Vec<(Vec<f32>, Vec<f32>)> = dx
        .par_chunks_mut(ROWS * d)
        .zip(inv_std.par_chunks(ROWS))
        .enumerate()
        .map(|(block, (dx, inv_std))| {
            let (mut dgamma, mut dbeta) = (vec![0.0; d], vec![0.0; d]);
            for (r, &inv) in inv_std.iter().enumerate() {
                let at = (block * ROWS + r) * d;
                let (dy, x_hat) = (&dy[at..at + d], &x_hat[at..at + d]);
                for (((&dy, &xh), dg), db) in dy
                    .iter()
                    .zip(x_hat)
                    .zip(dgamma.iter_mut())
                    .zip(dbeta.iter_mut())
                {
                    *dg += dy * xh;
                    *db += dy;
                }
                let [sum_g, sum_gx] = lane_sums_of(d, |j| {
                    let g = dy[j] * gamma[j];
                    [g, g * x_hat[j]]
                });
                let (mean_g, mean_gx) = (sum_g / d as f32, sum_gx / d as f32);
                for (((dx, &dy), &xh), &g) in dx[r * d..(r + 1) * d]
                    .iter_mut()
                    .zip(dy)
                    .zip(x_hat)
                    .zip(gamma)
                {
                    *dx = (dy * g - mean_g - xh * mean_gx) * inv;
                }
            }
            (dgamma, dbeta)
        })
        .collect();
    let (mut dgamma, mut dbeta) = (vec![0.0; d], vec![0.0; d]);
    for (pg, pb) in &partials {
        dgamma.iter_mut().zip(pg).for_each(|(a, b)| *a += b);
        dbeta.iter_mut().zip(pb).for_each(|(a, b)| *a += b);
    }
    NormalizeGrads { dx, dgamma, dbeta }
}

#[cfg(feature = "autodiff")]
mod backward {
    use burn::backend::autodiff::Autodiff;
    use burn::backend::autodiff::checkpoint::base::Checkpointer;
    use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
    use burn::backend::autodiff::grads::Gradients;
    use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};

    use super::*;

    impl<C: CheckpointStrategy> ResidualNormOps for Autodiff<Flex, C> {
        fn zm_residual_norm(
            x: FloatTensor<Self>,
            branch: FloatTensor<Self>,
            mask: FloatTensor<Self>,
            gamma: FloatTensor<Self>,
            beta: FloatTensor<Self>,
            epsilon: f64,
        ) -> FloatTensor<Self> {
            let (x, x_node) = x.into_parts();
            let (branch, branch_node) = branch.into_parts();
            let (mask, _) = mask.into_parts();
            let (gamma, gamma_node) = gamma.into_parts();
            let (beta, beta_node) = beta.into_parts();
            let (y, x_hat, inv_std) = forward(&x, &branch, &mask, (&gamma, &beta), epsilon);
            let prep = ResidualNormBackward
                .prepare::<C>([x_node, branch_node, gamma_node, beta_node])
                .compute_bound()
                .stateful();
            match prep {
                OpsKind::Tracked(prep) => {
                    let state = State {
                        x_hat,
                        inv_std,
                        mask,
                        gamma,
                    };
                    prep.finish(state, y)
                }
                OpsKind::UnTracked(prep) => prep.finish(y),
            }
        }
    }

    /// What the backward needs: `x̂`, the inverse deviations, the mask and `gamma`.
    #[derive(Debug, Clone)]
    struct State {
        x_hat: FlexTensor,
        inv_std: FlexTensor,
        mask: FlexTensor,
        gamma: FlexTensor,
    }

    #[derive(Debug)]
    struct ResidualNormBackward;

    fn slice(t: &FlexTensor) -> &[f32] {
        t.as_slice::<f32>().expect(ACCEPTED)
    }

    impl Backward<Flex, 4> for ResidualNormBackward {
        type State = State;

        fn backward(self, ops: Ops<State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
            let dy = grads.consume::<Flex>(&ops.node);
            let [node_x, node_branch, node_gamma, node_beta] = ops.parents;
            let s = &ops.state;
            let ([rows, d], dy) = contiguous_f32::<2>(&dy).expect(ACCEPTED);
            let g = normalize_grad(
                slice(&dy),
                slice(&s.x_hat),
                slice(&s.inv_std),
                slice(&s.gamma),
            );
            if let Some(node) = node_gamma {
                grads.register::<Flex>(node.id, f32_tensor(g.dgamma, [d]));
            }
            if let Some(node) = node_beta {
                grads.register::<Flex>(node.id, f32_tensor(g.dbeta, [d]));
            }
            if let Some(node) = node_branch {
                let dbranch: Vec<f32> =
                    g.dx.par_iter()
                        .zip(slice(&s.mask))
                        .map(|(g, m)| g * m)
                        .collect();
                grads.register::<Flex>(node.id, f32_tensor(dbranch, [rows, d]));
            }
            if let Some(node) = node_x {
                grads.register::<Flex>(node.id, f32_tensor(g.dx, [rows, d]));
            }
        }
    }
}
