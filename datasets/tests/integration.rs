//! The crate's integration tests, one module per concern, linked into one test binary so a
//! workspace test run links a few binaries rather than dozens.

mod dataset_format;
mod expected_qpos;
mod fuzz_epic;
mod fuzz_formats;
mod fuzz_hands;
mod fuzz_lerobot;
mod fuzz_video;
mod lerobot_format;
mod lerobot_video;
mod synth_curate;
mod taxonomy_epic_rows;

/// Counts each fuzz case's allocations, so the fuzz targets check memory too.
#[global_allocator]
static ALLOC: zm_test_support::fuzz::CountingAllocator = zm_test_support::fuzz::CountingAllocator;
