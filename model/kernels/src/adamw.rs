//! AdamW with one fused pass per parameter on burn's flex backend: parameter, gradient and both
//! moments are read once and written once, in place where the buffers are not shared.
//!
//! Why: burn's `AdamW` composes a dozen whole-tensor operations per parameter, each reading and
//! writing its operands in full. On Diffusion Policy's 263 M parameters that was 2.3 s of a
//! 6.8 s training step on the 2-core box, against about 0.35 s that the memory traffic of one
//! pass needs.
//!
//! The arithmetic is burn's, in the same f32 order (`zm-train`'s optimizer keeps burn's
//! `AdamWState`, so checkpoints written by either load in the other, and runs burn's `AdamW`
//! itself off flex).

use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Flex, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

/// Scalars of one AdamW step.
#[derive(Debug, Clone, Copy)]
pub struct StepScalars {
    /// The first moment's decay β₁.
    pub beta_1: f32,
    /// The second moment's decay β₂.
    pub beta_2: f32,
    /// The denominator's ε.
    pub epsilon: f32,
    /// `1 − β₁ᵗ` and `1 − β₂ᵗ` at the step's time `t`.
    pub corrections: [f32; 2],
    /// The learning rate.
    pub lr: f32,
    /// The decay factor `1 − lr·λ` (`None` without weight decay).
    pub decay: Option<f32>,
}

/// One fused AdamW step on flex tensors.
#[backend_extension(Flex)]
pub trait FusedAdamWStep: burn::backend::Backend {
    /// `(param, moment_1, moment_2)` after one step from `grad`.
    fn zm_adamw_step(
        param: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        moment_1: FloatTensor<Self>,
        moment_2: FloatTensor<Self>,
        scalars: StepScalars,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

/// `(param, moment_1, moment_2)` after one step from `grad`, on [`FusedAdamWStep`]; the caller
/// checks the device (flex, not autodiff: an optimizer steps the inner tensors) and the dtype
/// (f32).
pub fn adamw_step<const D: usize>(
    param: Tensor<D>,
    grad: Tensor<D>,
    (moment_1, moment_2): (Tensor<D>, Tensor<D>),
    scalars: StepScalars,
) -> (Tensor<D>, Tensor<D>, Tensor<D>) {
    let (p, m, v) = <burn::backend::Dispatch as FusedAdamWStep>::zm_adamw_step(
        param.into_dispatch(),
        grad.into_dispatch(),
        moment_1.into_dispatch(),
        moment_2.into_dispatch(),
        scalars,
    );
    (
        Tensor::from_dispatch(p),
        Tensor::from_dispatch(m),
        Tensor::from_dispatch(v),
    )
}

impl FusedAdamWStep for Flex {
    fn zm_adamw_step(
        param: FlexTensor,
        grad: FlexTensor,
        moment_1: FlexTensor,
        moment_2: FlexTensor,
        s: StepScalars,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        let mut param = owned_contiguous(param);
        let grad = owned_contiguous(grad);
        let mut m = owned_contiguous(moment_1);
        let mut v = owned_contiguous(moment_2);
        let g: &[f32] = grad.as_slice().expect("contiguous f32");
        let (p_out, m_out, v_out) = (
            param.storage_mut::<f32>(),
            m.storage_mut::<f32>(),
            v.storage_mut::<f32>(),
        );
        const CHUNK: usize = 1 << 14;
        p_out
            .par_chunks_mut(CHUNK)
            .zip(m_out.par_chunks_mut(CHUNK))
            .zip(v_out.par_chunks_mut(CHUNK))
            .zip(g.par_chunks(CHUNK))
            .for_each(|(((p, m), v), g)| update(p, m, v, g, &s));
        (param, m, v)
    }
}

/// `t` itself when it is dense from the start of its buffer, else a dense copy.
///
/// Why not `to_contiguous`: on a dense tensor it returns a second handle to the same buffer,
/// and while the first handle lives, `storage_mut` sees the buffer as shared and copies it:
/// three whole-model copies per step (a fifth of a DP step).
fn owned_contiguous(t: FlexTensor) -> FlexTensor {
    let layout = t.layout();
    let dense = t.is_contiguous()
        && layout.start_offset() == 0
        && t.bytes().len() == layout.num_elements() * t.dtype().size();
    if dense { t } else { t.to_contiguous() }
}

/// One chunk of the step, vectorized for the active ISA (zm-sgemm's `Isa`: 16 lanes on
/// AVX-512, 8 on AVX2, 4 on NEON and on baseline x86-64's SSE2). Each lane does the scalar
/// loop's IEEE operations in the same order (no fused multiply-adds), so the result is the
/// same bit for bit on every ISA.
fn update(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], s: &StepScalars) {
    match zm_sgemm::active_isa() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the active ISA is one this CPU has (`zm_sgemm::Isa::supported`).
        zm_sgemm::Isa::Avx512 => unsafe { update_avx512(p, m, v, g, s) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        zm_sgemm::Isa::Avx2 => unsafe { update_avx2(p, m, v, g, s) },
        // aarch64's baseline is NEON: the plain loop is already vectorized for it.
        _ => update_lanes(p, m, v, g, s),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn update_avx512(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], s: &StepScalars) {
    update_lanes(p, m, v, g, s);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], s: &StepScalars) {
    update_lanes(p, m, v, g, s);
}

/// The step on zipped slices: no index checks, so the compiler vectorizes it.
#[inline(always)]
fn update_lanes(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], s: &StepScalars) {
    let decay = s.decay.unwrap_or(1.0);
    let decays = s.decay.is_some();
    for (((p, m), v), &g) in p.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g) {
        *m = *m * s.beta_1 + g * (1.0 - s.beta_1);
        *v = *v * s.beta_2 + g * g * (1.0 - s.beta_2);
        let m_hat = *m / s.corrections[0];
        let v_hat = *v / s.corrections[1];
        let delta = m_hat / (v_hat.sqrt() + s.epsilon);
        let decayed = if decays { *p * decay } else { *p };
        *p = decayed - delta * s.lr;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fixed values (not the device's generator, which other tests draw from concurrently).
    fn values(len: usize, salt: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 37 + salt * 11) % 19) as f32 / 9.5 - 1.0)
            .collect()
    }

    /// Every ISA's step gives the scalar loop's values bit for bit, with and without decay,
    /// at a length that leaves a ragged tail for every lane width.
    #[test]
    fn every_isa_steps_bit_for_bit_like_the_scalar_loop() {
        for decay in [None, Some(0.99)] {
            let s = StepScalars {
                beta_1: 0.9,
                beta_2: 0.999,
                epsilon: 1e-8,
                corrections: [0.19, 0.002],
                lr: 1e-3,
                decay,
            };
            let (p0, m0, v0, g) = (
                values(1003, 1),
                values(1003, 2),
                values(1003, 3),
                values(1003, 4),
            );
            let v0: Vec<f32> = v0.iter().map(|v| v.abs()).collect();
            type Step<'a> = &'a dyn Fn(&mut [f32], &mut [f32], &mut [f32]);
            let step = |run: Step| {
                let (mut p, mut m, mut v) = (p0.clone(), m0.clone(), v0.clone());
                run(&mut p, &mut m, &mut v);
                (p, m, v)
            };
            let want = step(&|p, m, v| update_lanes(p, m, v, &g, &s));
            zm_sgemm::on_each_isa(|isa| {
                let got = step(&|p, m, v| update(p, m, v, &g, &s));
                assert!(got == want, "{isa} differs from the scalar loop");
                zm_test_support::ran_isa("fused AdamW step", isa.name());
            });
        }
    }

    /// Unshared buffers are updated where they lie: no copy of the parameter or the moments.
    #[test]
    fn updates_unshared_buffers_in_place() {
        use burn::backend::flex::Layout;
        use burn::backend::{Bytes, DType, Shape};
        let tensor = |salt| {
            FlexTensor::new(
                Bytes::from_elems(values(300, salt)),
                Layout::contiguous(Shape::new([300])),
                DType::F32,
            )
        };
        let (param, grad, m, v) = (tensor(1), tensor(2), tensor(3), tensor(4));
        let address = |t: &FlexTensor| t.bytes().as_ptr();
        let before = [address(&param), address(&m), address(&v)];
        let scalars = StepScalars {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-8,
            corrections: [0.1, 0.001],
            lr: 1e-2,
            decay: None,
        };
        let (param, m, v) = Flex::zm_adamw_step(param, grad, m, v, scalars);
        assert_eq!([address(&param), address(&m), address(&v)], before);
        assert_ne!(
            param.storage::<f32>(),
            &values(300, 1)[..],
            "the step moved the values"
        );
    }
}
