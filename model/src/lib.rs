//! zm-model: the networks of ZeroMimic (ACT and Diffusion Policy on a ResNet-18 trunk), the
//! LeRobot checkpoint importers, the project's own checkpoint format, and the fill formula the
//! benchmarks and parity fixtures share with the PyTorch peer ([`fill`]). The networks' math
//! meets the CPU kernels (zm-kernels) at one seam, [`ops`].
//!
//! Without the default `std` feature the crate is `no_std` + `alloc`: the networks, the
//! checkpoint configs and [`checkpoint::from_static`] build for a bare-metal target on burn's
//! flex backend; the file I/O and the LeRobot importers need `std`.

#![cfg_attr(not(feature = "std"), no_std)]

extern crate alloc;

pub mod act;
pub mod arch;
pub mod checkpoint;
#[cfg(feature = "std")]
pub mod device;
pub mod diffusion;
pub mod fill;
#[cfg(feature = "std")]
pub mod lerobot;
mod math;
pub mod ops;
#[cfg(feature = "std")]
pub mod pretrained;
pub mod resnet;

pub use arch::Arch;

/// The CPU kernels under [`ops`] (the `kernels` feature).
#[cfg(feature = "kernels")]
pub use zm_kernels as kernels;
