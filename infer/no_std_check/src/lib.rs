//! `#![no_std]` + `alloc` check of the inference core on burn's flex backend (no std, no
//! autodiff): the operations of the ACT inference path, a forward built from them, and the
//! `relT+relO` action decode, all compiled without the standard library.
//!
//! With the `model-sources` feature the crate also compiles zm-model's own ResNet-18 and ACT
//! sources unchanged (`model/src/resnet.rs`, `model/src/act/`). That fails today; the compiler
//! errors are the list of what zm-model needs for no_std (`Vec`/`vec!`/`String` from `alloc`,
//! `core::f64::consts`, and f64 `sin`/`cos`/`powf`/`sqrt`, which core lacks without `libm`).

#![no_std]

extern crate alloc;

pub mod decode;
pub mod net;

#[cfg(feature = "model-sources")]
#[path = "../../../model/src/resnet.rs"]
pub mod resnet;

#[cfg(feature = "model-sources")]
#[path = "../../../model/src/act/mod.rs"]
pub mod act;
