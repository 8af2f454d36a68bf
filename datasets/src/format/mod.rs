//! The curated dataset on disk.
//!
//! ```text
//! DATASET/
//!   manifest.json      version, skill, action representation, stats, clips, file checksums
//!   samples.parquet    one row per sample: clip, frame, state[6], action[chunk×6], action_is_pad[chunk], image
//!   frames/<clip>/frame_XXXXXXXXXX.jpg   current images, resized to the dataset size (456×256)
//!   goals/<clip>.jpg   the goal image of each clip (its last kept frame)
//!   report.json        the curation report: what was kept, what was dropped and why
//! ```
//!
//! A dataset is built in a sibling temp directory and renamed into place, so a reader never sees
//! a half-written one. Samples are read lazily, one parquet row group at a time, so the number of
//! samples is bounded by disk, not memory.

mod manifest;
mod reader;
mod stats;
mod writer;

use std::path::{Path, PathBuf};

pub use manifest::{
    ClipInfo, DatasetStats, FORMAT_VERSION, MANIFEST_FILE, MAX_CHUNK, Manifest, REPORT_FILE,
    SAMPLES_FILE,
};
pub use reader::{DatasetReader, Sample};
pub use stats::{FeatureStats, StatsAccumulator};
pub(crate) use writer::staging_dir;
pub use writer::{DatasetSpec, DatasetWriter, ROW_GROUP_ROWS, SampleRow};

/// The size frames are stored at: EPIC-KITCHENS' own frame size.
pub const DEFAULT_IMAGE_SIZE: (u32, u32) = (456, 256);

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: field '{field}': {message}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("{}: dataset format version {found}, this build reads version {expected}", path.display())]
    Version {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    #[error("{}: already exists (pass --force to replace it)", path.display())]
    Exists { path: PathBuf },
    #[error("{}: checksum mismatch (the file changed after curation)", path.display())]
    Checksum { path: PathBuf },
    #[error("{}: {message}", path.display())]
    Parquet { path: PathBuf, message: String },
    #[error("{}: sample {index} out of range (dataset has {len})", path.display())]
    OutOfRange { path: PathBuf, index: u64, len: u64 },
    #[error("{}: cannot decode image: {message}", path.display())]
    Image { path: PathBuf, message: String },
    #[error("{}: video: {message}", path.display())]
    Video { path: PathBuf, message: String },
}

impl DatasetError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn video(path: &Path, e: impl ToString) -> Self {
        DatasetError::Video {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }

    pub(crate) fn parquet(path: &Path, e: impl ToString) -> Self {
        DatasetError::Parquet {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

/// SHA-256 of a file, streamed.
pub fn sha256_file(path: &Path) -> Result<String, DatasetError> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let mut file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf).map_err(|e| DatasetError::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex::encode(hasher.finalize()))
}
