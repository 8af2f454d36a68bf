//! The simulator: an ideal-tracking arm (every commanded configuration is reached) in a
//! randomized kitchen from `zm-datasets`, seen by a camera rendered with the same renderer as
//! the synthetic human videos, with a gripper drawn instead of a hand.

pub mod config;
pub mod hold;
pub mod object_placement;
pub mod object_scene;
pub mod object_task;
pub mod placement;
pub mod sim_robot;
pub mod subject;
pub mod task;

pub use hold::{Follow, Hold};
pub use object_scene::{Closing, ObjectScene, Release};
pub use object_task::{ObjectJudge, ObjectProgress};
pub use placement::Placement;
pub use sim_robot::{SimConfig, SimError, SimRobot, scripted_step};
pub use task::{SimTask, TaskError, skill_from_task};
