//! zm-infer: deployment of ZeroMimic policies without Python.
//!
//! - [`Policy`]: `load(dir)` (either checkpoint format, detected) and
//!   `predict(current, goal, pose) -> Chunk` of absolute wrist poses in the current camera
//!   frame, with training's preprocessing, the checkpoint's statistics and representation, and
//!   optional ACT temporal ensembling ([`ensemble`]).
//! - [`checkpoint`]: format detection and loading into a [`Network`].
//! - [`predict_file`]: the normalized-space batch call behind `zm-infer predict --inputs`.

pub mod bandwidth;
pub mod batch_io;
pub mod bench;
pub mod checkpoint;
pub mod chunk;
pub mod draw;
pub mod embedded;
pub mod ensemble;
pub mod error;
pub mod fast;
pub mod lerobot_stats;
pub mod network;
pub mod overlay;
pub mod policy;
pub mod predict_file;
pub mod preprocess;
pub mod repr_sidecar;

pub use checkpoint::{Arch, CheckpointFormat};
pub use chunk::Chunk;
pub use error::InferError;
pub use network::Network;
pub use policy::{LoadOptions, Policy, PolicyInfo};
pub use preprocess::{ImageNormalization, ResizeRule};
