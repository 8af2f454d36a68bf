//! zm-model: the networks of ZeroMimic (ACT and Diffusion Policy on a ResNet-18 trunk), the
//! LeRobot checkpoint importers, the project's own checkpoint format, and the fill formula the
//! parity tests share with the PyTorch peer.

pub mod act;
pub mod arch;
mod channels_last;
pub mod checkpoint;
pub mod diffusion;
pub mod dropout;
pub mod fast_block;
pub mod fast_conv;
pub mod fast_stem;
pub mod lerobot;
pub mod parity;
pub mod resnet;
pub mod row_linear;

pub use arch::Arch;
