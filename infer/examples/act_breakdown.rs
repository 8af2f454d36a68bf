//! Where ACT's batch-1 time goes (ZeroMimic size, random weights, two 256×456 images):
//! burn's ResNet-18 trunk vs the folded channels-last one, and the whole forward.
//!
//! `RAYON_NUM_THREADS=2 cargo run --release -p zm-infer --example act_breakdown`

use std::time::Instant;

use burn::tensor::{Device, Tensor, TensorData};
use zm_infer::fast::ActNetwork;
use zm_infer::fast::conv::{Nhwc, recycle};
use zm_infer::fast::trunk::FastResNet;
use zm_model::act::{Act, ActConfig, ActObservation};
use zm_model::fill::unit_values;

fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() {
    let device = Device::flex();
    let model = Act::new(&ActConfig::default(), &device).expect("ACT");
    let (h, w) = (256, 456);
    let pixels = unit_values("breakdown", 2 * 3 * h * w);
    let images = || Tensor::<4>::from_data(TensorData::new(pixels.clone(), [2, 3, h, w]), &device);
    let runs = 9;
    let burn_trunk = median_ms(runs, || {
        let _ = model.backbone.forward(images()).into_data();
    });
    let fast = FastResNet::new(&model.backbone).expect("fold");
    let fast_trunk = median_ms(runs, || {
        let x = Nhwc::from_nchw(&pixels, 2, 3, h, w);
        let y = fast.forward(&x);
        recycle(x.data);
        recycle(y.data);
    });
    let state = || Tensor::<2>::zeros([1, 6], &device);
    let images5 = || images().reshape([1, 2, 3, h, w]);
    let burn_all = median_ms(runs, || {
        let obs = ActObservation {
            state: Some(state()),
            images: images5(),
        };
        let _ = model.forward_inference(obs).into_data();
    });
    let net = ActNetwork::new(model.clone());
    let fast_all = median_ms(runs, || {
        let _ = net
            .forward_inference(images5(), Some(state()))
            .unwrap()
            .into_data();
    });
    println!(
        "ResNet-18 trunk [2,3,256,456]: burn {burn_trunk:.1} ms, folded NHWC {fast_trunk:.1} ms"
    );
    println!("ACT forward: burn {burn_all:.1} ms, with the folded trunk {fast_all:.1} ms");
    println!(
        "rest of ACT (projection, encoder, decoder): ~{:.1} ms",
        fast_all - fast_trunk
    );
}
