//! `--backbone-weights`: the trunk starts from the file, the checkpoints record it, a resumed
//! run keeps the record and refuses another file, and a file that does not fit stops the run
//! before anything is built.

use std::path::Path;

use burn::tensor::Device;
use zm_model::checkpoint::Network;
use zm_model::pretrained::{TrunkWeights, write_safetensors};
use zm_model::resnet::{NormKind, ResNet18, ResNetConfig};

use super::common::*;
use super::{dataset, fails_with, train_args};

fn conv1(trunk: &ResNet18) -> Vec<f32> {
    trunk
        .conv1
        .weight
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()
}

fn checkpoint_trunk(dir: &Path) -> (ResNet18, serde_json::Value) {
    let ckpt = zm_model::checkpoint::load(dir, &Device::flex()).unwrap();
    let recorded = ckpt.meta.metadata["backbone_weights"].clone();
    match ckpt.network {
        Network::Act(act) => (act.backbone, recorded),
        Network::Diffusion(_) => panic!("an ACT checkpoint"),
    }
}

#[test]
fn backbone_weights_start_the_trunk_and_are_recorded() {
    let root = tempfile::tempdir().unwrap();
    let data = dataset(root.path(), &TinySpec::default());
    let config = write_tiny_config(root.path(), "");
    let config = config.to_str().unwrap();
    let device = Device::flex();
    device.seed(11);
    let source = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
    let weights = root.path().join("resnet18.safetensors");
    write_safetensors(&source, &weights).unwrap();
    let sha256 = TrunkWeights::read(&weights).unwrap().source.sha256;

    let out = root.path().join("out");
    let mut args = train_args(&data, out.to_str().unwrap(), config, "act");
    args.extend([
        "--backbone-weights",
        weights.to_str().unwrap(),
        "--max-steps",
        "1",
    ]);
    let first = run(&args);
    assert!(first.status.success(), "{}", stderr(&first));
    assert!(
        stderr(&first).contains("backbone: resnet18.safetensors"),
        "{}",
        stderr(&first)
    );
    let (trunk, recorded) = checkpoint_trunk(&out.join("checkpoints/last"));
    // The tiny config freezes the trunk, so it still holds the file's weights.
    assert_eq!(conv1(&trunk), conv1(&source));
    assert_eq!(recorded["file"], "resnet18.safetensors");
    assert_eq!(recorded["format"], "safetensors");
    assert_eq!(recorded["sha256"], sha256.as_str());

    // Resumed: the record carries on into the new checkpoints, and another file is refused.
    let mut resume = train_args(&data, out.to_str().unwrap(), config, "act");
    resume.push("--resume");
    let resumed = run(&resume);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert_eq!(checkpoint_trunk(&out.join("checkpoints/last")).1, recorded);
    let other = root.path().join("other.safetensors");
    std::fs::copy(&weights, &other).unwrap();
    resume.extend(["--backbone-weights", other.to_str().unwrap()]);
    fails_with(&resume, "--backbone-weights cannot change");

    // A file that is not ResNet-18 weights fails in one line that names it.
    let bad = root.path().join("bad.pth");
    std::fs::write(&bad, b"PK\x03\x04 not a checkpoint").unwrap();
    let fresh = root.path().join("fresh");
    let mut args = train_args(&data, fresh.to_str().unwrap(), config, "act");
    args.extend(["--backbone-weights", bad.to_str().unwrap()]);
    fails_with(&args, "bad.pth");
}
