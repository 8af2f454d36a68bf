//! The LeRobot ACT importer refuses every incomplete or inconsistent checkpoint, naming the
//! keys: a missing key, an extra key, a wrong shape, a wrong stored buffer, a truncated file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use zm_model::act::position::sinusoid_1d;
use zm_model::lerobot::act::load_act;
use zm_model::lerobot::{LerobotImportError, RawTensor, read_safetensors};
use zm_test_support::parity::{self, KeyEntry};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/act_small")
}

fn recompute(entry: &KeyEntry) -> Option<Vec<f32>> {
    (entry.key == "model.vae_encoder_pos_enc").then(|| sinusoid_1d(entry.shape[1], entry.shape[2]))
}

/// A good checkpoint in a fresh directory, and its tensors.
fn checkpoint() -> (tempfile::TempDir, BTreeMap<String, RawTensor>) {
    let dir = tempfile::tempdir().unwrap();
    parity::write_lerobot_checkpoint(&fixture(), dir.path(), &recompute).unwrap();
    let tensors = read_safetensors(&dir.path().join("model.safetensors")).unwrap();
    (dir, tensors)
}

fn write(dir: &Path, tensors: &BTreeMap<String, RawTensor>) {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, t)| {
            (
                k.clone(),
                t.shape.clone(),
                t.values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views = bytes.iter().map(|(k, shape, b)| {
        (
            k.clone(),
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
                .unwrap(),
        )
    });
    safetensors::serialize_to_file(views, None, &dir.join("model.safetensors")).unwrap();
}

fn import_err(dir: &Path) -> LerobotImportError {
    load_act(dir, &Device::flex()).expect_err("import should fail")
}

#[test]
fn the_unmodified_checkpoint_imports() {
    let (dir, tensors) = checkpoint();
    write(dir.path(), &tensors);
    let imported = load_act(dir.path(), &Device::flex()).unwrap();
    assert_eq!(imported.config, zm_model::act::ActConfig::small());
}

#[test]
fn a_missing_key_is_named() {
    let (dir, mut tensors) = checkpoint();
    tensors.remove("model.encoder.layers.1.linear2.bias");
    tensors.remove("model.decoder.layers.0.multihead_attn.in_proj_weight");
    write(dir.path(), &tensors);
    let LerobotImportError::MissingParameters(missing) = import_err(dir.path()) else {
        panic!()
    };
    let want = [
        "decoder.layers.0.multihead_attn.k_proj.weight",
        "decoder.layers.0.multihead_attn.q_proj.weight",
        "decoder.layers.0.multihead_attn.v_proj.weight",
        "encoder.layers.1.ff.linear2.bias",
    ];
    assert_eq!(missing, want);
}

#[test]
fn an_extra_key_is_named() {
    let (dir, mut tensors) = checkpoint();
    let extra = RawTensor {
        shape: vec![4],
        values: vec![0.0; 4],
    };
    tensors.insert("model.encoder.layers.9.norm1.weight".into(), extra.clone());
    tensors.insert("optimizer.state".into(), extra);
    write(dir.path(), &tensors);
    let LerobotImportError::UnusedKeys(unused) = import_err(dir.path()) else {
        panic!()
    };
    assert_eq!(
        unused,
        ["model.encoder.layers.9.norm1.weight", "optimizer.state"]
    );
}

#[test]
fn a_wrong_shape_is_named() {
    let (dir, mut tensors) = checkpoint();
    tensors.insert(
        "model.action_head.bias".into(),
        RawTensor {
            shape: vec![7],
            values: vec![0.0; 7],
        },
    );
    write(dir.path(), &tensors);
    let LerobotImportError::ShapeMismatch(errors) = import_err(dir.path()) else {
        panic!()
    };
    assert!(
        errors.len() == 1 && errors[0].contains("action_head.bias"),
        "{errors:?}"
    );
}

#[test]
fn a_wrong_stored_buffer_is_refused() {
    let (dir, mut tensors) = checkpoint();
    let pos = tensors.get_mut("model.vae_encoder_pos_enc").unwrap();
    pos.values[5] += 0.01;
    write(dir.path(), &tensors);
    assert!(matches!(
        import_err(dir.path()),
        LerobotImportError::BufferMismatch { .. }
    ));
}

#[test]
fn a_truncated_file_is_refused() {
    let (dir, _) = checkpoint();
    let path = dir.path().join("model.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
    assert!(matches!(
        import_err(dir.path()),
        LerobotImportError::Safetensors { .. }
    ));
}
