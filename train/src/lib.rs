//! zm-train: trains ZeroMimic's post-grasp skill policies (ACT and Diffusion Policy, from the
//! model crate) on a curated wrist dataset (from the dataset crate), with exact resume,
//! atomic checkpoints in the model crate's format, metrics and a loss plot. With no dataset it
//! trains on an embedded synthetic default.

pub mod allocator;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod default_data;
pub use zm_model::device;
pub mod fused_adamw;
pub mod metrics;
pub mod optim;
pub mod plot;
pub mod policy;
pub mod summary;
pub mod train;

pub use config::{Arch, TrainConfig};
pub use train::{RunOptions, TrainError, run};
