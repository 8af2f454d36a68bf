//! LeRobot state-dict keys ↔ burn parameter paths: the key of every parameter of a
//! [`DiffusionPolicy`], and whether it is a transposed `nn.Linear` weight.

use std::collections::BTreeMap;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

use crate::diffusion::DiffusionPolicy;

/// Where one LeRobot key lands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamTarget {
    /// burn module path without enum variant names.
    pub path: String,
    /// Whether it is an `nn.Linear` weight (transposed on import).
    pub linear_weight: bool,
}

/// LeRobot key → burn parameter, for every float parameter of `policy`.
pub fn parameter_targets(policy: &DiffusionPolicy) -> BTreeMap<String, ParamTarget> {
    struct Targets {
        shared: bool,
        path: Vec<(String, String)>,
        out: BTreeMap<String, ParamTarget>,
    }
    impl ModuleVisitor for Targets {
        fn enter_module(&mut self, name: &str, container_type: &str) {
            self.path.push((name.to_owned(), container_type.to_owned()));
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, _param: &Param<Tensor<D>>) {
            let names: Vec<&str> = self
                .path
                .iter()
                .filter(|(_, container)| !container.starts_with("Enum:"))
                .map(|(name, _)| name.as_str())
                .collect();
            let path = names.join(".");
            // A parameter without a LeRobot name is reported missing by `apply_tensors`.
            if let Some(key) = lerobot_key(&names, self.shared) {
                let linear_weight = self
                    .path
                    .last()
                    .is_some_and(|(name, c)| name == "weight" && c == "Struct:Linear");
                self.out.insert(
                    key,
                    ParamTarget {
                        path,
                        linear_weight,
                    },
                );
            }
        }
    }
    let mut targets = Targets {
        shared: !policy.config().use_separate_rgb_encoder_per_camera,
        path: Vec::new(),
        out: BTreeMap::new(),
    };
    policy.visit(&mut targets);
    targets.out
}

pub(super) fn encoder_prefix(i: usize, shared: bool) -> String {
    if shared {
        "diffusion.rgb_encoder".to_owned()
    } else {
        format!("diffusion.rgb_encoder.{i}")
    }
}

/// The LeRobot key of the parameter at burn path `path` (enum variant segments removed), or
/// `None` if the path is not one this network has.
pub fn lerobot_key(path: &[&str], shared_encoder: bool) -> Option<String> {
    match path {
        ["rgb_encoders", i, rest @ ..] => {
            let i: usize = i.parse().ok()?;
            Some(format!(
                "{}.{}",
                encoder_prefix(i, shared_encoder),
                encoder_key(rest)?
            ))
        }
        ["unet", rest @ ..] => Some(format!("diffusion.unet.{}", unet_key(rest)?)),
        _ => None,
    }
}

fn norm_param(name: &str) -> Option<&'static str> {
    match name {
        "gamma" => Some("weight"),
        "beta" => Some("bias"),
        _ => None,
    }
}

fn encoder_key(path: &[&str]) -> Option<String> {
    Some(match path {
        ["backbone", "conv1", p] => format!("backbone.0.{p}"),
        ["backbone", "bn1", p] => format!("backbone.1.{}", norm_param(p)?),
        ["backbone", layer, j, rest @ ..] => {
            let stage: usize = layer.strip_prefix("layer")?.parse().ok()?;
            let block = match rest {
                [conv @ ("conv1" | "conv2"), p] => format!("{conv}.{p}"),
                [bn @ ("bn1" | "bn2"), p] => format!("{bn}.{}", norm_param(p)?),
                ["downsample", "conv", p] => format!("downsample.0.{p}"),
                ["downsample", "norm", p] => format!("downsample.1.{}", norm_param(p)?),
                _ => return None,
            };
            // children()[:-2] of torchvision's ResNet: conv1, bn1, relu, maxpool, layer1..4.
            format!("backbone.{}.{j}.{block}", stage + 3)
        }
        ["pool", "nets", p] => format!("pool.nets.{p}"),
        ["out", p] => format!("out.{p}"),
        _ => return None,
    })
}

fn conv_block_key(path: &[&str]) -> Option<String> {
    Some(match path {
        ["conv", p] => format!("block.0.{p}"),
        ["norm", p] => format!("block.1.{}", norm_param(p)?),
        _ => return None,
    })
}

fn res_block_key(path: &[&str]) -> Option<String> {
    Some(match path {
        [conv @ ("conv1" | "conv2"), rest @ ..] => format!("{conv}.{}", conv_block_key(rest)?),
        ["cond_encoder", p] => format!("cond_encoder.1.{p}"),
        ["residual_conv", p] => format!("residual_conv.{p}"),
        _ => return None,
    })
}

fn unet_key(path: &[&str]) -> Option<String> {
    Some(match path {
        ["step_encoder", "linear1", p] => format!("diffusion_step_encoder.1.{p}"),
        ["step_encoder", "linear2", p] => format!("diffusion_step_encoder.3.{p}"),
        [dir @ ("down" | "up"), i, part, rest @ ..] => {
            let tail = match (*part, rest) {
                ("block1", rest) => format!("0.{}", res_block_key(rest)?),
                ("block2", rest) => format!("1.{}", res_block_key(rest)?),
                ("downsample" | "upsample", [p]) => format!("2.{p}"),
                _ => return None,
            };
            format!("{dir}_modules.{i}.{tail}")
        }
        ["mid", i, rest @ ..] => format!("mid_modules.{i}.{}", res_block_key(rest)?),
        ["final_block", rest @ ..] => format!("final_conv.0.{}", conv_block_key(rest)?),
        ["final_conv", p] => format!("final_conv.1.{p}"),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use burn::tensor::Device;

    use super::*;
    use crate::diffusion::config::DiffusionConfig;

    #[test]
    fn key_mapping_examples() {
        let k = |p: &[&str], shared| lerobot_key(p, shared).unwrap();
        assert_eq!(
            k(
                &[
                    "rgb_encoders",
                    "0",
                    "backbone",
                    "layer2",
                    "0",
                    "downsample",
                    "norm",
                    "gamma"
                ],
                true
            ),
            "diffusion.rgb_encoder.backbone.5.0.downsample.1.weight"
        );
        assert_eq!(
            k(&["rgb_encoders", "1", "backbone", "bn1", "beta"], false),
            "diffusion.rgb_encoder.1.backbone.1.bias"
        );
        assert_eq!(
            k(
                &["unet", "down", "0", "block1", "conv1", "norm", "gamma"],
                true
            ),
            "diffusion.unet.down_modules.0.0.conv1.block.1.weight"
        );
        assert_eq!(
            k(&["unet", "up", "1", "upsample", "weight"], true),
            "diffusion.unet.up_modules.1.2.weight"
        );
        assert_eq!(
            k(&["unet", "final_block", "conv", "bias"], true),
            "diffusion.unet.final_conv.0.block.0.bias"
        );
        assert_eq!(
            lerobot_key(&["unet", "down", "0", "block3", "x"], true),
            None
        );
    }

    #[test]
    fn every_parameter_has_a_distinct_key() {
        let device = Device::flex();
        for separate in [false, true] {
            let cfg = DiffusionConfig {
                image_shape: [3, 64, 64],
                use_separate_rgb_encoder_per_camera: separate,
                ..DiffusionConfig::small()
            };
            let policy = DiffusionPolicy::new(cfg, &device).unwrap();
            let mut params = 0;
            policy.visit(&mut CountParams(&mut params));
            let targets = parameter_targets(&policy);
            assert_eq!(targets.len(), params, "separate = {separate}");
            let linears = targets.values().filter(|t| t.linear_weight).count();
            // Step encoder (2) + one FiLM Linear per residual block (6 + 2 + 4) + `out` per encoder.
            let encoders = if separate { 2 } else { 1 };
            assert_eq!(linears, 2 + 12 + encoders);
        }
    }

    struct CountParams<'a>(&'a mut usize);
    impl ModuleVisitor for CountParams<'_> {
        fn visit_float<const D: usize>(&mut self, _: &Param<Tensor<D>>) {
            *self.0 += 1;
        }
    }
}
