//! Which trunk parameter a torchvision / timm ResNet-18 key fills.
//!
//! The trunk's field names are torchvision's, so most keys map to themselves. The exceptions:
//! - `layerN.0.downsample.0` / `.1` (an `nn.Sequential`) are our named `downsample.conv` /
//!   `downsample.norm`;
//! - `fc.*` is the ImageNet classifier, which a trunk that stops at layer4 has no use for;
//! - `*.num_batches_tracked` counts training batches and changes no output;
//! - a norm key on a GroupNorm trunk (Diffusion Policy) has no BatchNorm to fill.

use crate::resnet::NormKind;

/// What one key of a weights file does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyRole {
    /// Fills the trunk parameter at this burn path.
    Parameter(String),
    /// A BatchNorm tensor that a GroupNorm trunk cannot take.
    NormOnGroupNormTrunk,
    /// Part of a full ResNet-18 file that no trunk uses, with why.
    Unused(&'static str),
    /// Not a torchvision ResNet key at all.
    Unknown,
}

/// The four tensors of a torchvision `BatchNorm2d` that the frozen norm keeps.
const NORM_TENSORS: [&str; 4] = ["weight", "bias", "running_mean", "running_var"];

/// The role of `key` for a trunk whose norms are `norm`. A [`KeyRole::Parameter`] path is
/// not yet checked against the trunk: the loader does that, so a `layer9.0.conv1.weight`
/// is reported as a key the trunk does not have.
pub fn role(key: &str, norm: NormKind) -> KeyRole {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.last() == Some(&"num_batches_tracked") {
        return KeyRole::Unused("a BatchNorm training counter");
    }
    let norm_tensor = |prefix: String, tensor: &str| {
        if !NORM_TENSORS.contains(&tensor) {
            KeyRole::Unknown
        } else if norm == NormKind::GroupNorm {
            KeyRole::NormOnGroupNormTrunk
        } else {
            KeyRole::Parameter(format!("{prefix}.{tensor}"))
        }
    };
    match parts[..] {
        ["fc", "weight" | "bias"] => KeyRole::Unused("the ImageNet classifier after layer4"),
        ["conv1", "weight"] => KeyRole::Parameter(key.to_owned()),
        ["bn1", tensor] => norm_tensor("bn1".into(), tensor),
        [layer, block, conv @ ("conv1" | "conv2"), "weight"] => {
            KeyRole::Parameter(format!("{layer}.{block}.{conv}.weight"))
        }
        [layer, block, bn @ ("bn1" | "bn2"), tensor] => {
            norm_tensor(format!("{layer}.{block}.{bn}"), tensor)
        }
        [layer, block, "downsample", "0", "weight"] => {
            KeyRole::Parameter(format!("{layer}.{block}.downsample.conv.weight"))
        }
        [layer, block, "downsample", "1", tensor] => {
            norm_tensor(format!("{layer}.{block}.downsample.norm"), tensor)
        }
        _ => KeyRole::Unknown,
    }
}

/// The torchvision key of a trunk parameter path: the inverse of [`role`], for messages
/// about parameters a file left unfilled.
pub fn torchvision_key(path: &str) -> String {
    path.replace("downsample.conv", "downsample.0")
        .replace("downsample.norm", "downsample.1")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torchvision_keys_map_to_trunk_paths() {
        let frozen = |k| role(k, NormKind::FrozenBatchNorm);
        assert_eq!(
            frozen("layer2.0.downsample.1.running_var"),
            KeyRole::Parameter("layer2.0.downsample.norm.running_var".into())
        );
        assert_eq!(
            frozen("layer3.0.downsample.0.weight"),
            KeyRole::Parameter("layer3.0.downsample.conv.weight".into())
        );
        assert_eq!(
            frozen("layer1.1.bn2.weight"),
            KeyRole::Parameter("layer1.1.bn2.weight".into())
        );
        assert!(matches!(frozen("fc.weight"), KeyRole::Unused(_)));
        assert!(matches!(
            frozen("bn1.num_batches_tracked"),
            KeyRole::Unused(_)
        ));
        assert_eq!(frozen("bn1.gamma"), KeyRole::Unknown);
        assert_eq!(frozen("head.weight"), KeyRole::Unknown);
    }

    #[test]
    fn a_group_norm_trunk_takes_only_convolutions() {
        let group = |k| role(k, NormKind::GroupNorm);
        assert_eq!(group("layer4.1.bn1.bias"), KeyRole::NormOnGroupNormTrunk);
        assert_eq!(
            group("layer4.1.conv1.weight"),
            KeyRole::Parameter("layer4.1.conv1.weight".into())
        );
    }

    #[test]
    fn paths_map_back_to_torchvision_keys() {
        assert_eq!(
            torchvision_key("layer2.0.downsample.norm.weight"),
            "layer2.0.downsample.1.weight"
        );
        assert_eq!(torchvision_key("conv1.weight"), "conv1.weight");
    }
}
