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
//!
//! [`DiffusionPolicy`]: crate::diffusion::DiffusionPolicy
//! [`DiffusionConfig`]: crate::diffusion::config::DiffusionConfig

mod config;
mod keys;
mod load;

pub use config::{ParsedDiffusionConfig, parse_diffusion_config};
pub use keys::{ParamTarget, lerobot_key, parameter_targets};
pub use load::{ImportedDiffusion, diffusion_from_tensors, load_diffusion};
