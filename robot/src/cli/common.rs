//! What `run` and `eval` share: the policy, arm, grasp selection and camera options.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use zm_core::action::ActionRepr;
use zm_infer::LoadOptions;
use zm_robot::eval::PolicyChoice;
use zm_robot::grasp::SelectionMode;
use zm_robot::tracking::Tracking;
use zm_robot::trained_policy::TrainedPolicy;

#[derive(Clone, Copy, ValueEnum)]
pub enum PolicyArg {
    /// Hold the pose (the baseline a trained policy must beat).
    Zero,
    /// Follow the part's true joint or the object's staged path (sim oracle).
    Scripted,
    /// The checkpoint's own prediction (the default with --checkpoint).
    Trained,
    /// The VRB-like 2-D baseline on the checkpoint: its endpoint pixel at a random depth,
    /// a straight line, the orientation fixed.
    VrbLike,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum SelectionArg {
    /// Best grasp within 3 cm of the affordance point (the paper).
    Paper,
    /// Ablation: best grasp score anywhere.
    ScoreOnly,
    /// Ablation: the affordance point with the initial gripper orientation.
    PointOnly,
}

impl SelectionArg {
    pub fn mode(self) -> SelectionMode {
        match self {
            SelectionArg::Paper => SelectionMode::paper(),
            SelectionArg::ScoreOnly => SelectionMode::ScoreOnly,
            SelectionArg::PointOnly => SelectionMode::AffordancePointOnly,
        }
    }
}

#[derive(clap::Args)]
pub struct Common {
    /// A checkpoint directory trained by zm-train (or a LeRobot one).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// With --checkpoint: its action representation (relT+relO, absT+absO, absT+relO,
    /// relT+absO, zeromimic-euler). Required for a LeRobot checkpoint, which does not record
    /// one, unless its directory holds zeromimic_repr.json ({"action_representation": NAME});
    /// a project checkpoint records its own, which this must agree with.
    #[arg(long, requires = "checkpoint", value_parser = repr)]
    pub repr: Option<ActionRepr>,
    /// The post-grasp policy (default: trained with --checkpoint, zero without).
    #[arg(long, value_enum)]
    pub policy: Option<PolicyArg>,
    /// Sim only: skip the grasp phase and start holding the handle or object with a nominal grasp
    /// (the post-grasp comparisons "after a successful grasp").
    #[arg(long)]
    pub scripted_grasp: bool,
    /// Built-in arm (franka_panda, widowx_250s) or an arm .json file.
    #[arg(long, default_value = "franka_panda")]
    pub arm: String,
    #[arg(long, value_enum, default_value = "paper")]
    pub selection: SelectionArg,
    /// Policy queries per episode.
    #[arg(long, default_value_t = 12)]
    pub max_queries: usize,
    /// Execute only the first K steps of each chunk before querying again (default: the
    /// whole chunk, as the paper does).
    #[arg(long)]
    pub steps_per_query: Option<usize>,
    /// How the chunk is followed when a held part holds the arm back: compliant (the rest of
    /// the chunk's steps are taken from where the arm is, as an impedance-controlled arm gives
    /// way) or absolute (every waypoint as predicted, however far behind the arm was held).
    #[arg(long, value_enum, default_value = "compliant")]
    pub tracking: Tracking,
    /// Simulated camera size, WIDTHxHEIGHT (default: 1280x720, the HD mode of the paper's
    /// Zed 2 and RealSense D435; 456x256, the EPIC frame size, is 4× cheaper).
    #[arg(long, default_value = "1280x720")]
    pub image_size: String,
}

/// `--image-size WIDTHxHEIGHT`.
pub fn image_size(text: &str) -> Result<[u32; 2]> {
    let (w, h) = text
        .split_once('x')
        .with_context(|| format!("--image-size '{text}' is not WIDTHxHEIGHT"))?;
    let size = [w.parse::<u32>()?, h.parse::<u32>()?];
    if size.contains(&0) {
        bail!("--image-size must be positive");
    }
    Ok(size)
}

/// `--repr NAME`.
fn repr(text: &str) -> Result<ActionRepr, String> {
    text.parse::<ActionRepr>().map_err(|e| e.to_string())
}

/// The post-grasp policy the options name.
pub fn policy_choice(common: &Common) -> Result<PolicyChoice> {
    let checkpoint = || -> Result<Arc<TrainedPolicy>> {
        let dir = common
            .checkpoint
            .as_ref()
            .context("--policy trained and vrb-like need --checkpoint DIR")?;
        let options = LoadOptions {
            representation: common.repr,
            ..LoadOptions::default()
        };
        Ok(Arc::new(TrainedPolicy::load_with(dir, &options)?))
    };
    let default = if common.checkpoint.is_some() {
        PolicyArg::Trained
    } else {
        PolicyArg::Zero
    };
    Ok(match common.policy.unwrap_or(default) {
        PolicyArg::Zero => PolicyChoice::Zero,
        PolicyArg::Scripted => PolicyChoice::Scripted,
        PolicyArg::Trained => PolicyChoice::Trained(checkpoint()?),
        PolicyArg::VrbLike => PolicyChoice::VrbLike(checkpoint()?),
    })
}
