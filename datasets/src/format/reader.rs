//! Lazy reader of a curated dataset: the manifest is read at open, samples one parquet row group
//! at a time, images only when asked for.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use arrow_array::RecordBatch;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, UInt32Type, UInt64Type};
use image::RgbImage;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::metadata::ParquetMetaData;

use super::manifest::{MANIFEST_FILE, Manifest, SAMPLES_FILE};
use super::writer::sample_schema;
use super::{DatasetError, SampleRow, sha256_file};

/// A sample with its paths resolved against the dataset root.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub row: SampleRow,
    pub image_path: PathBuf,
    pub goal_path: PathBuf,
}

pub struct DatasetReader {
    root: PathBuf,
    manifest: Manifest,
    metadata: Arc<ParquetMetaData>,
    /// First sample index of each row group.
    group_starts: Vec<u64>,
    cache: Mutex<Option<(usize, Arc<Vec<SampleRow>>)>>,
}

impl DatasetReader {
    /// Opens a dataset: reads and checks the manifest and the parquet footer. Samples stay on disk.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        if !root.join(MANIFEST_FILE).exists() {
            return Err(DatasetError::Field {
                path: root.to_path_buf(),
                field: MANIFEST_FILE.into(),
                message: "not a curated dataset (no manifest.json); make one with `zm-data curate`"
                    .into(),
            });
        }
        let manifest = Manifest::read(root)?;
        let path = root.join(SAMPLES_FILE);
        let file = File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file)
            .map_err(|e| DatasetError::parquet(&path, e))?;
        let expected = sample_schema(manifest.chunk);
        if builder.schema().fields() != expected.fields() {
            return Err(DatasetError::Field {
                path,
                field: "schema".into(),
                message: format!("columns do not match a chunk-{} dataset", manifest.chunk),
            });
        }
        let metadata = builder.metadata().clone();
        let mut group_starts = Vec::with_capacity(metadata.num_row_groups());
        let mut total = 0u64;
        for g in metadata.row_groups() {
            group_starts.push(total);
            total += g.num_rows() as u64;
        }
        if total != manifest.samples {
            return Err(DatasetError::Field {
                path,
                field: "rows".into(),
                message: format!(
                    "{total} rows, but the manifest says {} samples",
                    manifest.samples
                ),
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            manifest,
            metadata,
            group_starts,
            cache: Mutex::new(None),
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    pub fn len(&self) -> u64 {
        self.manifest.samples
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Recomputes every file's checksum against the manifest.
    pub fn verify(&self) -> Result<(), DatasetError> {
        use rayon::prelude::*;
        self.manifest.files.par_iter().try_for_each(|(rel, sum)| {
            let path = self.root.join(rel);
            if &sha256_file(&path)? == sum {
                Ok(())
            } else {
                Err(DatasetError::Checksum { path })
            }
        })
    }

    /// The sample at `index`, reading its row group from disk unless it is the cached one.
    pub fn get(&self, index: u64) -> Result<Sample, DatasetError> {
        if index >= self.len() {
            return Err(DatasetError::OutOfRange {
                path: self.root.clone(),
                index,
                len: self.len(),
            });
        }
        let group = self.group_starts.partition_point(|&s| s <= index) - 1;
        let rows = self.row_group(group)?;
        let row = rows[(index - self.group_starts[group]) as usize].clone();
        let goal = self
            .manifest
            .clips
            .get(row.clip as usize)
            .map(|c| c.goal_image.clone())
            .ok_or_else(|| DatasetError::Field {
                path: self.root.join(SAMPLES_FILE),
                field: format!("clip (row {index})"),
                message: format!("clip {} is not in the manifest", row.clip),
            })?;
        Ok(Sample {
            image_path: self.root.join(&row.image),
            goal_path: self.root.join(goal),
            row,
        })
    }

    /// Every sample of every row group, in order, one group in memory at a time.
    pub fn iter(&self) -> impl Iterator<Item = Result<SampleRow, DatasetError>> + '_ {
        (0..self.group_starts.len()).flat_map(move |g| match self.row_group(g) {
            Ok(rows) => (0..rows.len())
                .map(|i| Ok(rows[i].clone()))
                .collect::<Vec<_>>(),
            Err(e) => vec![Err(e)],
        })
    }

    fn row_group(&self, group: usize) -> Result<Arc<Vec<SampleRow>>, DatasetError> {
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((g, rows)) = cache.as_ref()
            && *g == group
        {
            return Ok(rows.clone());
        }
        let rows = Arc::new(self.read_group(group)?);
        *cache = Some((group, rows.clone()));
        Ok(rows)
    }

    fn read_group(&self, group: usize) -> Result<Vec<SampleRow>, DatasetError> {
        let path = self.root.join(SAMPLES_FILE);
        let file = File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
        let options = parquet::arrow::arrow_reader::ArrowReaderOptions::new();
        let meta = parquet::arrow::arrow_reader::ArrowReaderMetadata::try_new(
            self.metadata.clone(),
            options,
        )
        .map_err(|e| DatasetError::parquet(&path, e))?;
        let reader = ParquetRecordBatchReaderBuilder::new_with_metadata(file, meta)
            .with_row_groups(vec![group])
            .build()
            .map_err(|e| DatasetError::parquet(&path, e))?;
        // The parquet crate (60.2) panics on some damaged pages (a dictionary-encoded page with
        // no dictionary page before it) instead of returning an error; a damaged file must
        // still be refused with its name, so that panic is turned into the file's error.
        let batches = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            reader.collect::<Result<Vec<_>, _>>()
        }))
        .map_err(|_| DatasetError::parquet(&path, "damaged page (the parquet decoder panicked)"))?
        .map_err(|e| DatasetError::parquet(&path, e))?;
        let mut rows = Vec::new();
        for batch in &batches {
            decode_batch(batch, self.manifest.chunk, &mut rows)
                .map_err(|m| DatasetError::parquet(&path, m))?;
        }
        let clips = self.manifest.clips.len();
        if let Some(i) = rows.iter().position(|r| r.clip as usize >= clips) {
            return Err(DatasetError::Field {
                path,
                field: format!("clip (row {} of row group {group})", i),
                message: format!("clip {} is not in the manifest", rows[i].clip),
            });
        }
        Ok(rows)
    }

    /// Loads an image of the dataset.
    pub fn load_image(path: &Path) -> Result<RgbImage, DatasetError> {
        image::open(path)
            .map(|i| i.to_rgb8())
            .map_err(|e| DatasetError::Image {
                path: path.to_path_buf(),
                message: e.to_string(),
            })
    }
}

fn decode_batch(batch: &RecordBatch, chunk: usize, out: &mut Vec<SampleRow>) -> Result<(), String> {
    let col = |name: &str| {
        batch
            .column_by_name(name)
            .ok_or_else(|| format!("missing column '{name}'"))
    };
    let clip = col("clip")?
        .as_primitive_opt::<UInt32Type>()
        .ok_or("column 'clip' is not u32")?;
    let frame = col("frame")?
        .as_primitive_opt::<UInt64Type>()
        .ok_or("column 'frame' is not u64")?;
    let state = col("state")?
        .as_fixed_size_list_opt()
        .ok_or("column 'state' is not a list")?;
    let action = col("action")?
        .as_fixed_size_list_opt()
        .ok_or("column 'action' is not a list")?;
    let is_pad = col("action_is_pad")?
        .as_fixed_size_list_opt()
        .ok_or("column 'action_is_pad' is not a list")?;
    let image = col("image")?
        .as_string_opt::<i32>()
        .ok_or("column 'image' is not a string")?;
    let state_values = state
        .values()
        .as_primitive_opt::<Float32Type>()
        .ok_or("state values are not f32")?;
    let action_values = action
        .values()
        .as_primitive_opt::<Float32Type>()
        .ok_or("action values are not f32")?;
    let pad_values = is_pad
        .values()
        .as_boolean_opt()
        .ok_or("action_is_pad values are not bool")?;
    let width = chunk * 6;
    let rows = batch.num_rows();
    if state_values.len() < rows * 6
        || action_values.len() < rows * width
        || pad_values.len() < rows * chunk
    {
        return Err("list columns are shorter than their rows".into());
    }
    for i in 0..rows {
        let mut s = [0f32; 6];
        s.copy_from_slice(&state_values.values()[i * 6..i * 6 + 6]);
        let a = &action_values.values()[i * width..(i + 1) * width];
        if !s.iter().chain(a).all(|v| v.is_finite()) {
            return Err(format!("row {i}: a non-finite state or action value"));
        }
        out.push(SampleRow {
            clip: clip.value(i),
            frame: frame.value(i),
            state: s,
            action: a.to_vec(),
            action_is_pad: (i * chunk..(i + 1) * chunk)
                .map(|j| pad_values.value(j))
                .collect(),
            image: image.value(i).to_string(),
        });
    }
    Ok(())
}
