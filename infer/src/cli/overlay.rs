//! `zm-infer overlay`: predict from two image files and a pose, draw the trajectory on the
//! current frame.

use std::path::PathBuf;

use clap::Args;
use zm_core::camera::Intrinsics;
use zm_infer::overlay::{OverlayStyle, default_intrinsics, draw_trajectory, read_camera_json};
use zm_infer::preprocess::load_rgb;
use zm_infer::{InferError, Policy};

use super::args;
use super::options::PolicyArgs;

#[derive(Debug, Args)]
pub struct OverlayArgs {
    /// Checkpoint directory (either format).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Current camera frame; the drawing goes on it, at its own size.
    #[arg(long)]
    current: PathBuf,
    /// Goal frame.
    #[arg(long)]
    goal: PathBuf,
    /// Wrist pose in the current camera frame: x,y,z (m), rx,ry,rz (rotation vector, rad).
    #[arg(long, value_parser = args::pose_values, allow_hyphen_values = true)]
    pose: [f64; 6],
    /// The pose's last three values are extrinsic xyz Euler angles (ZeroMimic qpos).
    #[arg(long)]
    euler: bool,
    /// Pinhole intrinsics fx,fy,cx,cy in pixels of the current frame (default f = 0.55 · width,
    /// centred principal point).
    #[arg(long, value_parser = args::intrinsics, conflicts_with = "camera")]
    intrinsics: Option<[f64; 4]>,
    /// COLMAP-style camera JSON (`{"camera": {"model", "width", "height", "params"}}`).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Draw on the current frame enlarged by this factor (legibility of small frames).
    #[arg(long, default_value_t = 1)]
    scale: u32,
    /// Also write the chunk as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[command(flatten)]
    policy: PolicyArgs,
}

pub fn run(args: OverlayArgs) -> Result<(), InferError> {
    let policy = Policy::load_with(&args.checkpoint, &args.policy.load_options()?)?;
    let current = load_rgb(&args.current)?;
    let goal = load_rgb(&args.goal)?;
    let pose = args::pose(args.pose, args.euler);
    let chunk = policy.predict(&current, &goal, &pose)?;
    let (w, h) = current.dimensions();
    let intrinsics = match (&args.camera, args.intrinsics) {
        (Some(path), _) => read_camera_json(path)?,
        (None, Some([fx, fy, cx, cy])) => Intrinsics::pinhole(w, h, fx, fy, cx, cy),
        (None, None) => default_intrinsics(w, h),
    };
    if !(1..=8).contains(&args.scale) {
        return Err(InferError::Usage("--scale must be 1 to 8".into()));
    }
    let canvas = if args.scale == 1 {
        current
    } else {
        let filter = image::imageops::FilterType::CatmullRom;
        image::imageops::resize(&current, w * args.scale, h * args.scale, filter)
    };
    // The intrinsics describe the current frame; draw_trajectory rescales them to the canvas.
    let style = OverlayStyle::for_image(&canvas);
    let drawn = draw_trajectory(&canvas, &intrinsics, &pose, &chunk.poses, &style);
    drawn
        .save(&args.out)
        .map_err(|e| InferError::Usage(format!("{}: {e}", args.out.display())))?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&chunk.to_json())
            .map_err(|e| InferError::Usage(e.to_string()))?;
        std::fs::write(path, text + "\n").map_err(|source| InferError::Io {
            path: path.clone(),
            source,
        })?;
    }
    eprintln!(
        "drew {} predicted poses on {} → {}",
        chunk.poses.len(),
        args.current.display(),
        args.out.display()
    );
    Ok(())
}
