//! Import a LeRobot 0.4.x ACT checkpoint directory into [`Act`].
//!
//! `config.json` becomes an [`ActConfig`] (options this port does not implement are refused by
//! name); `model.safetensors` keys map onto the module tree:
//!
//! | LeRobot (`model.` stripped)                 | zm-model                                  |
//! |---------------------------------------------|-------------------------------------------|
//! | `*.self_attn.in_proj_weight` (3d × d)       | `*.self_attn.{q,k,v}_proj.weight` (ᵀ)     |
//! | `*.linear1`, `*.linear2`                    | `*.ff.linear1`, `*.ff.linear2`            |
//! | transformer `norm*.weight` / `.bias`        | `norm*.gamma` / `.beta`                   |
//! | `backbone.*.downsample.0` / `.1`            | `backbone.*.downsample.conv` / `.norm`    |
//! | `vae_encoder.*`, `vae_encoder_cls_embed`, … | `vae.encoder.*`, `vae.cls_embed`, …       |
//! | every `nn.Linear` weight `[out, in]`        | burn `[in, out]`                          |
//! | `vae_encoder_pos_enc` (buffer)              | checked against our own sinusoid          |

use std::fmt;
use std::path::Path;

use burn::tensor::Device;
use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, Visitor};

use super::{
    LerobotImportError, MappedTensor, RUNTIME_FIELDS, RawTensor, apply_tensors, read_safetensors,
    unsupported,
};
use crate::act::position::sinusoid_1d;
use crate::act::{Act, ActConfig, FeedForwardActivation};
use crate::fill::max_abs_diff;
use crate::resnet::NormKind;

/// What [`load_act`] returns: the network and the facts of the checkpoint a caller needs to
/// feed it.
#[derive(Debug)]
pub struct ImportedAct {
    /// The loaded network (parameters on the requested device).
    pub model: Act,
    /// Its configuration.
    pub config: ActConfig,
    /// LeRobot image feature keys, in token order (e.g. `observation.images.current`, `.goal`).
    pub camera_keys: Vec<String>,
    /// The image shape `[3, H, W]` the checkpoint declares.
    pub image_shape: Vec<usize>,
}

/// Fields of this policy's config that do not change the network (training and processor
/// settings), besides the [`RUNTIME_FIELDS`] every policy has. Everything else must be
/// understood or the import fails.
const IGNORED_FIELDS: &[&str] = &[
    "n_action_steps",
    "pretrained_backbone_weights",
    "temporal_ensemble_coeff",
    "optimizer_lr",
    "optimizer_weight_decay",
    "optimizer_lr_backbone",
];

/// A JSON object kept in file order (LeRobot's camera order is the order of `input_features`).
#[derive(Debug)]
struct Ordered<T>(Vec<(String, T)>);

impl<T> Default for Ordered<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Ordered<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Ordered<T>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = map.next_entry()? {
                    out.push(entry);
                }
                Ok(Ordered(out))
            }
        }
        deserializer.deserialize_map(V(std::marker::PhantomData))
    }
}

#[derive(Debug, Deserialize)]
struct Feature {
    #[serde(rename = "type")]
    kind: String,
    shape: Vec<usize>,
}

/// LeRobot's `ACTConfig` fields that shape the network, with LeRobot's defaults (which is what
/// LeRobot itself would use for a field missing from the file).
#[derive(Debug, Deserialize)]
#[serde(default)]
struct LerobotActConfig {
    n_obs_steps: usize,
    input_features: Ordered<Feature>,
    output_features: Ordered<Feature>,
    chunk_size: usize,
    vision_backbone: String,
    replace_final_stride_with_dilation: serde_json::Value,
    pre_norm: bool,
    dim_model: usize,
    n_heads: usize,
    dim_feedforward: usize,
    feedforward_activation: String,
    n_encoder_layers: usize,
    n_decoder_layers: usize,
    use_vae: bool,
    latent_dim: usize,
    n_vae_encoder_layers: usize,
    dropout: f64,
    kl_weight: f64,
    #[serde(flatten)]
    rest: std::collections::BTreeMap<String, serde_json::Value>,
}

impl Default for LerobotActConfig {
    fn default() -> Self {
        Self {
            n_obs_steps: 1,
            input_features: Ordered::default(),
            output_features: Ordered::default(),
            chunk_size: 100,
            vision_backbone: "resnet18".into(),
            replace_final_stride_with_dilation: serde_json::Value::Bool(false),
            pre_norm: false,
            dim_model: 512,
            n_heads: 8,
            dim_feedforward: 3200,
            feedforward_activation: "relu".into(),
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            use_vae: true,
            latent_dim: 32,
            n_vae_encoder_layers: 4,
            dropout: 0.1,
            kl_weight: 10.0,
            rest: Default::default(),
        }
    }
}

/// The parsed config and the feature facts that are not part of [`ActConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedActConfig {
    /// The network sizes.
    pub config: ActConfig,
    /// Image feature keys in order.
    pub camera_keys: Vec<String>,
    /// Declared image shape `[3, H, W]`.
    pub image_shape: Vec<usize>,
}

/// Parse the text of a LeRobot ACT `config.json`.
pub fn parse_act_config(text: &str, path: &Path) -> Result<ParsedActConfig, LerobotImportError> {
    parse_fields(text, path).map_err(|e| e.in_file(path))
}

fn parse_fields(text: &str, path: &Path) -> Result<ParsedActConfig, LerobotImportError> {
    let raw: LerobotActConfig =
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
    if let Some(kind) = raw.rest.get("type").filter(|t| t.as_str() != Some("act")) {
        return Err(unsupported("type", kind, "not an ACT policy"));
    }
    check_architecture(&raw)?;
    let (state_dim, camera_keys, image_shape) = input_facts(&raw)?;
    let action_dim = action_dim(&raw)?;
    let feedforward_activation = match raw.feedforward_activation.as_str() {
        "relu" => FeedForwardActivation::Relu,
        "gelu" => FeedForwardActivation::Gelu,
        other => {
            return Err(unsupported(
                "feedforward_activation",
                other,
                "only relu and gelu",
            ));
        }
    };
    let config = ActConfig {
        dim_model: raw.dim_model,
        n_heads: raw.n_heads,
        dim_feedforward: raw.dim_feedforward,
        n_encoder_layers: raw.n_encoder_layers,
        n_decoder_layers: raw.n_decoder_layers,
        use_vae: raw.use_vae,
        n_vae_encoder_layers: raw.n_vae_encoder_layers,
        latent_dim: raw.latent_dim,
        dropout: raw.dropout,
        kl_weight: raw.kl_weight,
        chunk_size: raw.chunk_size,
        state_dim,
        action_dim,
        n_cameras: camera_keys.len(),
        pre_norm: raw.pre_norm,
        feedforward_activation,
        backbone_norm: NormKind::FrozenBatchNorm,
    };
    // The bounded check of a checkpoint's config: a huge declared size is refused here, before
    // any network is built from it.
    crate::checkpoint::NetworkConfig::Act(config.clone())
        .validate()
        .map_err(|e| LerobotImportError::Model(e.to_string()))?;
    Ok(ParsedActConfig {
        config,
        camera_keys,
        image_shape,
    })
}

fn check_architecture(raw: &LerobotActConfig) -> Result<(), LerobotImportError> {
    if raw.n_obs_steps != 1 {
        return Err(unsupported(
            "n_obs_steps",
            raw.n_obs_steps,
            "ACT takes one observation step",
        ));
    }
    if raw.vision_backbone != "resnet18" {
        return Err(unsupported(
            "vision_backbone",
            &raw.vision_backbone,
            "only resnet18 is ported",
        ));
    }
    let dilation = &raw.replace_final_stride_with_dilation;
    if !(dilation == &serde_json::Value::Bool(false) || dilation.as_u64() == Some(0)) {
        return Err(unsupported(
            "replace_final_stride_with_dilation",
            dilation,
            "dilated layer4 is not ported",
        ));
    }
    Ok(())
}

/// `(state_dim, camera keys, image shape)` from `input_features`, as LeRobot reads them.
fn input_facts(
    raw: &LerobotActConfig,
) -> Result<(usize, Vec<String>, Vec<usize>), LerobotImportError> {
    let mut state_dim = 0;
    let mut cameras = Vec::new();
    let mut image_shape: Option<Vec<usize>> = None;
    for (key, ft) in &raw.input_features.0 {
        match (ft.kind.as_str(), key.as_str()) {
            ("STATE", "observation.state") => match ft.shape[..] {
                [n] => state_dim = n,
                _ => return Err(unsupported(key, &ft.shape, "the state must be a vector")),
            },
            ("VISUAL", _) => {
                if ft.shape.len() != 3 || ft.shape[0] != 3 {
                    return Err(unsupported(key, &ft.shape, "images must be [3, H, W]"));
                }
                if image_shape.as_ref().is_some_and(|s| s != &ft.shape) {
                    return Err(unsupported(
                        key,
                        &ft.shape,
                        "all cameras must share one image shape",
                    ));
                }
                image_shape = Some(ft.shape.clone());
                cameras.push(key.clone());
            }
            ("ENV", _) => {
                return Err(unsupported(
                    key,
                    &ft.kind,
                    "environment-state input is not ported",
                ));
            }
            (kind, _) => return Err(unsupported(key, kind, "input feature ACT does not use")),
        }
    }
    let image_shape = image_shape
        .ok_or_else(|| unsupported("input_features", "no VISUAL", "ACT here needs images"))?;
    Ok((state_dim, cameras, image_shape))
}

fn action_dim(raw: &LerobotActConfig) -> Result<usize, LerobotImportError> {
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
pub fn load_act(dir: &Path, device: &Device) -> Result<ImportedAct, LerobotImportError> {
    let config_path = dir.join("config.json");
    let text = std::fs::read_to_string(&config_path).map_err(|source| LerobotImportError::Io {
        path: config_path.clone(),
        source,
    })?;
    let parsed = parse_act_config(&text, &config_path)?;
    let tensors = read_safetensors(&dir.join("model.safetensors"))?;
    let model = act_from_tensors(&parsed.config, tensors, device)?;
    Ok(ImportedAct {
        model,
        config: parsed.config,
        camera_keys: parsed.camera_keys,
        image_shape: parsed.image_shape,
    })
}

/// Build an [`Act`] of `config` and fill it from LeRobot state-dict tensors, all or nothing.
pub fn act_from_tensors(
    config: &ActConfig,
    tensors: impl IntoIterator<Item = (String, RawTensor)>,
    device: &Device,
) -> Result<Act, LerobotImportError> {
    let model = Act::new(config, device).map_err(|e| LerobotImportError::Model(e.to_string()))?;
    let mut mapped = Vec::new();
    for (key, raw) in tensors {
        mapped.extend(map_tensor(&key, raw, config)?);
    }
    apply_tensors(model, mapped)
}

/// Modules whose `.weight` is an `nn.Linear` weight (transposed on import), by the last path
/// segment before `weight`.
const LINEAR_MODULES: &[&str] = &[
    "out_proj",
    "linear1",
    "linear2",
    "encoder_robot_state_input_proj",
    "encoder_latent_input_proj",
    "action_head",
    "robot_state_input_proj",
    "action_input_proj",
    "latent_output_proj",
];

/// The checkpoint key → burn path renames (see the module table).
fn rename(key: &str) -> String {
    let mut path = key.to_owned();
    for (from, to) in [
        ("vae_encoder_cls_embed.", "vae.cls_embed."),
        (
            "vae_encoder_robot_state_input_proj.",
            "vae.robot_state_input_proj.",
        ),
        ("vae_encoder_action_input_proj.", "vae.action_input_proj."),
        ("vae_encoder_latent_output_proj.", "vae.latent_output_proj."),
        ("vae_encoder.", "vae.encoder."),
    ] {
        if let Some(rest) = path.strip_prefix(from) {
            path = format!("{to}{rest}");
            break;
        }
    }
    if path.starts_with("backbone.") {
        return path
            .replace(".downsample.0.", ".downsample.conv.")
            .replace(".downsample.1.", ".downsample.norm.");
    }
    let path = path
        .replace(".linear1.", ".ff.linear1.")
        .replace(".linear2.", ".ff.linear2.");
    layer_norm_rename(&path)
}

/// Transformer `LayerNorm` `weight`/`bias` → burn `gamma`/`beta`.
fn layer_norm_rename(path: &str) -> String {
    let Some((module, leaf)) = path.rsplit_once('.') else {
        return path.to_owned();
    };
    let last = module.rsplit('.').next().unwrap_or(module);
    let is_norm = last == "norm"
        || (last.starts_with("norm") && last[4..].chars().all(|c| c.is_ascii_digit()));
    match (is_norm, leaf) {
        (true, "weight") => format!("{module}.gamma"),
        (true, "bias") => format!("{module}.beta"),
        _ => path.to_owned(),
    }
}

/// One checkpoint tensor → the burn tensors it fills (three for a packed projection, none for
/// a buffer we recompute and check).
fn map_tensor(
    key: &str,
    raw: RawTensor,
    config: &ActConfig,
) -> Result<Vec<MappedTensor>, LerobotImportError> {
    let one = |path: String, data| {
        vec![MappedTensor {
            path,
            source_key: key.to_owned(),
            data,
        }]
    };
    let Some(rest) = key.strip_prefix("model.") else {
        // Not an ACT key at all: let it surface as unused.
        return Ok(one(key.to_owned(), raw.into_data()));
    };
    if rest == "vae_encoder_pos_enc" {
        check_vae_pos_enc(key, &raw, config)?;
        return Ok(Vec::new());
    }
    let path = rename(rest);
    for (suffix, leaf) in [(".in_proj_weight", "weight"), (".in_proj_bias", "bias")] {
        if let Some(attn) = path.strip_suffix(suffix) {
            return split_in_proj(key, attn, leaf, &raw);
        }
    }
    let is_linear_weight = path
        .strip_suffix(".weight")
        .and_then(|m| m.rsplit('.').next())
        .is_some_and(|m| LINEAR_MODULES.contains(&m));
    let data = if is_linear_weight {
        raw.linear_weight(key)?
    } else {
        raw.into_data()
    };
    Ok(one(path, data))
}

/// PyTorch's packed `[q; k; v]` projection → three burn Linear tensors.
fn split_in_proj(
    key: &str,
    attn: &str,
    leaf: &str,
    raw: &RawTensor,
) -> Result<Vec<MappedTensor>, LerobotImportError> {
    let parts = raw.split_rows(key, 3)?;
    ["q_proj", "k_proj", "v_proj"]
        .into_iter()
        .zip(parts)
        .map(|(name, part)| {
            let data = if leaf == "weight" {
                part.linear_weight(key)?
            } else {
                part.into_data()
            };
            Ok(MappedTensor {
                path: format!("{attn}.{name}.{leaf}"),
                source_key: key.to_owned(),
                data,
            })
        })
        .collect()
}

/// LeRobot stores the CVAE's fixed sinusoid; we compute it, and refuse a checkpoint whose copy
/// disagrees (a different table would mean a different network).
fn check_vae_pos_enc(
    key: &str,
    raw: &RawTensor,
    config: &ActConfig,
) -> Result<(), LerobotImportError> {
    let (n, d) = (config.n_vae_tokens(), config.dim_model);
    if !config.use_vae || raw.shape != [1, n, d] {
        return Err(LerobotImportError::Shape {
            key: key.to_owned(),
            shape: raw.shape.clone(),
            expected: if config.use_vae {
                format!("[1, {n}, {d}]")
            } else {
                "no CVAE buffer (use_vae is false)".into()
            },
        });
    }
    let diff = max_abs_diff(&raw.values, &sinusoid_1d(n, d));
    if diff > 1e-5 {
        return Err(LerobotImportError::BufferMismatch {
            key: key.to_owned(),
            max_abs_diff: diff,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renames_follow_the_table() {
        assert_eq!(
            rename("encoder.layers.0.norm1.weight"),
            "encoder.layers.0.norm1.gamma"
        );
        assert_eq!(rename("decoder.norm.bias"), "decoder.norm.beta");
        assert_eq!(
            rename("encoder.layers.1.linear2.weight"),
            "encoder.layers.1.ff.linear2.weight"
        );
        assert_eq!(
            rename("vae_encoder.layers.0.norm2.bias"),
            "vae.encoder.layers.0.norm2.beta"
        );
        assert_eq!(
            rename("vae_encoder_cls_embed.weight"),
            "vae.cls_embed.weight"
        );
        assert_eq!(
            rename("backbone.layer2.0.downsample.1.running_var"),
            "backbone.layer2.0.downsample.norm.running_var"
        );
        assert_eq!(
            rename("backbone.layer1.0.bn1.weight"),
            "backbone.layer1.0.bn1.weight"
        );
        assert_eq!(
            rename("encoder_1d_feature_pos_embed.weight"),
            "encoder_1d_feature_pos_embed.weight"
        );
    }

    #[test]
    fn unknown_and_unsupported_config_fields_fail_by_name() {
        let p = Path::new("config.json");
        let base = r#"{"input_features": {"observation.images.a": {"type": "VISUAL", "shape": [3, 64, 64]}},
                       "output_features": {"action": {"type": "ACTION", "shape": [6]}}"#;
        let ok = parse_act_config(&format!("{base}}}"), p).unwrap();
        assert_eq!(
            (
                ok.config.state_dim,
                ok.config.n_cameras,
                ok.config.chunk_size
            ),
            (0, 1, 100)
        );
        let unknown = parse_act_config(&format!(r#"{base}, "shiny_new_option": 1}}"#), p);
        assert!(
            matches!(unknown.as_ref().map_err(LerobotImportError::root), Err(LerobotImportError::UnknownConfigFields(f)) if *f == ["shiny_new_option"])
        );
        let dilated = parse_act_config(
            &format!(r#"{base}, "replace_final_stride_with_dilation": true}}"#),
            p,
        );
        assert!(
            matches!(dilated.as_ref().map_err(LerobotImportError::root), Err(LerobotImportError::Unsupported { field, .. }) if field == "replace_final_stride_with_dilation")
        );
        let glu = parse_act_config(&format!(r#"{base}, "feedforward_activation": "glu"}}"#), p);
        assert!(matches!(
            glu.as_ref().map_err(LerobotImportError::root),
            Err(LerobotImportError::Unsupported { .. })
        ));
        let backbone = parse_act_config(&format!(r#"{base}, "vision_backbone": "resnet34"}}"#), p);
        assert!(matches!(
            backbone.as_ref().map_err(LerobotImportError::root),
            Err(LerobotImportError::Unsupported { .. })
        ));
    }

    #[test]
    fn camera_order_is_file_order() {
        let text = r#"{"input_features": {
            "observation.state": {"type": "STATE", "shape": [6]},
            "observation.images.zeta": {"type": "VISUAL", "shape": [3, 64, 64]},
            "observation.images.alpha": {"type": "VISUAL", "shape": [3, 64, 64]}},
            "output_features": {"action": {"type": "ACTION", "shape": [7]}}}"#;
        let parsed = parse_act_config(text, Path::new("c")).unwrap();
        assert_eq!(
            parsed.camera_keys,
            ["observation.images.zeta", "observation.images.alpha"]
        );
        assert_eq!((parsed.config.state_dim, parsed.config.action_dim), (6, 7));
    }
}
