//! Streaming writer of a curated dataset: samples go to parquet in row groups as they arrive,
//! frames go straight to JPEG files, statistics accumulate on the way, and the directory is
//! renamed into place only when complete.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{BooleanBuilder, FixedSizeListBuilder, Float32Builder};
use arrow_array::{ArrayRef, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use image::RgbImage;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::manifest::{ClipInfo, DatasetStats, MANIFEST_FILE, Manifest, SAMPLES_FILE};
use super::stats::StatsAccumulator;
use super::{DatasetError, FORMAT_VERSION, sha256_file};
use crate::taxonomy::Skill;
use zm_core::action::ActionRepr;

/// Rows per parquet row group: the unit the lazy reader loads.
pub const ROW_GROUP_ROWS: usize = 1024;

/// One sample as written.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRow {
    pub clip: u32,
    pub frame: u64,
    pub state: [f32; 6],
    /// `chunk × 6` values, step-major.
    pub action: Vec<f32>,
    pub action_is_pad: Vec<bool>,
    /// The current image, relative to the dataset root.
    pub image: String,
}

/// What the manifest says about how the data were made; the writer fills in the rest.
#[derive(Debug, Clone)]
pub struct DatasetSpec {
    pub skill: Skill,
    pub action_repr: ActionRepr,
    pub chunk: usize,
    pub stride: usize,
    pub sfm: bool,
    pub image_size: (u32, u32),
    pub provenance: serde_json::Value,
}

pub struct DatasetWriter {
    final_dir: PathBuf,
    staging: PathBuf,
    spec: DatasetSpec,
    parquet: ArrowWriter<File>,
    schema: Arc<Schema>,
    pending: Vec<SampleRow>,
    samples: u64,
    clips: Vec<ClipInfo>,
    state_stats: StatsAccumulator,
    action_stats: StatsAccumulator,
    overwrite: bool,
}

impl DatasetWriter {
    /// Starts a dataset that will appear at `final_dir` when [`Self::finish`] succeeds.
    pub fn create(
        final_dir: &Path,
        spec: DatasetSpec,
        overwrite: bool,
    ) -> Result<Self, DatasetError> {
        if final_dir.exists() && !overwrite {
            return Err(DatasetError::Exists {
                path: final_dir.to_path_buf(),
            });
        }
        let staging = staging_dir(final_dir)?;
        for sub in ["frames", "goals"] {
            let d = staging.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| DatasetError::io(&d, e))?;
        }
        let schema = Arc::new(sample_schema(spec.chunk));
        let path = staging.join(SAMPLES_FILE);
        let file = File::create(&path).map_err(|e| DatasetError::io(&path, e))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
            .build();
        let parquet = ArrowWriter::try_new(file, schema.clone(), Some(props))
            .map_err(|e| DatasetError::parquet(&path, e))?;
        Ok(Self {
            final_dir: final_dir.to_path_buf(),
            staging,
            state_stats: StatsAccumulator::new(6),
            action_stats: StatsAccumulator::new(spec.chunk * 6),
            spec,
            parquet,
            schema,
            pending: Vec::new(),
            samples: 0,
            clips: Vec::new(),
            overwrite,
        })
    }

    /// Where files of the dataset are being written now; paths given to the writer are relative
    /// to this root.
    pub fn root(&self) -> &Path {
        &self.staging
    }

    pub fn spec(&self) -> &DatasetSpec {
        &self.spec
    }

    /// Saves an image as JPEG at `relative` (resized to the dataset size if needed).
    pub fn write_image(
        root: &Path,
        relative: &str,
        image: &RgbImage,
        size: (u32, u32),
    ) -> Result<(), DatasetError> {
        let path = root.join(relative);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
        }
        let resized;
        let image = if image.dimensions() == size {
            image
        } else {
            resized = image::imageops::resize(
                image,
                size.0,
                size.1,
                image::imageops::FilterType::Triangle,
            );
            &resized
        };
        let file = File::create(&path).map_err(|e| DatasetError::io(&path, e))?;
        let mut out = std::io::BufWriter::new(file);
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 92)
            .encode_image(image)
            .map_err(|e| DatasetError::Image {
                path: path.clone(),
                message: e.to_string(),
            })
    }

    /// Adds one finished clip and its samples.
    pub fn add_clip(
        &mut self,
        mut clip: ClipInfo,
        rows: Vec<SampleRow>,
    ) -> Result<(), DatasetError> {
        clip.clip_index = self.clips.len() as u32;
        clip.samples = rows.len() as u64;
        for mut row in rows {
            row.clip = clip.clip_index;
            self.push_stats(&row);
            self.pending.push(row);
        }
        self.clips.push(clip);
        if self.pending.len() >= ROW_GROUP_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    fn push_stats(&mut self, row: &SampleRow) {
        let state: Vec<f64> = row.state.iter().map(|&v| f64::from(v)).collect();
        self.state_stats.push(&state);
        // Padded steps repeat the last pose; counting them would bias the per-step statistics
        // toward the clip ends, so a chunk with padding contributes its real steps only.
        if !row.action_is_pad.iter().any(|&p| p) {
            let action: Vec<f64> = row.action.iter().map(|&v| f64::from(v)).collect();
            self.action_stats.push(&action);
        }
        self.samples += 1;
    }

    fn flush(&mut self) -> Result<(), DatasetError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let rows = std::mem::take(&mut self.pending);
        let batch = to_batch(&self.schema, self.spec.chunk, &rows)
            .map_err(|e| DatasetError::parquet(&self.staging.join(SAMPLES_FILE), e))?;
        self.parquet
            .write(&batch)
            .map_err(|e| DatasetError::parquet(&self.staging.join(SAMPLES_FILE), e))
    }

    /// Closes the parquet file, checksums every file, writes the manifest and renames the
    /// dataset into place. Returns the manifest.
    pub fn finish(mut self) -> Result<Manifest, DatasetError> {
        self.flush()?;
        let samples_path = self.staging.join(SAMPLES_FILE);
        self.parquet
            .close()
            .map_err(|e| DatasetError::parquet(&samples_path, e))?;
        let manifest = Manifest {
            format_version: FORMAT_VERSION,
            skill: self.spec.skill,
            action_repr: self.spec.action_repr,
            chunk: self.spec.chunk,
            stride: self.spec.stride,
            sfm: self.spec.sfm,
            image_width: self.spec.image_size.0,
            image_height: self.spec.image_size.1,
            samples: self.samples,
            clips: self.clips,
            stats: DatasetStats {
                state: self.state_stats.finish(),
                action: self.action_stats.finish(),
            },
            files: checksums(&self.staging)?,
            provenance: self.spec.provenance.clone(),
        };
        let manifest_path = self.staging.join(MANIFEST_FILE);
        let json = serde_json::to_vec_pretty(&manifest).map_err(|e| DatasetError::Field {
            path: manifest_path.clone(),
            field: "manifest".into(),
            message: e.to_string(),
        })?;
        std::fs::write(&manifest_path, json).map_err(|e| DatasetError::io(&manifest_path, e))?;
        replace_dir(&self.staging, &self.final_dir, self.overwrite)?;
        Ok(manifest)
    }
}

/// A fresh, empty sibling of `final_dir` to build in (`.NAME.partial-PID`), so `final_dir` only
/// ever holds a complete dataset.
pub(crate) fn staging_dir(final_dir: &Path) -> Result<PathBuf, DatasetError> {
    let parent = final_dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
    let name = final_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
    }
    std::fs::create_dir_all(&staging).map_err(|e| DatasetError::io(&staging, e))?;
    Ok(staging)
}

/// Moves `staging` to `target` ([`zm_core::atomic::replace_dir`]: an existing target, only with
/// `overwrite`, is moved aside first and deleted after, so at every instant one complete dataset
/// sits at `target` or at its aside).
fn replace_dir(staging: &Path, target: &Path, overwrite: bool) -> Result<(), DatasetError> {
    if target.exists() && !overwrite {
        return Err(DatasetError::Exists {
            path: target.to_path_buf(),
        });
    }
    zm_core::atomic::replace_dir(staging, target).map_err(|e| DatasetError::io(target, e))
}

fn checksums(root: &Path) -> Result<BTreeMap<String, String>, DatasetError> {
    use rayon::prelude::*;
    let mut files = Vec::new();
    collect_files(root, root, &mut files)?;
    let sums: Result<Vec<_>, _> = files
        .par_iter()
        .map(|rel| sha256_file(&root.join(rel)).map(|s| (rel.clone(), s)))
        .collect();
    Ok(sums?.into_iter().collect())
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<(), DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        let path = entry.path();
        if path.is_dir() {
            collect_files(root, &path, out)?;
        } else if path.file_name().is_some_and(|n| n != MANIFEST_FILE) {
            let rel = path.strip_prefix(root).unwrap_or(&path);
            out.push(rel.to_string_lossy().replace('\\', "/"));
        }
    }
    Ok(())
}

pub(super) fn sample_schema(chunk: usize) -> Schema {
    let list = |item: DataType, n: usize| {
        DataType::FixedSizeList(Arc::new(Field::new("item", item, true)), n as i32)
    };
    Schema::new(vec![
        Field::new("clip", DataType::UInt32, false),
        Field::new("frame", DataType::UInt64, false),
        Field::new("state", list(DataType::Float32, 6), false),
        Field::new("action", list(DataType::Float32, chunk * 6), false),
        Field::new("action_is_pad", list(DataType::Boolean, chunk), false),
        Field::new("image", DataType::Utf8, false),
    ])
}

fn to_batch(
    schema: &Arc<Schema>,
    chunk: usize,
    rows: &[SampleRow],
) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let mut state = FixedSizeListBuilder::new(Float32Builder::new(), 6);
    let mut action = FixedSizeListBuilder::new(Float32Builder::new(), (chunk * 6) as i32);
    let mut is_pad = FixedSizeListBuilder::new(BooleanBuilder::new(), chunk as i32);
    for row in rows {
        state.values().append_slice(&row.state);
        state.append(true);
        action.values().append_slice(&row.action);
        action.append(true);
        for &p in &row.action_is_pad {
            is_pad.values().append_value(p);
        }
        is_pad.append(true);
    }
    let columns: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from_iter_values(rows.iter().map(|r| r.clip))),
        Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.frame))),
        Arc::new(state.finish()),
        Arc::new(action.finish()),
        Arc::new(is_pad.finish()),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.image.as_str()),
        )),
    ];
    RecordBatch::try_new(schema.clone(), columns)
}
