//! The episode log: an MCAP file of JSON messages under Foxglove's JSON schemas, so a run opens
//! directly in Foxglove.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransform` | base→camera and base→tcp |
//! | `/camera/color` | `foxglove.CompressedImage` | the RGB frame, JPEG |
//! | `/camera/depth` | `foxglove.RawImage` | metric depth, `32FC1`, NaN where none |
//! | `/camera/calibration` | `foxglove.CameraCalibration` | the intrinsics |
//! | `/policy/pred_poses` | `foxglove.PosesInFrame` | each predicted chunk (wrist poses, camera frame) |
//! | `/policy/exec_poses` | `foxglove.PosesInFrame` | each executed TCP pose (base frame) |
//! | `/grasp/candidates` | `foxglove.SceneUpdate` | grasp candidates as gripper boxes, the chosen one green |
//! | `/grasp/contact` | `foxglove.PoseInFrame` | the lifted affordance point |
//! | `/safety/events` | `foxglove.Log` | refusals and stops, with their reason |
//!
//! A metadata record named `episode` carries the task, the checkpoint, the outcome and the run's
//! settings (seed included).
//!
//! The file is written under a hidden temporary name and renamed to its own when the log ends;
//! a killed run's temporary file reads up to its last complete chunk ([`read_partial`]).

pub mod episode_log;
pub mod foxglove;
pub mod reader;
mod record_check;
pub mod schemas;

pub use episode_log::{EpisodeLog, LogError, TOPICS};
pub use reader::{LogSummary, PartialLog, read_back, read_partial, unfinished_logs};
