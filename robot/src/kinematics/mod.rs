//! Serial-arm kinematics with the arm as data: a description file (modified DH or product of
//! exponentials) gives forward kinematics, the geometric Jacobian and damped-least-squares IK
//! with joint limits. A third arm is a new JSON file, not new code.

pub mod arm;
pub mod chain;
pub mod ik;

pub use arm::{ArmError, ArmModel, ChainSpec, DhLink, JointSpec, PoseSpec, Screw};
pub use chain::{ForwardKinematics, JointAxis};
pub use ik::{IkError, IkOptions, IkSolution};
