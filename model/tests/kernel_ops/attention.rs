//! The fused attention core (`zm_kernels::attention_core`) against `ops::attention::reference`
//! (scores, padding mask, softmax, dropout with the same factors, product with v): the same
//! output and, with the `autodiff` feature, the same gradients of q, k and v.

use super::{max_diff, on_each_isa, ramp};
use burn::tensor::{Bool, Device, Tensor, TensorData};
use zm_model::kernels::attention_core::{attention_core, available, keep_factors};
use zm_model::ops;

const B: usize = 2;
const LQ: usize = 5;
const LK: usize = 7;
const D: usize = 12;
const H: usize = 3;
const SEED: u64 = 5;

fn tensor<const N: usize>(shape: [usize; N], salt: usize, device: &Device) -> Tensor<N> {
    ramp(shape, salt, (11.0, 1.0), device)
}

/// Keys 5 and 6 of the second batch item are padding.
fn padding(device: &Device) -> Tensor<2, Bool> {
    let pad: Vec<bool> = (0..B * LK).map(|i| i >= LK + 5).collect();
    Tensor::from_data(TensorData::new(pad, [B, LK]), device)
}

/// The reference with the kernel's dropout factors.
fn by_layers(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, keep: f64, device: &Device) -> Tensor<3> {
    let factors: Vec<f32> = (0..B * H)
        .flat_map(|t| keep_factors(LQ * LK, keep, SEED, t))
        .collect();
    let factors = Tensor::<4>::from_data(TensorData::new(factors, [B, H, LQ, LK]), device);
    ops::attention::reference((q, k, v), Some(padding(device)), H, |w| w * factors)
}

#[test]
fn fused_attention_matches_its_reference() {
    let device = Device::flex();
    on_each_isa("fused_attention_matches_its_reference", &device, || {
        if !available() {
            // The kernel's products need a packed ISA; under scalar the layers run instead.
            assert_eq!(zm_sgemm::active_isa(), zm_sgemm::Isa::Scalar);
            return;
        }
        let (q, k, v) = (
            tensor([B, LQ, D], 1, &device),
            tensor([B, LK, D], 2, &device),
            tensor([B, LK, D], 3, &device),
        );
        let qkv = (q.clone(), k.clone(), v.clone());
        let got = attention_core(qkv, Some(padding(&device)), H, (0.7, SEED));
        let d = max_diff(got, by_layers(q, k, v, 0.7, &device));
        assert!(d < 1e-5, "output {d}");
    });
}

#[cfg(feature = "autodiff")]
#[test]
fn fused_attention_gradients_match_its_reference() {
    let device = Device::flex().autodiff();
    on_each_isa(
        "fused_attention_gradients_match_its_reference",
        &device,
        || {
            if !available() {
                // The kernel's products need a packed ISA; under scalar the layers run instead.
                assert_eq!(zm_sgemm::active_isa(), zm_sgemm::Isa::Scalar);
                return;
            }
            let q = tensor::<3>([B, LQ, D], 1, &device).require_grad();
            let k = tensor::<3>([B, LK, D], 2, &device).require_grad();
            let v = tensor::<3>([B, LK, D], 3, &device).require_grad();
            let weights = tensor::<3>([B, LQ, D], 4, &device);
            let qkv = (q.clone(), k.clone(), v.clone());
            let fused = attention_core(qkv, Some(padding(&device)), H, (0.7, SEED));
            let fused = (fused * weights.clone()).sum().backward();
            let layers = (by_layers(q.clone(), k.clone(), v.clone(), 0.7, &device) * weights)
                .sum()
                .backward();
            for (name, x) in [("q", &q), ("k", &k), ("v", &v)] {
                let d = max_diff(x.grad(&fused).expect(name), x.grad(&layers).expect(name));
                assert!(d < 1e-5, "d{name}: {d}");
            }
        },
    );
}
