//! The EPIC-KITCHENS / EPIC-Fields / hand readers, curation into a
//! training dataset, action representations, the on-disk dataset format and the synthetic
//! human-video generator.

pub mod curate;
pub mod epic;
pub mod error;
pub mod format;
pub mod hands;
pub mod lerobot;
pub mod synth;
pub mod taxonomy;
pub mod video;
