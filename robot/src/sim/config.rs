//! What a simulated trial is configured with, and why one cannot be set up.

use zm_world::scene::{KitchenConfig, PartKind};
use zm_world::skill::SynthSkill;

use crate::gripper::GripperGeometry;
use crate::kinematics::ArmModel;

/// Knobs of a simulated trial.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub skill: SynthSkill,
    pub arm: ArmModel,
    /// Camera image size (EPIC's 456×256 by default).
    pub image_size: [u32; 2],
    /// Fraction of the start→goal travel that counts as success.
    pub success_fraction: f64,
    pub kitchen: KitchenConfig,
    pub gripper: GripperGeometry,
    pub placement_tries: usize,
    /// A held handle is lost when the commanded TCP strays this far from it (m).
    pub slip_distance: f64,
    /// Commanded motion this far off the joint's feasible motion counts as resisted (m).
    pub resist_tolerance: f64,
}

impl SimConfig {
    pub fn new(skill: SynthSkill, arm: ArmModel) -> Self {
        let gripper = GripperGeometry::with_max_width(arm.gripper_width[1]);
        Self {
            skill,
            arm,
            image_size: [456, 256],
            success_fraction: 0.5,
            kitchen: KitchenConfig {
                sections: [2, 3],
                drawers_per_stack: [1, 3],
                objects: [2, 5],
                wall_cabinets: true,
            },
            gripper,
            placement_tries: 40,
            slip_distance: 0.03,
            resist_tolerance: 0.005,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("the kitchen has no {0:?} for skill {1}")]
    NoPart(PartKind, SynthSkill),
    #[error(
        "no staging of {0} in {1} draws gave an object this arm's gripper can take (its opening range is too narrow or too wide for the skill's objects)"
    )]
    NothingToGrasp(SynthSkill, usize),
    #[error("no reachable robot placement found in {0} tries")]
    NoPlacement(usize),
    #[error("scripted grasp failed: {0}")]
    ScriptedGrasp(String),
}
