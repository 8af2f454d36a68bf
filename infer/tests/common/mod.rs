//! Shared test helpers: LeRobot checkpoints rebuilt from the committed parity fixtures
//! (`model/tests/fixtures/*`, the fill formula of `zm_model::fill`), and their formula inputs.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use zm_infer::batch_io::write_outputs;
use zm_model::act::position::sinusoid_1d;
use zm_model::diffusion::rgb_encoder::resnet18_feature_hw;
use zm_model::diffusion::spatial_softmax::pos_grid_values;
use zm_model::fill::{noise_values, signed_values, unit_values};
use zm_model::lerobot::diffusion::parse_diffusion_config;
use zm_test_support::parity::{self, Expected, KeyEntry, write_lerobot_checkpoint};

/// `model/tests/fixtures/<name>`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../model/tests/fixtures")
        .join(name)
}

/// Write the LeRobot checkpoint of fixture `name` into `out`.
pub fn lerobot_checkpoint(name: &str, out: &Path) {
    let fx = fixture(name);
    if name.starts_with("act") {
        let recompute = |e: &KeyEntry| match (e.key.as_str(), &e.shape[..]) {
            ("model.vae_encoder_pos_enc", &[1, n, d]) => Some(sinusoid_1d(n, d)),
            _ => None,
        };
        write_lerobot_checkpoint(&fx, out, &recompute).expect("ACT checkpoint");
    } else {
        let text = std::fs::read_to_string(fx.join("config.json")).expect("config.json");
        let config = parse_diffusion_config(&text, &fx.join("config.json"))
            .expect("DP config")
            .config;
        let [h, w] = resnet18_feature_hw(config.encoder_input_hw());
        let grid = pos_grid_values(h, w);
        let recompute = |e: &KeyEntry| e.key.ends_with("pos_grid").then(|| grid.clone());
        write_lerobot_checkpoint(&fx, out, &recompute).expect("DP checkpoint");
    }
}

/// The fixture's `expected.json`.
pub fn expected(name: &str) -> Expected {
    parity::read_expected(&fixture(name)).expect("expected.json")
}

/// `(batch, H, W)` of the fixture's inputs.
pub fn input_size(expected: &Expected) -> (usize, usize, usize) {
    let b = expected.meta["batch"].as_u64().expect("meta.batch") as usize;
    let hw = &expected.meta["image_hw"];
    let h = hw[0].as_u64().expect("image_hw") as usize;
    let w = hw[1].as_u64().expect("image_hw") as usize;
    (b, h, w)
}

/// The formula inputs of the fixture as a LeRobot batch file (`observation.state`,
/// `observation.images.{current,goal}`, and for DP `noise` of `[B, horizon, 6]`).
pub fn write_formula_inputs(expected: &Expected, dp_horizon: Option<usize>, path: &Path) {
    let (b, h, w) = input_size(expected);
    let image = |key: &str| unit_values(key, b * 3 * h * w);
    let mut tensors = vec![
        (
            "observation.state",
            vec![b, 6],
            signed_values("input.observation.state", b * 6),
        ),
        (
            "observation.images.current",
            vec![b, 3, h, w],
            image("input.observation.images.current"),
        ),
        (
            "observation.images.goal",
            vec![b, 3, h, w],
            image("input.observation.images.goal"),
        ),
    ];
    if let Some(t) = dp_horizon {
        tensors.push((
            "noise",
            vec![b, t, 6],
            noise_values("input.noise", b * t * 6),
        ));
    }
    write_outputs(path, &tensors).expect("inputs file");
}
