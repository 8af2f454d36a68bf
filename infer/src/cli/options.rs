//! Loading options shared by the commands that run a policy.

use clap::{Args, ValueEnum};
use zm_core::action::ActionRepr;
use zm_infer::{InferError, LoadOptions, ResizeRule};
use zm_model::device::DeviceChoice;

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Resize {
    /// Refuse every other size than the trained one.
    Exact,
    /// Resize when the aspect ratio is within 2 % of the trained one.
    Aspect,
    /// Resize any size.
    Stretch,
}

#[derive(Debug, Args)]
pub struct PolicyArgs {
    /// DP: seed of the prior sample.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Images of another size than the trained one.
    #[arg(long, value_enum, default_value = "aspect")]
    pub resize: Resize,
    /// Accept grayscale (R = G = B) images.
    #[arg(long)]
    pub allow_gray: bool,
    /// Action representation (relT+relO, absT+absO, absT+relO, relT+absO, zeromimic-euler).
    /// Required for a LeRobot checkpoint, which does not record one, unless its directory holds
    /// zeromimic_repr.json ({"action_representation": NAME}), which it must then agree with. A
    /// project checkpoint records its own: --repr must agree with it. Not used by --inputs,
    /// whose output stays in normalized space.
    #[arg(long, value_parser = super::predict::repr)]
    pub repr: Option<ActionRepr>,
    /// Where the network runs: cpu (burn flex, with the deploy path's fused kernels), wgpu or
    /// cuda (need the binary's `wgpu` / `cuda` feature).
    #[arg(long, default_value = "cpu")]
    pub device: DeviceChoice,
}

impl PolicyArgs {
    pub fn load_options(&self) -> Result<LoadOptions, InferError> {
        Ok(LoadOptions {
            representation: self.repr,
            resize: match self.resize {
                Resize::Exact => ResizeRule::Exact,
                Resize::Aspect => ResizeRule::default(),
                Resize::Stretch => ResizeRule::Stretch,
            },
            allow_gray: self.allow_gray,
            seed: self.seed,
            device: self.device,
            ..LoadOptions::default()
        })
    }
}
