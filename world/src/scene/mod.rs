//! The kitchen scene shared by the synthetic human-video generator and the robot simulator:
//! static furniture and clutter, articulated drawers (prismatic) and cupboard doors (revolute)
//! with handles, explicit joint state, and meshes for the renderer.

pub mod articulation;
pub mod furniture;
pub mod kitchen;
pub mod labels;
pub mod objects;
pub mod palette;

pub use articulation::{ArticulatedPart, Handle, Joint, JointKind, PartKind};
pub use kitchen::{Kitchen, KitchenConfig, KitchenLayout, KitchenState};
pub use palette::Palette;
