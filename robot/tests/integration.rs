//! The crate's integration tests, one module per concern, linked into one test binary so a
//! workspace test run links a few binaries rather than dozens.

mod bridge;
mod episode_log;
mod eval;
mod ik_roundtrip;
mod object_skills;
mod safety_fuzz;
mod sample_files;
