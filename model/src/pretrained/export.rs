//! A frozen-BatchNorm trunk written back out under torchvision's key names, as a safetensors
//! file that [`super::TrunkWeights::read`] (or torchvision's `load_state_dict` on a ResNet-18
//! without its `fc`) takes.

use std::path::Path;

use burn_store::ModuleSnapshot;

use super::TrunkWeightsError;
use super::keys::torchvision_key;
use crate::resnet::{Norm2d, ResNet18};

/// Write `trunk` to `path` (atomically: a killed write leaves no partial file).
///
/// A GroupNorm trunk is refused: torchvision's ResNet-18 has no GroupNorm to take it.
pub fn write_safetensors(trunk: &ResNet18, path: &Path) -> Result<(), TrunkWeightsError> {
    let fail = |message: String| TrunkWeightsError::Format {
        path: path.to_owned(),
        message,
    };
    if matches!(trunk.bn1, Norm2d::Group(_)) {
        return Err(fail(
            "a GroupNorm trunk has no torchvision ResNet-18 layout".into(),
        ));
    }
    let mut tensors = Vec::new();
    for t in trunk.collect(None, None, true) {
        let data =
            burn_store::bridge::to_data(&t).map_err(|e| fail(format!("{}: {e:?}", t.name)))?;
        let values = data
            .try_to_vec::<f32>()
            .map_err(|e| fail(format!("{}: {e:?}", t.name)))?;
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        tensors.push((torchvision_key(&t.name), t.shape.to_vec(), bytes));
    }
    let views = tensors
        .iter()
        .map(|(key, shape, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|view| (key.clone(), view))
                .map_err(|e| fail(format!("{key}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bytes = safetensors::serialize(views, None).map_err(|e| fail(e.to_string()))?;
    zm_core::atomic::write_bytes(path, &bytes).map_err(|source| TrunkWeightsError::Io {
        path: path.to_owned(),
        source,
    })
}
