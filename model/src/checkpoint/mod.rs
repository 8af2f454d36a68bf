//! The project's own checkpoint directory:
//!
//! ```text
//! <dir>/config.json   CheckpointMeta: format_version, arch + model config, action
//!                     representation, normalization statistics, image size, metadata
//! <dir>/model.bpk     the weights, burnpack (burn's ModuleRecord format)
//! ```
//!
//! Saving writes both files into a fresh temporary directory next to the target and renames it
//! into place, so a reader never sees half a checkpoint. Loading is all or nothing: version,
//! arch, representation, the statistics' lengths and every weight's presence and shape are
//! checked, and any mismatch (or a truncated file) is a [`CheckpointError`].
//!
//! Without the `std` feature the configs, their checks and [`from_static`] (weights from bytes,
//! as an embedded build bakes them in) remain; the directory I/O is `std` only.

mod bytes;
mod error;
#[cfg(feature = "std")]
mod files;
mod meta;

use alloc::boxed::Box;

pub use bytes::{WEIGHTS_ALIGN, from_static};
pub use error::CheckpointError;
#[cfg(feature = "std")]
pub use files::{load, load_act, read_meta, save, save_act, save_diffusion};
pub use meta::{
    CONFIG_FILE, CheckpointMeta, FORMAT_VERSION, FeatureStats, ImageSize, NetworkConfig,
    Normalization, WEIGHTS_FILE, parse_meta,
};

use crate::act::Act;
use crate::diffusion::DiffusionPolicy;

/// A loaded network (boxed: the module structs are large).
#[derive(Debug)]
pub enum Network {
    /// ACT.
    Act(Box<Act>),
    /// Diffusion Policy.
    Diffusion(Box<DiffusionPolicy>),
}

/// A loaded checkpoint: its config and its network.
#[derive(Debug)]
pub struct Checkpoint {
    /// `config.json`.
    pub meta: CheckpointMeta,
    /// The network with the stored weights.
    pub network: Network,
}

impl Checkpoint {
    /// The ACT network, or [`CheckpointError::WrongArch`].
    pub fn into_act(self) -> Result<(Act, CheckpointMeta), CheckpointError> {
        match self.network {
            Network::Act(model) => Ok((*model, self.meta)),
            Network::Diffusion(_) => Err(CheckpointError::WrongArch {
                expected: "act",
                found: "diffusion",
            }),
        }
    }

    /// The Diffusion Policy network, or [`CheckpointError::WrongArch`].
    pub fn into_diffusion(self) -> Result<(DiffusionPolicy, CheckpointMeta), CheckpointError> {
        match self.network {
            Network::Diffusion(model) => Ok((*model, self.meta)),
            Network::Act(_) => Err(CheckpointError::WrongArch {
                expected: "diffusion",
                found: "act",
            }),
        }
    }
}
