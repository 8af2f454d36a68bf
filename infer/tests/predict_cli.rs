//! `zm-infer predict --inputs` end to end: the binary on LeRobot checkpoints rebuilt from the
//! committed parity fixtures must reproduce the PyTorch peer's `action` (expected.json) within
//! 1e-4, and a project checkpoint holding the same weights must give the same output, under
//! every ISA this CPU has (`ZM_ISA`).

use crate::common;

use std::path::Path;
use std::process::Command;

use burn::tensor::Device;
use zm_core::action::ActionRepr;
use zm_infer::Network;
use zm_infer::checkpoint::load_network;
use zm_model::checkpoint::{
    CheckpointMeta, FORMAT_VERSION, ImageSize, NetworkConfig, Normalization, save_act,
    save_diffusion,
};
use zm_model::fill::max_abs_diff;
use zm_model::lerobot::read_safetensors;

const TOLERANCE: f32 = 1e-4;

fn run_predict(
    isa: zm_sgemm::Isa,
    checkpoint: &Path,
    inputs: &Path,
    output: &Path,
) -> (Vec<usize>, Vec<f32>) {
    let status = Command::new(env!("CARGO_BIN_EXE_zm-infer"))
        .env(zm_sgemm::ISA_ENV, isa.name())
        .args(["predict", "--checkpoint"])
        .arg(checkpoint)
        .arg("--inputs")
        .arg(inputs)
        .arg("--output")
        .arg(output)
        .status()
        .expect("run zm-infer");
    assert!(status.success(), "zm-infer predict failed: {status}");
    let out = read_safetensors(output).expect("output file");
    let action = &out["action"];
    (action.shape.clone(), action.values.clone())
}

/// The same weights saved in the project's own format.
fn save_as_project(lerobot_dir: &Path, out: &Path) {
    let device = Device::flex();
    let loaded = load_network(lerobot_dir, &device).expect("import");
    let [height, width] = loaded.image_hw;
    let meta = |network| CheckpointMeta {
        format_version: FORMAT_VERSION,
        network,
        action_representation: ActionRepr::default(),
        normalization: Normalization::default(),
        image_size: ImageSize { height, width },
        metadata: Default::default(),
    };
    match &loaded.network {
        Network::Act(m) => save_act(out, &meta(NetworkConfig::Act(m.config().clone())), m),
        Network::Diffusion(m) => {
            save_diffusion(out, &meta(NetworkConfig::Diffusion(m.config().clone())), m)
        }
    }
    .expect("save project checkpoint");
}

fn check_fixture(name: &str, dp_horizon: Option<usize>, also_project: bool) {
    for isa in zm_sgemm::Isa::available() {
        check_fixture_on(isa, name, dp_horizon, also_project);
        zm_test_support::ran_isa(&format!("{name} matches the peer"), isa.name());
    }
}

fn check_fixture_on(isa: zm_sgemm::Isa, name: &str, dp_horizon: Option<usize>, also_project: bool) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint(name, &lerobot);
    let expected = common::expected(name);
    let inputs = tmp.path().join("in.safetensors");
    common::write_formula_inputs(&expected, dp_horizon, &inputs);

    let (shape, got) = run_predict(isa, &lerobot, &inputs, &tmp.path().join("out.safetensors"));
    let want = &expected.outputs["action"];
    assert_eq!(shape, want.shape, "{name}: action shape");
    let diff = max_abs_diff(&got, &want.values);
    eprintln!("{name}, {isa}: CLI on the LeRobot checkpoint, max-abs diff {diff:.3e}");
    assert!(diff <= TOLERANCE, "{name}, {isa}: {diff:e} > {TOLERANCE:e}");

    if !also_project {
        return;
    }
    let project = tmp.path().join("project");
    save_as_project(&lerobot, &project);
    let out2 = tmp.path().join("out2.safetensors");
    let (shape2, got2) = run_predict(isa, &project, &inputs, &out2);
    assert_eq!(shape2, shape);
    let diff2 = max_abs_diff(&got2, &want.values);
    eprintln!("{name}, {isa}: CLI on the project checkpoint, max-abs diff {diff2:.3e}");
    assert!(
        diff2 <= TOLERANCE,
        "{name}, {isa}: {diff2:e} > {TOLERANCE:e}"
    );
}

#[test]
fn act_small_cli_matches_the_peer() {
    check_fixture("act_small", None, true);
}

/// The ZeroMimic size (51.6 M parameters, two 256×456 images per sample, batch 2): the folded
/// fast trunk against the peer at full size (~10 s, a 200 MB temporary checkpoint).
#[test]
fn act_full_cli_matches_the_peer() {
    check_fixture("act_full", None, false);
}

#[test]
fn diffusion_small_cli_matches_the_peer() {
    check_fixture("diffusion_small", Some(16), true);
}

/// `--executed-only`: DP's `n_action_steps` (10) from step `n_obs_steps − 1` (0) of the horizon.
#[test]
fn diffusion_executed_steps_are_the_head_of_the_horizon() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint("diffusion_small", &lerobot);
    let expected = common::expected("diffusion_small");
    let inputs = tmp.path().join("in.safetensors");
    common::write_formula_inputs(&expected, Some(16), &inputs);
    let out = tmp.path().join("out.safetensors");
    let got = zm_infer::predict_file::predict_batch_file(
        &lerobot,
        &inputs,
        &out,
        0,
        true,
        &burn::tensor::Device::flex(),
    )
    .expect("predict");
    assert_eq!(got.shape, [2, 10, 6]);
    let want: Vec<f32> = expected.outputs["action"]
        .values
        .chunks(16 * 6)
        .flat_map(|b| b[..10 * 6].to_vec())
        .collect();
    assert!(max_abs_diff(&got.values, &want) <= TOLERANCE);
}

#[test]
fn missing_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint("act_small", &lerobot);
    let inputs = tmp.path().join("in.safetensors");
    zm_infer::batch_io::write_outputs(&inputs, &[("observation.state", vec![1, 6], vec![0.0; 6])])
        .expect("inputs");
    let out = Command::new(env!("CARGO_BIN_EXE_zm-infer"))
        .args(["predict", "--checkpoint"])
        .arg(&lerobot)
        .arg("--inputs")
        .arg(&inputs)
        .arg("--output")
        .arg(tmp.path().join("out.safetensors"))
        .output()
        .expect("run zm-infer");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("observation.images.current") && stderr.contains("missing"),
        "{stderr}"
    );
}

/// `--device` names a GPU backend: without the binary's feature that is a clear error, never a
/// silent run on the CPU.
#[cfg(not(feature = "wgpu"))]
#[test]
fn a_device_this_build_lacks_is_refused_by_name() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let lerobot = tmp.path().join("lerobot");
    common::lerobot_checkpoint("act_small", &lerobot);
    let inputs = tmp.path().join("in.safetensors");
    zm_infer::batch_io::write_outputs(&inputs, &[("observation.state", vec![1, 6], vec![0.0; 6])])
        .expect("inputs");
    for command in [&["predict", "--inputs"][..], &["bench", "--json"][..]] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_zm-infer"));
        cmd.arg(command[0])
            .args(["--checkpoint"])
            .arg(&lerobot)
            .args(["--device", "wgpu"]);
        if command[1] == "--inputs" {
            cmd.arg("--inputs")
                .arg(&inputs)
                .arg("--output")
                .arg(tmp.path().join("out.safetensors"));
        } else {
            cmd.arg(command[1]);
        }
        let out = cmd.output().expect("run zm-infer");
        assert!(
            !out.status.success(),
            "{command:?} ran without a wgpu backend"
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("without the `wgpu` feature"),
            "{command:?}: {stderr}"
        );
    }
}
