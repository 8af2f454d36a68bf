//! Import a LeRobot 0.4.x Diffusion Policy checkpoint directory into [`DiffusionPolicy`].
//!
//! `config.json` becomes a [`DiffusionConfig`] (options this port does not implement are
//! refused by name, unknown fields are refused); `model.safetensors` keys map onto the module
//! tree (`diffusion.` prefix; with one encoder per camera `rgb_encoder.{i}.`):
//!
//! | LeRobot                                            | zm-model                                  |
//! |----------------------------------------------------|-------------------------------------------|
//! | `rgb_encoder.backbone.0` / `.1` (conv1 / GroupNorm) | `rgb_encoders.0.backbone.conv1` / `.bn1`  |
//! | `rgb_encoder.backbone.{4..7}.j.*` (layer1..4)      | `rgb_encoders.0.backbone.layer{1..4}.j.*` |
//! | `*.downsample.0` / `.1`                            | `*.downsample.conv` / `.norm`             |
//! | `rgb_encoder.pool.nets`, `rgb_encoder.out`         | `rgb_encoders.0.pool.nets`, `.out`        |
//! | `rgb_encoder.pool.pos_grid` (buffer)               | checked against our own grid              |
//! | `unet.diffusion_step_encoder.1` / `.3`             | `unet.step_encoder.linear1` / `.linear2`  |
//! | `unet.{down,up}_modules.i.{0,1,2}`                 | `unet.{down,up}.i.{block1,block2,down/upsample}` |
//! | `unet.mid_modules.i`                               | `unet.mid.i`                              |
//! | `*.conv{1,2}.block.0` / `.block.1`                 | `*.conv{1,2}.conv` / `.norm`              |
//! | `*.cond_encoder.1`                                 | `*.cond_encoder`                          |
//! | `unet.final_conv.0` / `.1`                         | `unet.final_block` / `unet.final_conv`    |
//! | GroupNorm `weight` / `bias`                        | `gamma` / `beta`                          |
//! | every `nn.Linear` weight `[out, in]`               | burn `[in, out]`                          |

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, Visitor};

use super::{
    LerobotImportError, MappedTensor, RUNTIME_FIELDS, RawTensor, apply_tensors, read_safetensors,
    unsupported,
};
use crate::diffusion::DiffusionPolicy;
use crate::diffusion::config::{BetaSchedule, DiffusionConfig, NoiseSchedulerKind, PredictionType};
use crate::parity::max_abs_diff;

/// What [`load_diffusion`] returns: the network and the facts of the checkpoint a caller needs
/// to feed it.
#[derive(Debug)]
pub struct ImportedDiffusion {
    /// The loaded network (parameters on the requested device), in normalized space.
    pub policy: DiffusionPolicy,
    /// LeRobot image feature keys, in the order the network stacks the cameras.
    pub camera_keys: Vec<String>,
}

/// Fields of this policy's config that do not change the network (training and processor
/// settings), besides the [`RUNTIME_FIELDS`] every policy has. Everything else must be
/// understood or the import fails.
const IGNORED_FIELDS: &[&str] = &[
    "drop_n_last_frames",
    // Weights come from the checkpoint; LeRobot refuses pretrained weights with GroupNorm.
    "pretrained_backbone_weights",
    // Only used together with `resize_shape`, which is refused.
    "crop_ratio",
    "compile_model",
    "compile_mode",
    "optimizer_lr",
    "optimizer_betas",
    "optimizer_eps",
    "optimizer_weight_decay",
    "scheduler_name",
    "scheduler_warmup_steps",
];

/// A JSON object kept in file order (LeRobot's camera order is the order of `input_features`).
#[derive(Debug, Default)]
struct Ordered(Vec<(String, Feature)>);

impl<'de> Deserialize<'de> for Ordered {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct InOrder;
        impl<'de> Visitor<'de> for InOrder {
            type Value = Ordered;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a JSON object of features")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = map.next_entry()? {
                    out.push(entry);
                }
                Ok(Ordered(out))
            }
        }
        deserializer.deserialize_map(InOrder)
    }
}

#[derive(Debug, Deserialize)]
struct Feature {
    #[serde(rename = "type")]
    kind: String,
    shape: Vec<usize>,
}

/// LeRobot's `DiffusionConfig` fields that shape the network, with LeRobot's defaults (which is
/// what LeRobot itself would use for a field missing from the file).
#[derive(Debug, Deserialize)]
#[serde(default)]
struct LerobotDiffusionConfig {
    n_obs_steps: usize,
    horizon: usize,
    n_action_steps: usize,
    input_features: Ordered,
    output_features: Ordered,
    vision_backbone: String,
    resize_shape: Option<Vec<usize>>,
    crop_shape: Option<Vec<usize>>,
    crop_is_random: bool,
    use_group_norm: bool,
    spatial_softmax_num_keypoints: usize,
    use_separate_rgb_encoder_per_camera: bool,
    down_dims: Vec<usize>,
    kernel_size: usize,
    n_groups: usize,
    diffusion_step_embed_dim: usize,
    use_film_scale_modulation: bool,
    noise_scheduler_type: String,
    num_train_timesteps: usize,
    beta_schedule: String,
    beta_start: f64,
    beta_end: f64,
    prediction_type: String,
    clip_sample: bool,
    clip_sample_range: f64,
    num_inference_steps: Option<usize>,
    do_mask_loss_for_padding: bool,
    #[serde(flatten)]
    rest: BTreeMap<String, serde_json::Value>,
}

impl Default for LerobotDiffusionConfig {
    /// LeRobot 0.4.4's `DiffusionConfig` defaults.
    fn default() -> Self {
        Self {
            n_obs_steps: 2,
            horizon: 16,
            n_action_steps: 8,
            input_features: Ordered::default(),
            output_features: Ordered::default(),
            vision_backbone: "resnet18".into(),
            resize_shape: None,
            crop_shape: None,
            crop_is_random: true,
            use_group_norm: true,
            spatial_softmax_num_keypoints: 32,
            use_separate_rgb_encoder_per_camera: false,
            down_dims: vec![512, 1024, 2048],
            kernel_size: 5,
            n_groups: 8,
            diffusion_step_embed_dim: 128,
            use_film_scale_modulation: true,
            noise_scheduler_type: "DDPM".into(),
            num_train_timesteps: 100,
            beta_schedule: "squaredcos_cap_v2".into(),
            beta_start: 0.0001,
            beta_end: 0.02,
            prediction_type: "epsilon".into(),
            clip_sample: true,
            clip_sample_range: 1.0,
            num_inference_steps: None,
            do_mask_loss_for_padding: false,
            rest: BTreeMap::new(),
        }
    }
}

/// The parsed config and the feature facts that are not part of [`DiffusionConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedDiffusionConfig {
    /// The network sizes and scheduler settings.
    pub config: DiffusionConfig,
    /// Image feature keys in order.
    pub camera_keys: Vec<String>,
}

/// Parse the text of a LeRobot Diffusion Policy `config.json`.
pub fn parse_diffusion_config(
    text: &str,
    path: &Path,
) -> Result<ParsedDiffusionConfig, LerobotImportError> {
    let raw: LerobotDiffusionConfig =
        serde_json::from_str(text).map_err(|e| LerobotImportError::Config {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    let unknown: Vec<String> = raw
        .rest
        .keys()
        .filter(|k| !RUNTIME_FIELDS.contains(&k.as_str()) && !IGNORED_FIELDS.contains(&k.as_str()))
        .cloned()
        .collect();
    if !unknown.is_empty() {
        return Err(LerobotImportError::UnknownConfigFields(unknown));
    }
    if let Some(kind) = raw
        .rest
        .get("type")
        .filter(|t| t.as_str() != Some("diffusion"))
    {
        return Err(unsupported("type", kind, "not a Diffusion Policy"));
    }
    check_architecture(&raw)?;
    let (state_dim, camera_keys, image_shape) = input_facts(&raw)?;
    let config = DiffusionConfig {
        state_dim,
        action_dim: action_dim(&raw)?,
        num_cameras: camera_keys.len(),
        image_shape,
        n_obs_steps: raw.n_obs_steps,
        horizon: raw.horizon,
        n_action_steps: raw.n_action_steps,
        crop_shape: crop_shape(&raw)?,
        crop_is_random: raw.crop_is_random,
        use_group_norm: raw.use_group_norm,
        spatial_softmax_num_keypoints: raw.spatial_softmax_num_keypoints,
        use_separate_rgb_encoder_per_camera: raw.use_separate_rgb_encoder_per_camera,
        down_dims: raw.down_dims.clone(),
        kernel_size: raw.kernel_size,
        n_groups: raw.n_groups,
        diffusion_step_embed_dim: raw.diffusion_step_embed_dim,
        use_film_scale_modulation: raw.use_film_scale_modulation,
        noise_scheduler_type: scheduler_kind(&raw.noise_scheduler_type)?,
        num_train_timesteps: raw.num_train_timesteps,
        beta_schedule: beta_schedule(&raw.beta_schedule)?,
        beta_start: raw.beta_start,
        beta_end: raw.beta_end,
        prediction_type: prediction_type(&raw.prediction_type)?,
        clip_sample: raw.clip_sample,
        clip_sample_range: raw.clip_sample_range,
        num_inference_steps: raw.num_inference_steps,
        do_mask_loss_for_padding: raw.do_mask_loss_for_padding,
    };
    config
        .validate()
        .map_err(|e| LerobotImportError::Model(e.to_string()))?;
    Ok(ParsedDiffusionConfig {
        config,
        camera_keys,
    })
}

fn check_architecture(raw: &LerobotDiffusionConfig) -> Result<(), LerobotImportError> {
    if raw.vision_backbone != "resnet18" {
        return Err(unsupported(
            "vision_backbone",
            &raw.vision_backbone,
            "only resnet18 is ported",
        ));
    }
    if let Some(shape) = &raw.resize_shape {
        return Err(unsupported(
            "resize_shape",
            shape,
            "in-network resizing is not ported; resize before the policy",
        ));
    }
    if !raw.use_group_norm {
        return Err(unsupported(
            "use_group_norm",
            false,
            "the BatchNorm ResNet variant of DP is not ported",
        ));
    }
    Ok(())
}

fn crop_shape(raw: &LerobotDiffusionConfig) -> Result<Option<[usize; 2]>, LerobotImportError> {
    match raw.crop_shape.as_deref() {
        None => Ok(None),
        Some(&[h, w]) => Ok(Some([h, w])),
        Some(other) => Err(unsupported("crop_shape", other, "must be (H, W)")),
    }
}

fn scheduler_kind(name: &str) -> Result<NoiseSchedulerKind, LerobotImportError> {
    match name {
        "DDPM" => Ok(NoiseSchedulerKind::Ddpm),
        "DDIM" => Ok(NoiseSchedulerKind::Ddim),
        other => Err(unsupported("noise_scheduler_type", other, "DDPM or DDIM")),
    }
}

fn beta_schedule(name: &str) -> Result<BetaSchedule, LerobotImportError> {
    match name {
        "squaredcos_cap_v2" => Ok(BetaSchedule::SquaredcosCapV2),
        "linear" => Ok(BetaSchedule::Linear),
        other => Err(unsupported(
            "beta_schedule",
            other,
            "squaredcos_cap_v2 or linear",
        )),
    }
}

fn prediction_type(name: &str) -> Result<PredictionType, LerobotImportError> {
    match name {
        "epsilon" => Ok(PredictionType::Epsilon),
        "sample" => Ok(PredictionType::Sample),
        other => Err(unsupported("prediction_type", other, "epsilon or sample")),
    }
}

/// `(state_dim, camera keys, image shape)` from `input_features`, as LeRobot reads them.
fn input_facts(
    raw: &LerobotDiffusionConfig,
) -> Result<(usize, Vec<String>, [usize; 3]), LerobotImportError> {
    let mut state_dim = None;
    let mut cameras = Vec::new();
    let mut image_shape: Option<[usize; 3]> = None;
    for (key, ft) in &raw.input_features.0 {
        match (ft.kind.as_str(), key.as_str()) {
            ("STATE", "observation.state") => match ft.shape[..] {
                [n] => state_dim = Some(n),
                _ => return Err(unsupported(key, &ft.shape, "the state must be a vector")),
            },
            ("VISUAL", _) => {
                let &[3, h, w] = &ft.shape[..] else {
                    return Err(unsupported(key, &ft.shape, "images must be [3, H, W]"));
                };
                if image_shape.is_some_and(|s| s != [3, h, w]) {
                    return Err(unsupported(
                        key,
                        &ft.shape,
                        "all cameras must share one image shape",
                    ));
                }
                image_shape = Some([3, h, w]);
                cameras.push(key.clone());
            }
            ("ENV", _) => {
                return Err(unsupported(
                    key,
                    &ft.kind,
                    "environment-state input is not ported",
                ));
            }
            (kind, _) => return Err(unsupported(key, kind, "input feature DP does not use")),
        }
    }
    let state_dim = state_dim.ok_or_else(|| {
        unsupported(
            "input_features",
            "no observation.state",
            "DP needs the state",
        )
    })?;
    let image_shape = image_shape
        .ok_or_else(|| unsupported("input_features", "no VISUAL", "DP here needs images"))?;
    Ok((state_dim, cameras, image_shape))
}

fn action_dim(raw: &LerobotDiffusionConfig) -> Result<usize, LerobotImportError> {
    match &raw.output_features.0[..] {
        [(key, ft)] if key == "action" && ft.kind == "ACTION" && ft.shape.len() == 1 => {
            Ok(ft.shape[0])
        }
        other => Err(unsupported(
            "output_features",
            other.iter().map(|(k, _)| k).collect::<Vec<_>>(),
            "exactly one `action` vector output is supported",
        )),
    }
}

/// Load `<dir>/config.json` and `<dir>/model.safetensors` onto `device`.
pub fn load_diffusion(
    dir: &Path,
    device: &Device,
) -> Result<ImportedDiffusion, LerobotImportError> {
    let config_path = dir.join("config.json");
    let text = std::fs::read_to_string(&config_path).map_err(|source| LerobotImportError::Io {
        path: config_path.clone(),
        source,
    })?;
    let parsed = parse_diffusion_config(&text, &config_path)?;
    let tensors = read_safetensors(&dir.join("model.safetensors"))?;
    let policy = diffusion_from_tensors(parsed.config, tensors, device)?;
    Ok(ImportedDiffusion {
        policy,
        camera_keys: parsed.camera_keys,
    })
}

/// Build a [`DiffusionPolicy`] of `config` and fill it from LeRobot state-dict tensors, all or
/// nothing. The `pool.pos_grid` buffers are checked against the grids the network computed.
pub fn diffusion_from_tensors(
    config: DiffusionConfig,
    tensors: impl IntoIterator<Item = (String, RawTensor)>,
    device: &Device,
) -> Result<DiffusionPolicy, LerobotImportError> {
    let policy = DiffusionPolicy::new(config, device)
        .map_err(|e| LerobotImportError::Model(e.to_string()))?;
    let targets = parameter_targets(&policy);
    let grids = pos_grids(&policy);
    let mut mapped = Vec::new();
    for (key, raw) in tensors {
        if let Some(ours) = grids.get(&key) {
            check_buffer(&key, &raw, ours)?;
            continue;
        }
        let data = match targets.get(&key) {
            Some(target) if target.linear_weight => raw.linear_weight(&key)?,
            _ => raw.into_data(),
        };
        // A key that maps nowhere keeps its own name as path, so `apply_tensors` reports it as
        // unused by that name.
        let path = targets
            .get(&key)
            .map_or_else(|| key.clone(), |t| t.path.clone());
        mapped.push(MappedTensor {
            path,
            source_key: key,
            data,
        });
    }
    apply_tensors(policy, mapped)
}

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

fn encoder_prefix(i: usize, shared: bool) -> String {
    if shared {
        "diffusion.rgb_encoder".to_owned()
    } else {
        format!("diffusion.rgb_encoder.{i}")
    }
}

/// `pool.pos_grid` key → the grid our encoder computed (shape, values).
fn pos_grids(policy: &DiffusionPolicy) -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    let shared = !policy.config().use_separate_rgb_encoder_per_camera;
    policy
        .rgb_encoders
        .iter()
        .enumerate()
        .map(|(i, encoder)| {
            let data = encoder.pool.pos_grid.to_data();
            let shape = data.shape().to_vec();
            let values = data.try_to_vec::<f32>().unwrap_or_default();
            (
                format!("{}.pool.pos_grid", encoder_prefix(i, shared)),
                (shape, values),
            )
        })
        .collect()
}

fn check_buffer(
    key: &str,
    raw: &RawTensor,
    (shape, ours): &(Vec<usize>, Vec<f32>),
) -> Result<(), LerobotImportError> {
    if &raw.shape != shape {
        return Err(LerobotImportError::Shape {
            key: key.to_owned(),
            shape: raw.shape.clone(),
            expected: format!("{shape:?} (the feature map's H·W × 2 grid)"),
        });
    }
    let max_abs_diff = max_abs_diff(&raw.values, ours);
    if max_abs_diff > 1e-6 {
        return Err(LerobotImportError::BufferMismatch {
            key: key.to_owned(),
            max_abs_diff,
        });
    }
    Ok(())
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
    use super::*;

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

    #[test]
    fn refuses_unknown_fields_and_env_state() {
        let path = Path::new("config.json");
        let base = r#""input_features": {"observation.state": {"type": "STATE", "shape": [6]},
            "observation.images.a": {"type": "VISUAL", "shape": [3, 64, 64]}},
            "output_features": {"action": {"type": "ACTION", "shape": [6]}}"#;
        let ok = parse_diffusion_config(&format!("{{{base}, \"n_obs_steps\": 1}}"), path).unwrap();
        assert_eq!(ok.config.num_train_timesteps, 100);
        assert_eq!(ok.config.noise_scheduler_type, NoiseSchedulerKind::Ddpm);
        assert_eq!(ok.camera_keys, ["observation.images.a"]);
        let unknown = parse_diffusion_config(&format!("{{{base}, \"wat\": 1}}"), path);
        assert!(matches!(
            unknown,
            Err(LerobotImportError::UnknownConfigFields(_))
        ));
        let resize = parse_diffusion_config(&format!("{{{base}, \"resize_shape\": [8, 8]}}"), path);
        assert!(matches!(
            resize,
            Err(LerobotImportError::Unsupported { .. })
        ));
        let env = base.replace("\"STATE\", \"shape\": [6]}", "\"STATE\", \"shape\": [6]}, \"observation.environment_state\": {\"type\": \"ENV\", \"shape\": [2]}");
        assert!(parse_diffusion_config(&format!("{{{env}}}"), path).is_err());
    }
}
