//! The `Robot` trait every arm backend implements (the simulator, the TCP bridge, test fakes),
//! and the observations it returns.

use image::RgbImage;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_world::render::{DepthMap, LabelMap};

/// The arm's state.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotState {
    pub q: Vec<f64>,
    /// TCP in the base frame.
    pub t_b_tcp: Pose,
    pub gripper: GripperState,
    /// The robot's clock, nanoseconds since the episode began.
    pub time_ns: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperState {
    /// Opening between the fingers, metres.
    pub width: f64,
    /// Whether the last command was a close.
    pub closed: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GripperCommand {
    Open,
    Close,
}

/// A metric depth image: camera-frame z per pixel, metres, row-major; non-finite or ≤ 0 where
/// nothing was measured.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl DepthImage {
    /// `None` outside the image or where there is no valid depth.
    pub fn get(&self, x: u32, y: u32) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let z = self.data[y as usize * self.width as usize + x as usize];
        (z.is_finite() && z > 0.0).then_some(z)
    }

    pub fn from_depth_map(depth: &DepthMap) -> DepthImage {
        DepthImage {
            width: depth.width(),
            height: depth.height(),
            data: depth.as_slice().to_vec(),
        }
    }
}

/// One camera observation.
#[derive(Debug, Clone)]
pub struct CameraFrame {
    pub rgb: RgbImage,
    pub depth: DepthImage,
    pub intrinsics: Intrinsics,
    /// Per-pixel scene labels where the source knows them (the simulator); real cameras have none.
    pub labels: Option<LabelMap>,
    pub time_ns: u64,
}

/// How far the simulated task has come (only a simulator knows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskProgress {
    /// The task's measure now: the articulated joint's position (m or rad), or the object
    /// skill's criterion measure (see `sim::object_task`).
    pub measure: f64,
    /// 0 at the start, 1 at the goal.
    pub fraction: f64,
    pub success: bool,
    /// Whether the gripper holds the task's handle.
    pub holding_target: bool,
    /// Steps in which the gripper pushed against the joint's constraint.
    pub resisted_steps: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("robot connection: {0}")]
    Connection(String),
    #[error("robot refused the command: {0}")]
    Refused(String),
    #[error("robot protocol: {0}")]
    Protocol(String),
    #[error("robot is stopped: {0}")]
    Stopped(String),
    #[error("robot camera: {0}")]
    Camera(String),
    #[error("not supported by this robot: {0}")]
    Unsupported(String),
}

/// An arm with a parallel gripper and a calibrated camera.
pub trait Robot {
    /// A short name for logs ("sim", "bridge").
    fn name(&self) -> &str;
    fn state(&mut self) -> Result<RobotState, RobotError>;
    /// Moves to joint configuration `q` over `duration_s`.
    fn move_joints(&mut self, q: &[f64], duration_s: f64) -> Result<RobotState, RobotError>;
    /// Moves the TCP to `t_b_tcp` (base frame) over `duration_s`, the robot solving IK itself.
    /// The executor does not use it: it sends joints it has checked.
    fn move_tcp(&mut self, t_b_tcp: &Pose, duration_s: f64) -> Result<RobotState, RobotError>;
    fn gripper(&mut self, command: GripperCommand) -> Result<GripperState, RobotError>;
    fn capture(&mut self) -> Result<CameraFrame, RobotError>;
    /// Stops all motion now. Further motion commands fail until the robot is restarted.
    fn stop(&mut self, reason: &str) -> Result<(), RobotError>;
    /// The simulated task's progress; `None` on real robots.
    fn task_progress(&mut self) -> Option<TaskProgress> {
        None
    }
}
