//! The crate's integration tests, one module per concern, linked into one test binary so a
//! workspace test run links a few binaries rather than dozens.

mod common;
mod embedded;
mod fast_act;
mod image_cli;
mod lerobot_repr;
mod obs_history;
mod policy_api;
mod predict_cli;
