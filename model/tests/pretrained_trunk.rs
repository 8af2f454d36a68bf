//! ResNet-18 trunk weights from torchvision `.pth` and safetensors files.
//!
//! The parity test runs the PyTorch peer's venv (`../shared/ref/setup.sh`) on
//! `tests/pretrained/make_resnet18_fixture.py`, which saves a randomly initialised torchvision
//! `resnet18()` both ways and records its layer4 output; ours must match it to ≤ 1e-4. Without
//! the venv it skips, and says so; `ZM_REF_VENV` set to a venv that cannot run it is a failure.
//! The error tests write their own files and always run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use burn::tensor::{Device, Tensor, TensorData};
use zm_model::pretrained::{TrunkWeights, TrunkWeightsError, WeightsFormat, write_safetensors};
use zm_model::resnet::{Norm2d, NormKind, ResNet18, ResNetConfig};

const TOLERANCE: f32 = 1e-4;

/// The fixture image: `((31c + 17y + 7x) mod 23 − 11) / 8`, as the script makes it.
fn fixed_image(shape: [usize; 4], device: &Device) -> Tensor<4> {
    let [b, c, h, w] = shape;
    let mut values = Vec::with_capacity(b * c * h * w);
    for _ in 0..b {
        for cc in 0..c {
            for y in 0..h {
                for x in 0..w {
                    values.push(((31 * cc + 17 * y + 7 * x) % 23) as f32 / 8.0 - 11.0 / 8.0);
                }
            }
        }
    }
    Tensor::from_data(TensorData::new(values, shape), device)
}

struct Fixture {
    dir: PathBuf,
    image_shape: [usize; 4],
    layer4_shape: Vec<usize>,
    layer4: Vec<f32>,
    sha256: BTreeMap<String, String>,
}

/// The torchvision fixture, made once per test binary; `None` (and a recorded skip) without
/// the venv.
fn fixture(test: &str) -> Option<&'static Fixture> {
    static FIXTURE: OnceLock<Result<Fixture, String>> = OnceLock::new();
    let made = FIXTURE.get_or_init(|| {
        let python = zm_test_support::ref_venv::python("torch, torchvision, safetensors")?;
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("resnet18-fixture");
        let script =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pretrained/make_resnet18_fixture.py");
        let out = Command::new(&python)
            .arg(&script)
            .arg(&dir)
            .output()
            .map_err(|e| format!("{}: {e}", python.display()))?;
        assert!(
            out.status.success(),
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        let text = std::fs::read_to_string(dir.join("expected.json")).expect("expected.json");
        let v: serde_json::Value = serde_json::from_str(&text).expect("expected.json is JSON");
        let usizes = |k: &str| -> Vec<usize> {
            serde_json::from_value(v[k].clone()).expect("a shape in expected.json")
        };
        let shape = usizes("image_shape");
        Ok(Fixture {
            image_shape: [shape[0], shape[1], shape[2], shape[3]],
            layer4_shape: usizes("layer4_shape"),
            layer4: serde_json::from_value(v["layer4"].clone()).expect("layer4 values"),
            sha256: serde_json::from_value(v["sha256"].clone()).expect("sha256 map"),
            dir,
        })
    });
    match made {
        Ok(f) => Some(f),
        Err(why) if std::env::var_os("ZM_REF_VENV").is_some() => {
            panic!("ZM_REF_VENV is set, but: {why}")
        }
        Err(why) => {
            zm_test_support::skip(test, why);
            None
        }
    }
}

fn torchvision_parity(test: &str, file: &str, format: WeightsFormat) {
    let Some(fx) = fixture(test) else { return };
    let device = Device::flex();
    let weights = TrunkWeights::read(&fx.dir.join(file)).expect("the fixture reads");
    assert_eq!(weights.source.format, format);
    assert_eq!(weights.source.file, file);
    assert_eq!(weights.source.sha256, fx.sha256[file], "SHA-256 of {file}");
    let trunk = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
    let (trunk, report) = weights.load_into(trunk).expect("torchvision's keys fit");
    assert_eq!(report.loaded, 20 + 20 * 4, "{report}");
    assert_eq!(report.norm_tensors_unused, 0);
    let out = trunk.forward(fixed_image(fx.image_shape, &device));
    assert_eq!(out.dims().to_vec(), fx.layer4_shape);
    let ours = out.into_data().try_to_vec::<f32>().unwrap();
    let max_abs = ours
        .iter()
        .zip(&fx.layer4)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    let scale = fx.layer4.iter().map(|v| v.abs()).fold(0.0, f32::max);
    println!(
        "trunk parity ({file}): max-abs {max_abs:.2e} over {} layer4 values (largest |value| {scale:.2}); {report}",
        ours.len()
    );
    assert!(max_abs <= TOLERANCE, "max-abs {max_abs} > {TOLERANCE}");
}

#[test]
fn trunk_weights_from_torchvision_pth_match_torchvision() {
    torchvision_parity(
        "trunk_weights_from_torchvision_pth_match_torchvision",
        "resnet18.pth",
        WeightsFormat::PytorchPickle,
    );
}

#[test]
fn trunk_weights_from_safetensors_match_torchvision() {
    torchvision_parity(
        "trunk_weights_from_safetensors_match_torchvision",
        "model.safetensors",
        WeightsFormat::Safetensors,
    );
}

/// A trunk as torchvision names it ([`write_safetensors`]), with the classifier a full
/// ResNet-18 file carries, then edited by `edit`.
fn write_torchvision_file(
    trunk: &ResNet18,
    path: &Path,
    edit: impl Fn(&mut BTreeMap<String, (Vec<usize>, Vec<f32>)>),
) {
    write_safetensors(trunk, path).unwrap();
    let bytes = std::fs::read(path).unwrap();
    let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)> = file
        .iter()
        .map(|(k, view)| {
            let values = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (k.to_owned(), (view.shape().to_vec(), values))
        })
        .collect();
    tensors.insert("fc.weight".into(), (vec![1000, 512], vec![0.0; 512_000]));
    tensors.insert("fc.bias".into(), (vec![1000], vec![0.0; 1000]));
    edit(&mut tensors);
    let raw: BTreeMap<String, (Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(k, (shape, values))| {
            (
                k,
                (shape, values.iter().flat_map(|v| v.to_le_bytes()).collect()),
            )
        })
        .collect();
    let views = raw.iter().map(|(k, (shape, bytes))| {
        let view =
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .unwrap();
        (k.clone(), view)
    });
    safetensors::serialize_to_file(views, None, path).unwrap();
}

fn max_abs(a: Tensor<4>, b: Tensor<4>) -> f32 {
    (a - b).abs().max().into_scalar()
}

#[test]
fn a_written_trunk_loads_back_into_another() {
    let device = Device::flex();
    device.seed(1);
    let source = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    // Wrapped as a training checkpoint would be, to check the wrapper is dropped.
    write_torchvision_file(&source, &path, |t| {
        *t = std::mem::take(t)
            .into_iter()
            .map(|(k, v)| (format!("state_dict.{k}"), v))
            .collect();
    });
    device.seed(2);
    let fresh = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
    let image = fixed_image([1, 3, 32, 32], &device);
    assert!(max_abs(fresh.forward(image.clone()), source.forward(image.clone())) > 1e-3);
    let (loaded, report) = TrunkWeights::read(&path).unwrap().load_into(fresh).unwrap();
    assert_eq!(report.ignored, vec!["fc.bias", "fc.weight"]);
    assert_eq!(
        max_abs(loaded.forward(image.clone()), source.forward(image)),
        0.0
    );
}

#[test]
fn a_group_norm_trunk_takes_the_convolutions_only() {
    let device = Device::flex();
    device.seed(3);
    let source = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("resnet18.safetensors");
    write_torchvision_file(&source, &path, |_| {});
    let trunk = ResNetConfig::new(NormKind::GroupNorm).init(&device);
    let (trunk, report) = TrunkWeights::read(&path).unwrap().load_into(trunk).unwrap();
    assert_eq!(
        (report.loaded, report.norm_tensors_unused),
        (20, 80),
        "{report}"
    );
    assert!(report.to_string().contains("GroupNorm"), "{report}");
    let weight = |t: &ResNet18| {
        t.layer3[0]
            .conv1
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(weight(&trunk), weight(&source));
    let Norm2d::Group(gn) = &trunk.layer3[0].bn1 else {
        panic!("a GroupNorm trunk")
    };
    let gamma = gn
        .gamma
        .as_ref()
        .unwrap()
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(
        gamma.iter().all(|&g| g == 1.0),
        "GroupNorm's affine stays initialized"
    );
}

#[test]
fn a_file_that_does_not_fit_lists_every_bad_key() {
    let device = Device::flex();
    let source = ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.safetensors");
    write_torchvision_file(&source, &path, |t| {
        t.remove("layer2.1.conv2.weight");
        t.remove("layer4.0.downsample.1.running_var");
        t.insert("layer5.0.conv1.weight".into(), (vec![1], vec![0.0]));
        t.insert("head.weight".into(), (vec![1], vec![0.0]));
        t.get_mut("layer1.0.conv1.weight").unwrap().0 = vec![64, 64, 9, 1];
        t.get_mut("bn1.running_mean").unwrap().1[5] = f32::NAN;
    });
    let err = TrunkWeights::read(&path)
        .unwrap()
        .load_into(ResNetConfig::new(NormKind::FrozenBatchNorm).init(&device))
        .unwrap_err();
    let TrunkWeightsError::Keys {
        missing,
        extra,
        wrong_shape,
        bad_values,
        ..
    } = &err
    else {
        panic!("a key error, got {err}")
    };
    assert_eq!(
        missing,
        &["layer2.1.conv2.weight", "layer4.0.downsample.1.running_var"]
    );
    assert_eq!(extra, &["head.weight", "layer5.0.conv1.weight"]);
    assert_eq!(wrong_shape.len(), 1, "{err}");
    assert!(
        wrong_shape[0].starts_with("layer1.0.conv1.weight: [64, 64, 9, 1]"),
        "{err}"
    );
    assert_eq!(bad_values, &["bn1.running_mean"]);
    let message = err.to_string();
    assert!(
        message.contains("bad.safetensors") && message.contains("2 missing keys"),
        "{message}"
    );
}

#[test]
fn a_file_of_neither_format_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("weights.bin");
    std::fs::write(&path, b"not weights at all").unwrap();
    let err = TrunkWeights::read(&path).unwrap_err();
    assert!(matches!(err, TrunkWeightsError::Format { .. }), "{err}");
    assert!(err.to_string().contains("weights.bin"), "{err}");
    let zip = dir.path().join("broken.pth");
    std::fs::write(&zip, b"PK\x03\x04 truncated").unwrap();
    let err = TrunkWeights::read(&zip).unwrap_err();
    assert!(err.to_string().contains("broken.pth"), "{err}");
}
