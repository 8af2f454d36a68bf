//! ImageNet-pretrained ResNet-18 trunk weights, from the files people download:
//! - torchvision's `resnet18-f37072fd.pth`, a zip + pickle `state_dict`, read by burn-store's
//!   PyTorch reader;
//! - timm / Hugging Face `model.safetensors` (torchvision's key names).
//!
//! Keys are mapped by name ([`keys`]). A frozen-BatchNorm trunk (ACT) takes the BatchNorm
//! weight, bias and running statistics. A GroupNorm trunk (Diffusion Policy) takes the
//! convolution weights only: ImageNet's BatchNorm statistics describe activations a GroupNorm
//! never sees, so its affine stays at its initialization (LeRobot itself refuses pretrained
//! weights with `use_group_norm`). The load is all or nothing, and a missing, extra,
//! wrong-shaped or non-finite tensor is an error that lists every such key.
//!
//! [`WeightsSource`] (file name, format, SHA-256) is what a checkpoint records of where its
//! trunk started.

pub mod error;
mod export;
pub mod keys;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use burn_store::ModuleSnapshot;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub use error::TrunkWeightsError;
pub use export::write_safetensors;
use keys::KeyRole;

use crate::lerobot::{MappedTensor, RawTensor, apply_tensors, dtype_to_f32};
use crate::resnet::{Norm2d, NormKind, ResNet18};

/// The container a weights file came in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightsFormat {
    /// `torch.save(state_dict)`: zip + pickle (or the legacy pickle container).
    PytorchPickle,
    /// A safetensors file.
    Safetensors,
}

/// Where a trunk's starting weights came from, as checkpoints record it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WeightsSource {
    /// The file's name (without its folder: the same weights live in different places).
    pub file: String,
    /// Its container.
    pub format: WeightsFormat,
    /// SHA-256 of the file's bytes, lowercase hex.
    pub sha256: String,
}

/// One stored tensor: its shape, and its values when it holds floating-point numbers.
#[derive(Debug, Clone)]
struct StoredTensor {
    shape: Vec<usize>,
    /// `None` for an integer or boolean tensor (`num_batches_tracked`).
    values: Option<Vec<f32>>,
}

/// The tensors of a ResNet-18 weights file, read and converted to f32.
#[derive(Debug, Clone)]
pub struct TrunkWeights {
    path: PathBuf,
    /// File name, format and hash.
    pub source: WeightsSource,
    tensors: BTreeMap<String, StoredTensor>,
}

/// What a load did besides filling every trunk parameter.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrunkLoad {
    /// Trunk parameters filled from the file.
    pub loaded: usize,
    /// BatchNorm tensors a GroupNorm trunk left unused.
    pub norm_tensors_unused: usize,
    /// Keys of a full ResNet-18 file that no trunk uses (`fc.*`, `num_batches_tracked`).
    pub ignored: Vec<String>,
}

impl std::fmt::Display for TrunkLoad {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} trunk tensors loaded", self.loaded)?;
        if self.norm_tensors_unused > 0 {
            write!(
                f,
                "; the trunk uses GroupNorm, so its convolution weights were loaded and the file's {} BatchNorm tensors were not",
                self.norm_tensors_unused
            )?;
        }
        if !self.ignored.is_empty() {
            write!(
                f,
                "; {} keys no trunk uses were skipped (the classifier `fc`, BatchNorm batch counters)",
                self.ignored.len()
            )?;
        }
        Ok(())
    }
}

impl TrunkWeights {
    /// Read a `.pth` or safetensors file (told apart by their first bytes, not the name).
    pub fn read(path: &Path) -> Result<Self, TrunkWeightsError> {
        let bytes = std::fs::read(path).map_err(|source| TrunkWeightsError::Io {
            path: path.to_owned(),
            source,
        })?;
        let sha256 = hex(&Sha256::digest(&bytes));
        let format = if is_pytorch_pickle(&bytes) {
            WeightsFormat::PytorchPickle
        } else {
            WeightsFormat::Safetensors
        };
        let tensors = match format {
            WeightsFormat::PytorchPickle => read_pytorch(path)?,
            WeightsFormat::Safetensors => read_safetensors(path, &bytes)?,
        };
        let file = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            path: path.to_owned(),
            source: WeightsSource {
                file,
                format,
                sha256,
            },
            tensors: strip_wrapper(tensors),
        })
    }

    /// `trunk` with every parameter taken from the file (see the module doc for GroupNorm).
    pub fn load_into(&self, trunk: ResNet18) -> Result<(ResNet18, TrunkLoad), TrunkWeightsError> {
        let norm = match trunk.bn1 {
            Norm2d::Frozen(_) => NormKind::FrozenBatchNorm,
            Norm2d::Group(_) => NormKind::GroupNorm,
        };
        let expected: BTreeMap<String, Vec<usize>> = trunk
            .collect(None, None, true)
            .into_iter()
            // A GroupNorm trunk's own affine is not in the file (module doc).
            .filter(|t| !(norm == NormKind::GroupNorm && is_group_norm_path(&t.name)))
            .map(|t| (t.name.clone(), t.shape.to_vec()))
            .collect();
        let mut report = TrunkLoad {
            loaded: 0,
            norm_tensors_unused: 0,
            ignored: Vec::new(),
        };
        let (mut extra, mut wrong_shape, mut bad_values) = (Vec::new(), Vec::new(), Vec::new());
        let mut mapped = Vec::new();
        // Keys present in the file, fit or not: a wrong-shaped key is not also "missing".
        let mut present = BTreeSet::new();
        for (key, stored) in &self.tensors {
            let path = match keys::role(key, norm) {
                KeyRole::Parameter(path) => path,
                KeyRole::NormOnGroupNormTrunk => {
                    report.norm_tensors_unused += 1;
                    continue;
                }
                KeyRole::Unused(_) => {
                    report.ignored.push(key.clone());
                    continue;
                }
                KeyRole::Unknown => {
                    extra.push(key.clone());
                    continue;
                }
            };
            let Some(shape) = expected.get(&path) else {
                extra.push(key.clone());
                continue;
            };
            present.insert(path.clone());
            if *shape != stored.shape {
                wrong_shape.push(format!("{key}: {:?}, trunk {shape:?}", stored.shape));
                continue;
            }
            let Some(values) = stored
                .values
                .as_ref()
                .filter(|v| v.iter().all(|x| x.is_finite()))
            else {
                bad_values.push(key.clone());
                continue;
            };
            mapped.push(MappedTensor {
                path,
                source_key: key.clone(),
                data: RawTensor {
                    shape: stored.shape.clone(),
                    values: values.clone(),
                }
                .into_data(),
            });
        }
        let missing: Vec<String> = expected
            .keys()
            .filter(|p| !present.contains(*p))
            .map(|p| keys::torchvision_key(p))
            .collect();
        let fits = [&missing, &extra, &wrong_shape, &bad_values]
            .iter()
            .all(|list| list.is_empty());
        if !fits {
            return Err(TrunkWeightsError::Keys {
                path: self.path.clone(),
                missing,
                extra,
                wrong_shape,
                bad_values,
            });
        }
        report.loaded = mapped.len();
        // GroupNorm's own parameters are absent from `mapped` by design; the all-or-nothing
        // apply must not count them as missing, so they go back in unchanged.
        let kept = if norm == NormKind::GroupNorm {
            group_norm_tensors(&trunk)
        } else {
            Vec::new()
        };
        mapped.extend(kept);
        let trunk = apply_tensors(trunk, mapped).map_err(|e| TrunkWeightsError::Apply {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        Ok((trunk, report))
    }
}

/// GroupNorm's affine parameters are `gamma` and `beta` in burn.
fn is_group_norm_path(path: &str) -> bool {
    path.ends_with(".gamma") || path.ends_with(".beta")
}

/// The trunk's current GroupNorm parameters, to apply back as they are.
fn group_norm_tensors(trunk: &ResNet18) -> Vec<MappedTensor> {
    trunk
        .collect(None, None, true)
        .into_iter()
        .filter(|t| is_group_norm_path(&t.name))
        .filter_map(|t| {
            let data = burn_store::bridge::to_data(&t).ok()?;
            Some(MappedTensor {
                path: t.name.clone(),
                source_key: t.name.clone(),
                data,
            })
        })
        .collect()
}

/// A zip archive (`torch.save` since PyTorch 1.6) or a pickle stream (the legacy container
/// starts with pickle's protocol opcode `0x80`).
fn is_pytorch_pickle(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04") || bytes.first() == Some(&0x80)
}

fn read_pytorch(path: &Path) -> Result<BTreeMap<String, StoredTensor>, TrunkWeightsError> {
    use burn_store::pytorch_reader::{DType, PytorchReader};
    let format_err = |message: String| TrunkWeightsError::Format {
        path: path.to_owned(),
        message,
    };
    // From the path, not the bytes already read: a container's tensor data lives outside its
    // pickle, and the reader reaches it through the file.
    let reader = PytorchReader::new(path)
        .map_err(|e| format_err(format!("not a readable PyTorch file: {e}")))?;
    let mut out = BTreeMap::new();
    for (key, tensor) in reader.into_tensors() {
        let dtype = match tensor.dtype() {
            DType::F32 => Some(safetensors::Dtype::F32),
            DType::F64 => Some(safetensors::Dtype::F64),
            DType::F16 => Some(safetensors::Dtype::F16),
            DType::BF16 => Some(safetensors::Dtype::BF16),
            _ => None,
        };
        let values = match dtype {
            Some(dtype) => {
                let data = tensor.read().map_err(|e| format_err(e.to_string()))?;
                Some(native_floats(&key, dtype, &data).map_err(format_err)?)
            }
            None => None,
        };
        let shape = tensor.shape().to_vec();
        out.insert(key, StoredTensor { shape, values });
    }
    Ok(out)
}

/// The reader hands out native-endian bytes; the conversion reads little-endian, which both
/// targets this project builds for (x86-64, aarch64) are.
fn native_floats(key: &str, dtype: safetensors::Dtype, data: &[u8]) -> Result<Vec<f32>, String> {
    const _: () = assert!(cfg!(target_endian = "little"));
    dtype_to_f32(key, dtype, data).map_err(|e| e.to_string())
}

fn read_safetensors(
    path: &Path,
    bytes: &[u8],
) -> Result<BTreeMap<String, StoredTensor>, TrunkWeightsError> {
    let format_err = |message: String| TrunkWeightsError::Format {
        path: path.to_owned(),
        message,
    };
    let file = safetensors::SafeTensors::deserialize(bytes).map_err(|e| {
        format_err(format!(
            "neither a PyTorch .pth (zip or pickle) nor a safetensors file: {e}"
        ))
    })?;
    let mut out = BTreeMap::new();
    for (key, view) in file.iter() {
        use safetensors::Dtype;
        let values = match view.dtype() {
            d @ (Dtype::F32 | Dtype::F64 | Dtype::F16 | Dtype::BF16) => {
                Some(dtype_to_f32(key, d, view.data()).map_err(|e| format_err(e.to_string()))?)
            }
            _ => None,
        };
        out.insert(
            key.to_owned(),
            StoredTensor {
                shape: view.shape().to_vec(),
                values,
            },
        );
    }
    Ok(out)
}

/// Training checkpoints often wrap the state dict (`{"state_dict": …}` or `{"model": …}`);
/// the reader flattens that into a common key prefix, which is dropped here.
fn strip_wrapper(tensors: BTreeMap<String, StoredTensor>) -> BTreeMap<String, StoredTensor> {
    for prefix in ["state_dict.", "model."] {
        if !tensors.is_empty() && tensors.keys().all(|k| k.starts_with(prefix)) {
            return tensors
                .into_iter()
                .map(|(k, v)| (k[prefix.len()..].to_owned(), v))
                .collect();
        }
    }
    tensors
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
