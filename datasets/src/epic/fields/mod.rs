//! EPIC-Fields: the per-video COLMAP reconstruction (one camera, the registered frames'
//! world-to-camera poses, and a sparse coloured point cloud), in SfM units of arbitrary scale.
//!
//! Not every frame is registered: [`EpicFields::images`] simply lacks the others.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::fields_json;
use crate::error::{ReadError, read_file};
use zm_core::atomic::write_atomically;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

mod summary;
mod view;

pub use summary::{BoundingBox, FieldsSummary};
pub use view::SeenPoint;

/// One EPIC-Fields file.
#[derive(Debug, Clone, PartialEq)]
pub struct EpicFields {
    /// COLMAP's camera id (1 in every released file).
    pub camera_id: i64,
    pub camera: Intrinsics,
    /// Frame number (1-based, as in `frame_0000000001.jpg`) → `T_cw`.
    pub images: BTreeMap<u64, Pose>,
    /// The sparse reconstruction, in the world frame.
    pub points: Vec<SparsePoint>,
}

/// A point of the sparse reconstruction, world frame, SfM units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SparsePoint {
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
}

/// Reads an EPIC-Fields JSON file. Errors name the file and the field (e.g.
/// `images.frame_0000000042.jpg[0]`).
pub fn read_epic_fields(path: impl AsRef<Path>) -> Result<EpicFields, ReadError> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    fields_json::parse(&bytes).map_err(|(field, e)| ReadError::field(path, field, e))
}

/// Writes an EPIC-Fields JSON file atomically (temporary file in the same folder, then rename).
/// The camera is written as `OPENCV`; non-finite numbers fail with `InvalidInput`.
pub fn write_epic_fields(path: impl AsRef<Path>, fields: &EpicFields) -> io::Result<()> {
    write_atomically(path.as_ref(), |file| fields_json::write(file, fields))
}

#[cfg(test)]
mod tests;
