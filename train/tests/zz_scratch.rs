mod common;
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Bool, Device, Distribution, Tensor};
use rand::SeedableRng;
use std::time::Instant;
use zm_train::optim::{adamw, clip_global_norm, learning_rates};
use zm_train::policy::{DeviceBatch, Net};

#[test]
#[ignore]
fn make_scratch_dataset() {
    let dir = std::path::Path::new("/tmp/zt/data");
    let _ = std::fs::remove_dir_all(dir);
    common::write_dataset(dir, &common::TinySpec::default());
    common::write_tiny_config(std::path::Path::new("/tmp/zt"), "");
}

#[test]
#[ignore]
fn phases() {
    let (h, w, b): (usize, usize, usize) = (
        std::env::var("H").map(|v| v.parse().unwrap()).unwrap_or(32),
        std::env::var("W").map(|v| v.parse().unwrap()).unwrap_or(32),
        std::env::var("B").map(|v| v.parse().unwrap()).unwrap_or(4),
    );
    let base = Device::flex();
    let device = base.clone().autodiff();
    let cfg = zm_model::act::ActConfig { dim_model: 128, n_heads: 4, dim_feedforward: 256, n_encoder_layers: 2, n_vae_encoder_layers: 2, latent_dim: 16, ..Default::default() };
    let pc = zm_model::checkpoint::PolicyConfig::Act(cfg);
    let mut net = Some(Net::new(&pc, &device).unwrap());
    let optim_cfg = zm_train::config::OptimConfig::act();
    let mut opt = adamw(&optim_cfg);
    let batch = DeviceBatch { len: b, device: device.clone(),
        images: Tensor::random([b, 2, 3, h, w], Distribution::Default, &device),
        state: Tensor::random([b, 6], Distribution::Default, &device),
        action: Tensor::random([b, 10, 6], Distribution::Default, &device),
        is_pad: Tensor::<2, Bool>::full([b, 10], false, &device) };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    for i in 0..4 {
        let n = net.take().unwrap();
        let t0 = Instant::now();
        let loss = n.loss(&batch, &mut rng).total;
        let _v = loss.clone().into_scalar::<f32>();
        let t1 = Instant::now();
        let g = loss.backward();
        let t2 = Instant::now();
        let mut grads = GradientsParams::from_grads(g, &n);
        let t3 = Instant::now();
        clip_global_norm(&n, &mut grads, Some(10.0));
        let t4 = Instant::now();
        let n2 = opt.step(learning_rates(&optim_cfg, 1.0), n, grads);
        let _ = n2.num_params();
        let t5 = Instant::now();
        let fwd_only = { let v = n2.valid(); let bb = DeviceBatch { len: b, device: base.clone(), images: batch.images.clone().inner(), state: batch.state.clone().inner(), action: batch.action.clone().inner(), is_pad: batch.is_pad.clone().inner() }; let t = Instant::now(); let _ = v.predict(&bb, 0).into_data(); t.elapsed() };
        eprintln!("{i}: fwd {:?} bwd {:?} grads {:?} clip {:?} opt {:?} | eval fwd {:?}", t1-t0, t2-t1, t3-t2, t4-t3, t5-t4, fwd_only);
        net = Some(n2);
    }
}
