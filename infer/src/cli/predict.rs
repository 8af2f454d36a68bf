//! `zm-infer predict`: a normalized LeRobot batch file (`--inputs`, `--output`), or two image
//! files and a pose (`--current`, `--goal`, `--pose`) with the decoded chunk as JSON.

use std::path::PathBuf;

use clap::Args;
use zm_core::action::ActionRepr;
use zm_infer::predict_file::predict_batch_file;
use zm_infer::preprocess::load_rgb;
use zm_infer::{InferError, LoadOptions, Policy};

use super::args;
use super::options::PolicyArgs;

#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Checkpoint directory (the project's own or LeRobot's; the format is detected).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Normalized batch: `observation.state`, `observation.images.<camera>`, optional `noise`.
    #[arg(long, requires = "output", conflicts_with_all = ["current", "goal", "pose"])]
    inputs: Option<PathBuf>,
    /// Where to write `action` [B, steps, action_dim] (safetensors, normalized space).
    #[arg(long, requires = "inputs")]
    output: Option<PathBuf>,
    /// DP with --inputs: write only the executed steps instead of the whole sampled horizon.
    #[arg(long, requires = "inputs")]
    executed_only: bool,
    /// Current camera frame (any format `image` decodes; colour).
    #[arg(long, requires_all = ["goal", "pose"])]
    current: Option<PathBuf>,
    /// Goal frame.
    #[arg(long)]
    goal: Option<PathBuf>,
    /// Wrist pose in the current camera frame: x,y,z (m), rx,ry,rz (rotation vector, rad).
    #[arg(long, value_parser = args::pose_values, allow_hyphen_values = true)]
    pose: Option<[f64; 6]>,
    /// The pose's last three values are extrinsic xyz Euler angles (ZeroMimic qpos).
    #[arg(long)]
    euler: bool,
    /// Write the chunk JSON here instead of stdout.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    policy: PolicyArgs,
}

pub fn run(args: PredictArgs) -> Result<(), InferError> {
    if let (Some(inputs), Some(output)) = (&args.inputs, &args.output) {
        let prediction = predict_batch_file(
            &args.checkpoint,
            inputs,
            output,
            args.policy.seed,
            args.executed_only,
            &zm_model::device::open(args.policy.device)?,
        )?;
        eprintln!(
            "wrote action {:?} to {}",
            prediction.shape,
            output.display()
        );
        return Ok(());
    }
    let (Some(current), Some(goal), Some(pose)) = (&args.current, &args.goal, &args.pose) else {
        return Err(InferError::Usage(
            "give --inputs and --output, or --current, --goal and --pose".into(),
        ));
    };
    let options: LoadOptions = args.policy.load_options()?;
    let policy = Policy::load_with(&args.checkpoint, &options)?;
    let pose = args::pose(*pose, args.euler);
    let chunk = policy.predict(&load_rgb(current)?, &load_rgb(goal)?, &pose)?;
    let text = serde_json::to_string_pretty(&chunk.to_json())
        .map_err(|e| InferError::Usage(e.to_string()))?;
    match &args.json {
        Some(path) => std::fs::write(path, text + "\n").map_err(|source| InferError::Io {
            path: path.clone(),
            source,
        }),
        None => {
            println!("{text}");
            Ok(())
        }
    }
}

/// `ActionRepr` names for clap.
pub fn repr(text: &str) -> Result<ActionRepr, String> {
    text.parse::<ActionRepr>().map_err(|e| e.to_string())
}
