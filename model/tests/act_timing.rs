//! A quick batch-1 inference timing of full-size ACT on the CPU (flex), not a benchmark:
//!
//! `RAYON_NUM_THREADS=2 CARGO_TARGET_DIR=/work/target-model cargo test --release -p zm-model \
//!  --test integration act_timing -- --ignored --nocapture`

use std::time::Instant;

use burn::tensor::{Device, Distribution, Tensor};
use zm_model::act::{Act, ActConfig, ActObservation};

#[test]
#[ignore = "timing; run in release by hand"]
fn act_full_batch1_inference_time() {
    let device = Device::flex();
    let config = ActConfig::default();
    let model = Act::new(&config, &device).unwrap();
    let obs = ActObservation {
        state: Some(Tensor::random(
            [1, config.state_dim],
            Distribution::Default,
            &device,
        )),
        images: Tensor::random(
            [1, config.n_cameras, 3, 256, 456],
            Distribution::Default,
            &device,
        ),
    };
    let run = || {
        let t = Instant::now();
        let out = model.forward_inference(obs.clone()).into_data();
        assert_eq!(
            out.shape().as_slice(),
            &[1, config.chunk_size, config.action_dim]
        );
        t.elapsed().as_secs_f64() * 1e3
    };
    run();
    run();
    let mut times: Vec<f64> = (0..7).map(|_| run()).collect();
    times.sort_by(f64::total_cmp);
    let backbone = {
        let imgs = obs.images.clone().reshape([2, 3, 256, 456]);
        let _ = model.backbone.forward(imgs.clone()).into_data();
        let t = Instant::now();
        let _ = model.backbone.forward(imgs).into_data();
        t.elapsed().as_secs_f64() * 1e3
    };
    let encode = {
        let latent = Tensor::zeros([1, config.latent_dim], &device);
        let t = Instant::now();
        let _ = model.encode(obs.clone(), latent).0.into_data();
        t.elapsed().as_secs_f64() * 1e3
    };
    eprintln!("backbone + encoder: {encode:.1} ms");
    eprintln!(
        "ACT full, batch 1, 2 × 256×456: median {:.1} ms (min {:.1}, max {:.1}); backbone alone {backbone:.1} ms",
        times[3], times[0], times[6]
    );
}
