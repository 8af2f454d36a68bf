//! zm-core: the vocabulary every other crate shares, with no I/O dependencies.
//!
//! - [`pose`]: rigid poses and the COLMAP / Euler / rotation-vector conversions;
//! - [`camera`]: pinhole intrinsics with OpenCV distortion;
//! - [`action`]: action representations, encoding futures into chunks and decoding them back;
//! - [`seed`]: the one seed mixer (splitmix64) and the named salts that keep streams apart;
//! - [`atomic`] (feature `std`): writing a file so that a reader never sees half of it.
//!
//! Everything but [`atomic`] is `no_std` + `alloc`, so the embedded inference build links it.

#![no_std]

extern crate alloc;
#[cfg(any(feature = "std", test))]
extern crate std;

pub mod action;
#[cfg(feature = "std")]
pub mod atomic;
pub mod camera;
pub mod pose;
pub mod seed;

pub use action::{Action, ActionRepr, Chunk, DEFAULT_CHUNK, UnknownActionRepr};
pub use camera::Intrinsics;
pub use pose::Pose;
