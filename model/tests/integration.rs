//! The crate's integration tests, one module per concern, linked into one test binary so a
//! workspace test run links a few binaries rather than dozens.

mod act_checkpoint;
mod act_import;
mod act_model;
mod act_parity;
mod act_timing;
mod attention_core;
mod bias_relu_dropout;
mod dp_import;
mod dp_parity;
mod dp_policy;
mod dp_scheduler;
mod fast_block;
mod fast_conv;
mod residual_norm;
mod row_linear;
mod support;
