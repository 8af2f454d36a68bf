//! zm-model: the networks of ZeroMimic (ACT and Diffusion Policy on a ResNet-18 trunk), the
//! LeRobot checkpoint importers, the project's own checkpoint format, and the fill formula the
//! parity tests share with the PyTorch peer. The networks' math meets the CPU kernels
//! (zm-kernels) at one seam, [`ops`].

pub mod act;
pub mod arch;
pub mod checkpoint;
pub mod diffusion;
pub mod lerobot;
pub mod ops;
pub mod parity;
pub mod resnet;

pub use arch::Arch;

/// The CPU kernels under [`ops`] (the `kernels` feature).
#[cfg(feature = "kernels")]
pub use zm_kernels as kernels;
