//! `--data DIR` naming a LeRobot v3.0 dataset: it is imported once into the run's folder as a
//! curated dataset (`zm_datasets::lerobot::import`), and a resumed or repeated run reuses the
//! import while the source's `meta/info.json` is unchanged.

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use zm_datasets::format::{DatasetError, DatasetReader, sha256_file};
use zm_datasets::lerobot::{self, INFO_FILE};

use super::progress::say;

/// The run-folder directory the import goes to.
pub const IMPORT_DIR: &str = "lerobot-import";
const STAMP_FILE: &str = "source.json";

/// The curated copy of the LeRobot dataset at `src`, importing it unless an import of the same
/// source is already under `out`.
pub fn ensure(src: &Path, out: &Path, progress: &ProgressBar) -> Result<PathBuf, DatasetError> {
    let root = out.join(IMPORT_DIR);
    let dataset = root.join("dataset");
    let stamp_path = root.join(STAMP_FILE);
    let stamp = serde_json::json!({
        "source": src,
        "info_sha256": sha256_file(&src.join(INFO_FILE))?,
    });
    let same_source = std::fs::read(&stamp_path)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| v == stamp);
    if same_source && DatasetReader::open(&dataset).is_ok() {
        return Ok(dataset);
    }
    say(
        progress,
        &format!(
            "--data {}: a LeRobot dataset; importing it into {}",
            src.display(),
            dataset.display()
        ),
    );
    let report = |done: u64, total: u64| {
        progress.set_length(total);
        progress.set_position(done);
    };
    lerobot::import(src, &dataset, true, &report)?;
    let bytes = serde_json::to_vec_pretty(&stamp).expect("a JSON value serializes");
    zm_core::atomic::write_bytes(&stamp_path, &bytes)
        .map_err(|e| DatasetError::io(&stamp_path, e))?;
    Ok(dataset)
}
