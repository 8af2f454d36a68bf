//! zm-world: the kitchen that both the human-video generator (zm-datasets) and the robot
//! simulator (zm-robot) stage.
//!
//! - [`scene`]: furniture, clutter, articulated drawers and doors with explicit joint state;
//! - [`render`]: the software renderer (RGB, metric depth, labels) and the camera's own effects;
//! - [`skill`]: the skills the world can stage, and the part or object each acts on;
//! - [`object`]: the free objects of the object skills and the paths the skills move them on;
//! - [`motion`]: minimum-jerk profiles and pose interpolation, the kinematics of a human motion;
//! - [`camera_motion`]: head wobble, look-at, and where a person's eyes stand at a part;
//! - [`hand`]: where a human grip sits in the wrist frame.

pub mod camera_motion;
pub mod hand;
pub mod motion;
pub mod object;
pub mod render;
pub mod scene;
pub mod skill;
