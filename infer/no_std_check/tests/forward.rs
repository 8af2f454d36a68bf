//! The no_std core runs (the test harness itself uses std; the library does not).

use burn::tensor::Device;
use zm_infer_no_std_check::decode::{Pose, decode_rel_t_rel_o};
use zm_infer_no_std_check::net::run_once;

#[test]
fn forward_and_decode_run() {
    let chunk = run_once(&Device::flex());
    assert_eq!(chunk.len(), 4 * 6);
    assert!(chunk.iter().all(|v| v.is_finite()));
    let current = Pose {
        position: [0.1, 0.2, 0.5],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };
    let p = decode_rel_t_rel_o(
        &current,
        &[0.01, 0.0, 0.0, 0.0, 0.0, core::f64::consts::FRAC_PI_2],
    );
    assert!((p.position[0] - 0.11).abs() < 1e-12);
    assert!((p.rotation[2] - core::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
}
