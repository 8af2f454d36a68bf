//! The folded channels-last trunk reproduces burn's ResNet-18 and ACT forward (parity-fixture
//! weights: non-trivial frozen batch-norm statistics), and is the path `Network` runs.

use crate::common;

use burn::tensor::{Device, Tensor, TensorData};
use zm_infer::Network;
use zm_infer::checkpoint::load_network;
use zm_infer::fast::conv::Nhwc;
use zm_infer::fast::trunk::FastResNet;
use zm_model::act::ActObservation;
use zm_model::fill::{max_abs_diff, unit_values};

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

#[test]
fn folded_trunk_and_act_match_burn() {
    let tmp = tempfile::tempdir().unwrap();
    common::lerobot_checkpoint("act_small", tmp.path());
    zm_sgemm::on_each_isa(|isa| {
        folded_trunk_and_act_match_burn_on(isa, tmp.path());
        zm_test_support::ran_isa("folded_trunk_and_act_match_burn", isa.name());
    });
}

fn folded_trunk_and_act_match_burn_on(isa: zm_sgemm::Isa, checkpoint: &std::path::Path) {
    let device = Device::flex();
    let Network::Act(net) = load_network(checkpoint, &device).unwrap().network else {
        panic!("ACT expected");
    };
    // Under scalar the folded trunk runs on the `gemm` crate, and the transformer on burn.
    assert!(net.is_fast(), "{isa}: not the folded trunk");
    assert_eq!(
        net.has_fast_transformer(),
        isa != zm_sgemm::Isa::Scalar,
        "{isa}: the packed transformer"
    );
    // An odd size exercises the padding and rounding of every stride-2 stage.
    let (b, h, w) = (2, 77, 130);
    let pixels = unit_values("fast.images", b * 2 * 3 * h * w);
    let images = Tensor::<5>::from_data(TensorData::new(pixels.clone(), [b, 2, 3, h, w]), &device);

    // Dirty this thread's buffer pool with another size first: reused buffers must be
    // fully overwritten (stale padding once slipped through).
    let other = Tensor::<5>::from_data(
        TensorData::new(
            unit_values("fast.other", 2 * 3 * 64 * 96),
            [1, 2, 3, 64, 96],
        ),
        &device,
    );
    let zero_state = || Some(Tensor::<2>::zeros([1, 6], &device));
    net.forward_inference(other.clone(), zero_state()).unwrap();
    let flat = images.clone().reshape([b * 2, 3, h, w]);
    let want = values(
        net.model()
            .backbone
            .forward(flat.clone())
            .permute([0, 2, 3, 1]),
    );
    let trunk = FastResNet::new(&net.model().backbone).unwrap();
    let got = trunk.forward(&Nhwc::from_nchw(&pixels, b * 2, 3, h, w));
    assert_eq!((got.h, got.w, got.c), (3, 5, 512));
    let d_trunk = max_abs_diff(&got.data, &want);
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    eprintln!("{isa}: layer4: max-abs {d_trunk:.2e} (max |x| {scale:.2})");
    assert!(d_trunk <= 1e-4 * scale.max(1.0), "{d_trunk}");

    let state = Tensor::<2>::from_data(
        TensorData::new(
            (0..b * 6).map(|i| 0.1 * i as f32 - 0.5).collect::<Vec<_>>(),
            [b, 6],
        ),
        &device,
    );
    let want = values(net.model().forward_inference(ActObservation {
        state: Some(state.clone()),
        images: images.clone(),
    }));
    let got = values(
        net.forward_inference(images.clone(), Some(state.clone()))
            .unwrap(),
    );
    let d_act = max_abs_diff(&got, &want);
    // Again after other calls: the same answer (no state carried between calls).
    net.forward_inference(other, zero_state()).unwrap();
    let again = values(net.forward_inference(images, Some(state)).unwrap());
    assert_eq!(again, got);
    eprintln!("{isa}: ACT actions: max-abs {d_act:.2e}");
    assert!(d_act <= 1e-5, "{d_act}");
}
