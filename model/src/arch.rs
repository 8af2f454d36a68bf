//! [`Arch`]: which of the two networks a config, a checkpoint or a command means.

use core::fmt;

use serde::{Deserialize, Serialize};

/// The two policy networks. Written `"act"` / `"diffusion"` in configs and checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    /// The Action Chunking Transformer with its CVAE.
    #[default]
    Act,
    /// Diffusion Policy.
    Diffusion,
}

impl Arch {
    /// `"act"` or `"diffusion"`.
    pub fn name(self) -> &'static str {
        match self {
            Arch::Act => "act",
            Arch::Diffusion => "diffusion",
        }
    }
}

impl fmt::Display for Arch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
