//! The crate's integration tests, one module per concern, linked into one test binary so a
//! workspace test run links a few binaries rather than dozens.

mod dataset_format;
mod expected_qpos;
mod fuzz_epic;
mod fuzz_hands;
mod synth_curate;
mod taxonomy_epic_rows;
