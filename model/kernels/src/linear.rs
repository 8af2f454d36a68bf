//! A linear layer on flex as one strided product per direction, with a hand-written backward
//! (the `autodiff` feature): `y = x·W (+ bias)` on `[rows, d_in]` rows, and so any product of
//! two matrices (DP's temporal convolutions are such products).
//!
//! Why: burn-flex allocates every product's output zeroed and then copies it into an aligned
//! buffer (`FlexTensor::empty`), so each of a linear layer's three products (forward, input
//! gradient, weight gradient) wrote its output three times, and the bias was one more pass.
//! Here the output is written by the product alone (the bias, when there is one, is its
//! starting value), and both gradients read their transposed operands in place through
//! strides. Products at most one packed panel wide run on zm-sgemm ([`packed_product`]); the
//! others, and everything under `ZM_ISA=scalar`, on the `gemm` crate kernel that burn-flex
//! runs.

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::{DType, Tensor};

use crate::channels_last::{contiguous_f32, f32_tensor};

/// The linear layer's products; see the module docs.
#[backend_extension(Flex, Autodiff: cfg(feature = "autodiff"))]
pub trait RowLinearOps: burn::backend::Backend {
    /// `x·weight + bias` for `x [rows, d_in]`, `weight [d_in, d_out]`, `bias [d_out]`.
    fn zm_linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// `x·weight`, as [`RowLinearOps::zm_linear`] without a bias.
    fn zm_linear_no_bias(x: FloatTensor<Self>, weight: FloatTensor<Self>) -> FloatTensor<Self>;
}

/// Whether the products take these tensors: f32 values whose last axis meets the weight's
/// rows (the caller checks the device: flex, training).
pub fn accepts<const D: usize>(x: &Tensor<D>, weight: &Tensor<2>) -> bool {
    x.dtype() == DType::F32 && weight.dtype() == DType::F32 && x.dims()[D - 1] == weight.dims()[0]
}

/// `x·weight (+ bias)` for `x [rows, d_in]`, `weight [d_in, d_out]`, `bias [d_out]`, on
/// [`RowLinearOps`] ([`accepts`] checks the tensors).
pub fn linear(x: Tensor<2>, weight: Tensor<2>, bias: Option<Tensor<1>>) -> Tensor<2> {
    type Ops = burn::backend::Dispatch;
    let (x, weight) = (x.into_dispatch(), weight.into_dispatch());
    Tensor::from_dispatch(match bias {
        Some(bias) => <Ops as RowLinearOps>::zm_linear(x, weight, bias.into_dispatch()),
        None => <Ops as RowLinearOps>::zm_linear_no_bias(x, weight),
    })
}

const ACCEPTED: &str = "zm_linear takes f32 [rows, d_in] inputs and a [d_in, d_out] weight";

/// Below this many multiply-adds a product runs on the calling thread.
const PARALLEL_MIN_MACS: usize = 1 << 20;

/// One operand of a product: where element `(i, p)` is, `data[i·row + p·col]`.
#[derive(Clone, Copy)]
struct Strided<'a> {
    data: &'a [f32],
    row: usize,
    col: usize,
}

impl<'a> Strided<'a> {
    /// A dense row-major matrix with `cols` columns.
    fn dense(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row: cols,
            col: 1,
        }
    }

    /// The transpose of a dense row-major matrix with `cols` columns.
    #[cfg(feature = "autodiff")]
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row: 1,
            col: cols,
        }
    }
}

/// The `m × n` product `start + a·b` of `a` (`m × k`) and `b` (`k × n`), where `start` is each
/// row of `bias` or nothing.
fn product(
    (m, k, n): (usize, usize, usize),
    a: Strided,
    b: Strided,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let reach = |s: Strided, rows: usize, cols: usize| {
        rows.saturating_sub(1) * s.row + cols.saturating_sub(1) * s.col + 1
    };
    assert!(
        (m == 0 || k == 0 || a.data.len() >= reach(a, m, k))
            && (k == 0 || n == 0 || b.data.len() >= reach(b, k, n))
            && bias.is_none_or(|bias| bias.len() == n),
        "{ACCEPTED}"
    );
    if let Some(out) = packed_product((m, k, n), a, b, bias) {
        return out;
    }
    let mut out = match bias {
        Some(bias) => bias.repeat(m),
        None if k == 0 => vec![0.0; m * n],
        None => Vec::with_capacity(m * n),
    };
    if m == 0 || n == 0 || k == 0 {
        return out;
    }
    let parallelism = if m * n * k >= PARALLEL_MIN_MACS {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    let read_start = bias.is_some();
    // SAFETY: the operands cover every element the strides reach (checked above); `out` has
    // room for `m × n` values, and without a bias the product writes every one of them (it
    // does not read them), so the length is set only after they are all written.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            n as isize,
            read_start,
            a.data.as_ptr(),
            a.col as isize,
            a.row as isize,
            b.data.as_ptr(),
            b.col as isize,
            b.row as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
        if !read_start {
            out.set_len(m * n);
        }
    }
    out
}

/// Rows per block of the bias gradient's partial sums.
#[cfg(feature = "autodiff")]
const ROWS: usize = 64;

/// The column sums of a dense `rows × n` matrix, per block of rows and then the blocks in
/// order, so that the sum does not depend on the number of threads.
#[cfg(feature = "autodiff")]
fn column_sums(values: &[f32], n: usize) -> Vec<f32> {
    use rayon::prelude::*;
    let partials: Vec<Vec<f32>> = values
        .par_chunks(ROWS * n)
        .map(|block| {
            let mut sums = vec![0.0; n];
            for row in block.chunks_exact(n) {
                sums.iter_mut().zip(row).for_each(|(s, v)| *s += v);
            }
            sums
        })
        .collect();
    let mut sums = vec![0.0; n];
    for p in &partials {
        sums.iter_mut().zip(p).for_each(|(s, v)| *s += v);
    }
    sums
}

fn values(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().expect(ACCEPTED)
}

/// The `m × n` product `start + a·b` on zm-sgemm when it is at most one packed panel
/// ([`zm_sgemm::NR`] columns) wide and both operands are dense rows, `None` otherwise or under
/// `ZM_ISA=scalar`.
///
/// Why: a batch-1 temporal convolution of Diffusion Policy's U-Net is such a product, its
/// weight `[c_out, c_in·k]` as `a` (up to 84 MB) and the unfolded 16-step input as `b`.
/// zm-sgemm reads `a`'s rows in place and packs only the narrow `b`, so the weight streams
/// from memory once, where the `gemm` crate packs both operands on every call: 1.4–1.5× the
/// `gemm` crate's rate on the U-Net's shapes (`zm-sgemm`'s `examples/gflops.rs`, 2 threads).
/// On wider products the two run level (within 10 % either way), so those stay on the `gemm`
/// crate, which also reads the gradients' transposed operands through strides.
fn packed_product(
    (m, k, n): (usize, usize, usize),
    a: Strided,
    b: Strided,
    bias: Option<&[f32]>,
) -> Option<Vec<f32>> {
    let dense = a.col == 1 && b.col == 1 && b.row == n;
    if !dense || m == 0 || n == 0 || n > zm_sgemm::NR || k == 0 {
        return None;
    }
    let rhs = zm_sgemm::PackedRhs::new(&b.data[..k * n], k, n)?;
    let zeros;
    let start = match bias {
        Some(bias) => bias,
        None => {
            zeros = vec![0.0; n];
            &zeros
        }
    };
    let offsets = zm_sgemm::Lhs::dense_offsets(m, a.row);
    let runs = [zm_sgemm::Run {
        offset: 0,
        rhs_row: 0,
    }];
    let lhs = zm_sgemm::Lhs {
        data: a.data,
        row_offsets: &offsets,
        runs: &runs,
        run_len: k,
    };
    // The output starts at the bias (or zero) and is written once, never read first.
    let epilogue = zm_sgemm::Epilogue {
        bias: Some(start),
        ..Default::default()
    };
    let mut out = vec![0.0; m * n];
    zm_sgemm::gemm(&lhs, &rhs, &mut out, n, epilogue);
    Some(out)
}

/// The forward product on flex tensors.
fn forward_product(x: &FlexTensor, weight: &FlexTensor, bias: Option<&FlexTensor>) -> FlexTensor {
    let ([rows, d_in], x) = contiguous_f32::<2>(x).expect(ACCEPTED);
    let ([w_in, d_out], weight) = contiguous_f32::<2>(weight).expect(ACCEPTED);
    assert_eq!(d_in, w_in, "{ACCEPTED}");
    let bias = bias.map(|b| contiguous_f32::<1>(b).expect(ACCEPTED).1);
    let y = product(
        (rows, d_in, d_out),
        Strided::dense(values(&x), d_in),
        Strided::dense(values(&weight), d_out),
        bias.as_ref().map(values),
    );
    f32_tensor(y, [rows, d_out])
}

impl RowLinearOps for Flex {
    fn zm_linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        forward_product(&x, &weight, Some(&bias))
    }

    fn zm_linear_no_bias(x: FlexTensor, weight: FlexTensor) -> FlexTensor {
        forward_product(&x, &weight, None)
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

    impl<C: CheckpointStrategy> RowLinearOps for Autodiff<Flex, C> {
        fn zm_linear(
            x: FloatTensor<Self>,
            weight: FloatTensor<Self>,
            bias: FloatTensor<Self>,
        ) -> FloatTensor<Self> {
            let (x, x_node) = x.into_parts();
            let (weight, weight_node) = weight.into_parts();
            let (bias, bias_node) = bias.into_parts();
            let y = forward_product(&x, &weight, Some(&bias));
            let prep = LinearBackward
                .prepare::<C>([x_node, weight_node, bias_node])
                .compute_bound()
                .stateful();
            match prep {
                OpsKind::Tracked(prep) => prep.finish((x, weight), y),
                OpsKind::UnTracked(prep) => prep.finish(y),
            }
        }

        fn zm_linear_no_bias(x: FloatTensor<Self>, weight: FloatTensor<Self>) -> FloatTensor<Self> {
            let (x, x_node) = x.into_parts();
            let (weight, weight_node) = weight.into_parts();
            let y = forward_product(&x, &weight, None);
            let prep = LinearBackward
                .prepare::<C>([x_node, weight_node])
                .compute_bound()
                .stateful();
            match prep {
                OpsKind::Tracked(prep) => prep.finish((x, weight), y),
                OpsKind::UnTracked(prep) => prep.finish(y),
            }
        }
    }

    #[derive(Debug)]
    struct LinearBackward;

    /// `(dx, dweight, dbias)`, each computed only when its parent wants it.
    fn gradients(
        (x, weight): &(FlexTensor, FlexTensor),
        dy: &FlexTensor,
        wanted: [bool; 3],
    ) -> [Option<FlexTensor>; 3] {
        let ([rows, d_in], x) = contiguous_f32::<2>(x).expect(ACCEPTED);
        let (_, weight) = contiguous_f32::<2>(weight).expect(ACCEPTED);
        let ([_, d_out], dy) = contiguous_f32::<2>(dy).expect(ACCEPTED);
        let (x, weight, dy) = (values(&x), values(&weight), values(&dy));
        let dx = wanted[0].then(|| {
            let dx = product(
                (rows, d_out, d_in),
                Strided::dense(dy, d_out),
                Strided::transposed(weight, d_out),
                None,
            );
            f32_tensor(dx, [rows, d_in])
        });
        let dweight = wanted[1].then(|| {
            let dw = product(
                (d_in, rows, d_out),
                Strided::transposed(x, d_in),
                Strided::dense(dy, d_out),
                None,
            );
            f32_tensor(dw, [d_in, d_out])
        });
        let dbias = wanted[2].then(|| f32_tensor(column_sums(dy, d_out), [d_out]));
        [dx, dweight, dbias]
    }

    impl<const N: usize> Backward<Flex, N> for LinearBackward {
        /// The input and the weight.
        type State = (FlexTensor, FlexTensor);

        fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
            let dy = grads.consume::<Flex>(&ops.node);
            let parents: Vec<_> = ops.parents.into_iter().collect();
            let wanted = [0, 1, 2].map(|i| parents.get(i).is_some_and(Option::is_some));
            let computed = gradients(&ops.state, &dy, wanted);
            for (parent, grad) in parents.iter().zip(computed) {
                if let (Some(node), Some(grad)) = (parent, grad) {
                    grads.register::<Flex>(node.id, grad);
                }
            }
        }
    }
}
