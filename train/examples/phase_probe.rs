use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;
use zm_model::resnet::{NormKind, ResNetConfig};
fn main() {
    for ad in [std::env::var("AD").is_ok()] {
        let base = Device::flex();
        let device = if ad {
            base.clone().autodiff()
        } else {
            base.clone()
        };
        let net = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
        let x = Tensor::<4>::random([16, 3, 256, 456], Distribution::Default, &device);
        for _ in 0..3 {
            let t = Instant::now();
            let y = net.forward(x.clone());
            let s: f32 = y.clone().sum().into_scalar();
            let f = t.elapsed().as_secs_f64();
            let t = Instant::now();
            if ad {
                let _g = y.sum().backward();
            }
            println!(
                "autodiff {ad}: forward {:.0} ms, backward {:.0} ms ({s})",
                f * 1e3,
                t.elapsed().as_secs_f64() * 1e3
            );
        }
    }
}
