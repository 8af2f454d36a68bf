//! LeRobot v3.0 datasets (the format of lerobot 0.4): a curated dataset exported for LeRobot's
//! tools, and such a dataset imported back for `zm-train`.
//!
//! ```text
//! OUT/
//!   meta/info.json                          version, fps, features; the `zeromimic` block
//!   meta/stats.json                         per-feature min, max, mean, std, count, q01…q99
//!   meta/tasks.parquet                      the narrations (LeRobot's tasks)
//!   meta/episodes/chunk-000/file-000.parquet  one row per clip: length, rows, data file
//!   data/chunk-000/file-000.parquet         one row per sample (a new file past 100 MB)
//!   videos/observation.images.current/chunk-000/file-000.mp4
//!                                           with `--video h264|av1`: the current image, episodes
//!                                           one after another (a new file past 200 MB)
//! ```
//!
//! Features: `observation.state` (the 6-D wrist pose in the current camera frame),
//! `observation.images.current`, `observation.images.goal` (constant within an episode),
//! `action` (the whole `[chunk, 6]` chunk of the sample, in the dataset's representation),
//! `action_is_pad` (`[chunk]`), `source_frame` (the frame number in the source video), and
//! LeRobot's `timestamp`, `frame_index`, `episode_index`, `index`, `task_index`. Because `action`
//! already is the chunk, a LeRobot policy reads it without `delta_timestamps`.
//!
//! LeRobot has no field for the action representation, the chunk's stride or the cameras; they
//! sit in `info.json` under `zeromimic`, and an import needs them.

mod export;
mod features;
mod import;
mod info;
mod stats;
mod tables;
mod videos;

use std::collections::BTreeMap;
use std::path::Path;

pub use export::{ExportSummary, VideoMode, export};
pub use features::{ACTION, ACTION_IS_PAD, GOAL, IMAGE, SOURCE_FRAME, STATE};
pub use import::{LerobotDataset, TIMESTAMP_TOLERANCE_S, import};
pub use info::{CODEBASE_VERSION, Feature, Info, ZeromimicInfo};
pub use videos::{JPEG_QUALITY, VIDEO_PATH, VideoSpan};

use crate::format::DatasetError;

pub const INFO_FILE: &str = "meta/info.json";
pub const STATS_FILE: &str = "meta/stats.json";
pub const TASKS_FILE: &str = "meta/tasks.parquet";
pub const EPISODES_DIR: &str = "meta/episodes";
pub const DATA_DIR: &str = "data";

/// Whether `dir` holds a LeRobot dataset (of any version): it has `meta/info.json`.
pub fn is_lerobot_dataset(dir: &Path) -> bool {
    dir.join(INFO_FILE).is_file()
}

/// Every file under `root` with its size, by path relative to `root`.
fn file_sizes(root: &Path) -> Result<BTreeMap<String, u64>, DatasetError> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, u64>) -> Result<(), DatasetError> {
        for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
            let path = entry.map_err(|e| DatasetError::io(dir, e))?.path();
            if path.is_dir() {
                walk(root, &path, out)?;
            } else {
                let len = std::fs::metadata(&path)
                    .map_err(|e| DatasetError::io(&path, e))?
                    .len();
                let rel = path.strip_prefix(root).unwrap_or(&path);
                out.insert(rel.to_string_lossy().replace('\\', "/"), len);
            }
        }
        Ok(())
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out)?;
    Ok(out)
}
