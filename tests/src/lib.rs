//! End-to-end tests across the crates live in `tests/tests/`: `pipeline.rs` runs human video to a
//! logged robot episode.
