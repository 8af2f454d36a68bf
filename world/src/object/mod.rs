//! Free objects and the object skills: what the hand holds and what stands beside it
//! ([`shape`]), and how a skill moves the held object ([`staging`]).

pub mod shape;
pub mod staging;

pub use shape::{FreeObject, GraspBar, ObjectKind, Opening};
pub use staging::{ObjectMotion, ObjectStage, Placed, StageArea};
