//! LeRobot's Diffusion Policy `config.json` read into a [`DiffusionConfig`]: defaults, the
//! fields that are ignored, and the options that are refused by name.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, Visitor};

use crate::diffusion::config::{BetaSchedule, DiffusionConfig, NoiseSchedulerKind, PredictionType};
use crate::lerobot::{LerobotImportError, RUNTIME_FIELDS, unsupported};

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
    parse_fields(text, path).map_err(|e| e.in_file(path))
}

fn parse_fields(text: &str, path: &Path) -> Result<ParsedDiffusionConfig, LerobotImportError> {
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
    // The bounded check of a checkpoint's config: a huge declared size is refused here, before
    // any network is built from it.
    crate::checkpoint::NetworkConfig::Diffusion(config.clone())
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

#[cfg(test)]
mod tests {
    use super::*;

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
            unknown.as_ref().map_err(LerobotImportError::root),
            Err(LerobotImportError::UnknownConfigFields(_))
        ));
        let resize = parse_diffusion_config(&format!("{{{base}, \"resize_shape\": [8, 8]}}"), path);
        assert!(matches!(
            resize.as_ref().map_err(LerobotImportError::root),
            Err(LerobotImportError::Unsupported { .. })
        ));
        let env = base.replace("\"STATE\", \"shape\": [6]}", "\"STATE\", \"shape\": [6]}, \"observation.environment_state\": {\"type\": \"ENV\", \"shape\": [2]}");
        assert!(parse_diffusion_config(&format!("{{{env}}}"), path).is_err());
    }
}
