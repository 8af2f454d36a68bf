//! The crate's integration tests, one module per concern, linked into one test binary so a
//! workspace test run links a few binaries rather than dozens.

mod act_checkpoint;
mod act_import;
mod act_model;
mod act_parity;
mod act_timing;
mod dp_import;
mod dp_parity;
mod dp_policy;
mod dp_scheduler;
mod fuzz_checkpoint;
#[cfg(feature = "kernels")]
mod kernel_ops;
mod pretrained_trunk;
