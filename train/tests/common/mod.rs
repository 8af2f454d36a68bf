//! Shared helpers of the zm-train integration tests: tiny curated datasets written through the
//! dataset crate's own writer, a tiny training config, and running the built binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_datasets::format::{ClipInfo, DatasetSpec, DatasetWriter, SampleRow};
use zm_datasets::taxonomy::Skill;

pub const SIZE: (u32, u32) = (32, 32);

/// What a test dataset looks like.
#[derive(Debug, Clone)]
pub struct TinySpec {
    pub clips: usize,
    pub frames: usize,
    pub chunk: usize,
    pub repr: ActionRepr,
}

impl Default for TinySpec {
    fn default() -> Self {
        Self {
            clips: 5,
            frames: 8,
            chunk: 4,
            repr: ActionRepr::RelTRelO,
        }
    }
}

/// Writes a curated dataset at `dir`: each clip's wrist moves at a constant, clip-specific
/// velocity (toward the camera, plus a sideways component the image colour encodes).
pub fn write_dataset(dir: &Path, spec: &TinySpec) {
    let writer_spec = DatasetSpec {
        skill: Skill::SlideOpening,
        action_repr: spec.repr,
        chunk: spec.chunk,
        stride: 1,
        sfm: true,
        image_size: SIZE,
        provenance: serde_json::json!({"tool": "zm-train tests"}),
    };
    let mut writer = DatasetWriter::create(dir, writer_spec, true).unwrap();
    let root = writer.root().to_path_buf();
    for clip in 0..spec.clips {
        let side = if clip % 2 == 0 { 1.0 } else { -1.0 };
        let velocity = Vector3::new(0.01 * side, 0.0, -0.02);
        let pose = |t: usize| {
            let p = Vector3::new(0.05 * clip as f64, 0.1, 0.6) + velocity * t as f64;
            Isometry3::from_parts(
                Translation3::from(p),
                UnitQuaternion::from_euler_angles(0.1, 0.02 * t as f64, 0.3),
            )
        };
        let colour = if side > 0.0 {
            [200, 40, 40]
        } else {
            [40, 40, 200]
        };
        let mut rows = Vec::new();
        for t in 0..spec.frames {
            let image = format!("frames/{clip:03}/frame_{t:010}.jpg");
            let shade = (t * 10) as u8;
            let img = RgbImage::from_fn(SIZE.0, SIZE.1, |x, y| {
                if (x as usize + t) % 8 < 4 && y < 16 {
                    Rgb([colour[0], colour[1], shade])
                } else {
                    Rgb([shade, 120, colour[2]])
                }
            });
            DatasetWriter::write_image(&root, &image, &img, SIZE).unwrap();
            let current = pose(t);
            let future: Vec<_> = (t + 1..spec.frames).map(pose).collect();
            let chunk = spec.repr.chunk(&current, &future, spec.chunk);
            let state = spec.repr.state(&current);
            rows.push(SampleRow {
                clip: 0,
                frame: t as u64,
                state: state.map(|v| v as f32),
                action: chunk
                    .actions
                    .iter()
                    .flat_map(|a| a.map(|v| v as f32))
                    .collect(),
                action_is_pad: chunk.is_pad,
                image,
            });
        }
        let goal = format!("goals/{clip:03}.jpg");
        let last = rows.last().map(|r| r.image.clone()).unwrap();
        std::fs::create_dir_all(root.join("goals")).unwrap();
        std::fs::copy(root.join(&last), root.join(&goal)).unwrap();
        let info = ClipInfo {
            clip_index: 0,
            narration_id: format!("P01_{clip:03}_0"),
            video_id: format!("P01_{clip:03}"),
            narration: "open drawer".into(),
            goal_image: goal,
            samples: 0,
            scale: 1.0,
            intrinsics: Intrinsics::pinhole(SIZE.0, SIZE.1, 30.0, 30.0, 16.0, 16.0),
        };
        writer.add_clip(info, rows).unwrap();
    }
    writer.finish().unwrap();
}

/// A config file that makes every run a few seconds long in the debug profile.
pub fn write_tiny_config(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("tiny.toml");
    let text = format!(
        r#"epochs = 2
batch_size = 4
image_size = [32, 32]

[validation]
fraction = 0.34
min_clips = 1

[checkpoint]
every_epochs = 1
save_every_secs = 0.0

[loader]
cache_mb = 64

[optim]
lr = 0.001
backbone_lr = 0.0
warmup_steps = 2

[act]
dim_model = 16
n_heads = 2
dim_feedforward = 32
n_encoder_layers = 1
n_vae_encoder_layers = 1
latent_dim = 4
chunk_size = 4

[diffusion]
down_dims = [8, 16]
diffusion_step_embed_dim = 8
spatial_softmax_num_keypoints = 4
horizon = 4
n_action_steps = 4
num_train_timesteps = 10
num_inference_steps = 4
{extra}
"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

pub fn binary() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_zm-train"));
    cmd.env("RAYON_NUM_THREADS", "2");
    cmd
}

/// `zm-train --no-progress` with `args`.
pub fn run(args: &[&str]) -> Output {
    binary().arg("--no-progress").args(args).output().unwrap()
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The train_loss column of a run's metrics.csv, one value per epoch.
pub fn train_losses(out_dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(out_dir.join("metrics.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().to_string())
        .collect()
}

/// The training state saved with `checkpoints/last`.
pub fn last_state(out_dir: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(out_dir.join("checkpoints/last/train/state.json")).ok()?;
    serde_json::from_str(&text).ok()
}
