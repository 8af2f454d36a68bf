//! The metadata tables: `meta/episodes/…parquet` (where each episode's rows are) and
//! `meta/tasks.parquet` (the task strings, as a pandas frame indexed by the task).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type};
use arrow_array::{Array, ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::features::IMAGE;
use super::info::file_path;
use super::videos::VideoSpan;
use super::{EPISODES_DIR, TASKS_FILE};
use crate::format::DatasetError;

/// One row of the episodes table.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    pub episode_index: i64,
    pub task: String,
    pub length: i64,
    pub data_chunk: i64,
    pub data_file: i64,
    /// `[from, to)` in the dataset's global `index`.
    pub from_index: i64,
    pub to_index: i64,
    /// Where the current-image frames are, when that feature is video.
    pub video: Option<VideoSpan>,
}

/// The episodes table's columns for a video feature, as LeRobot names them.
fn video_columns() -> [String; 4] {
    [
        "chunk_index",
        "file_index",
        "from_timestamp",
        "to_timestamp",
    ]
    .map(|c| format!("videos/{IMAGE}/{c}"))
}

const INT_COLUMNS: [&str; 8] = [
    "episode_index",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
];

pub fn write_episodes(root: &Path, episodes: &[EpisodeRow]) -> Result<(), DatasetError> {
    let path = root.join(file_path(EPISODES_DIR, 0));
    let element = Arc::new(Field::new("element", DataType::Utf8, true));
    let mut fields = vec![Field::new("tasks", DataType::List(element.clone()), true)];
    fields.extend(
        INT_COLUMNS
            .iter()
            .map(|c| Field::new(*c, DataType::Int64, true)),
    );
    let mut tasks = ListBuilder::new(StringBuilder::new()).with_field(element);
    for e in episodes {
        tasks.values().append_value(&e.task);
        tasks.append(true);
    }
    let int = |get: &dyn Fn(&EpisodeRow) -> i64| {
        Arc::new(Int64Array::from_iter_values(episodes.iter().map(get))) as ArrayRef
    };
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(tasks.finish()),
        int(&|e| e.episode_index),
        int(&|e| e.length),
        int(&|e| e.data_chunk),
        int(&|e| e.data_file),
        int(&|e| e.from_index),
        int(&|e| e.to_index),
        int(&|_| 0),
        int(&|_| 0),
    ];
    let spans: Option<Vec<VideoSpan>> = episodes.iter().map(|e| e.video).collect();
    if let Some(spans) = spans.filter(|s| !s.is_empty()) {
        let [chunk, file, from, to] = video_columns();
        fields.push(Field::new(chunk, DataType::Int64, true));
        fields.push(Field::new(file, DataType::Int64, true));
        fields.push(Field::new(from, DataType::Float64, true));
        fields.push(Field::new(to, DataType::Float64, true));
        let float = |get: fn(&VideoSpan) -> f64| {
            Arc::new(Float64Array::from_iter_values(spans.iter().map(get))) as ArrayRef
        };
        columns.push(Arc::new(Int64Array::from_iter_values(
            spans.iter().map(|s| s.chunk_index),
        )));
        columns.push(Arc::new(Int64Array::from_iter_values(
            spans.iter().map(|s| s.file_index),
        )));
        columns.push(float(|s| s.from_timestamp));
        columns.push(float(|s| s.to_timestamp));
    }
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), columns)
        .map_err(|e| DatasetError::parquet(&path, e))?;
    write_table(&path, schema, &batch)
}

/// Every episode row of every file under `meta/episodes/`, by episode index.
pub fn read_episodes(root: &Path) -> Result<Vec<EpisodeRow>, DatasetError> {
    let mut rows = Vec::new();
    for path in parquet_files(&root.join(EPISODES_DIR))? {
        for batch in read_table(&path)? {
            let col = |name: &str| -> Result<&Int64Array, DatasetError> {
                let c = batch
                    .column_by_name(name)
                    .ok_or_else(|| field(&path, name, "missing column"))?;
                c.as_primitive_opt::<Int64Type>()
                    .filter(|a| a.null_count() == 0)
                    .ok_or_else(|| field(&path, name, "not a non-null int64 column"))
            };
            let (ep, len, from, to) = (
                col("episode_index")?,
                col("length")?,
                col("dataset_from_index")?,
                col("dataset_to_index")?,
            );
            let tasks = batch
                .column_by_name("tasks")
                .and_then(|c| c.as_list_opt::<i32>());
            let spans = read_spans(&path, &batch)?;
            for i in 0..batch.num_rows() {
                let task = tasks
                    .filter(|t| !t.is_null(i))
                    .and_then(|t| {
                        let v = t.value(i);
                        v.as_string_opt::<i32>()
                            .filter(|s| !s.is_empty() && !s.is_null(0))
                            .map(|s| s.value(0).to_string())
                    })
                    .unwrap_or_default();
                rows.push(EpisodeRow {
                    episode_index: ep.value(i),
                    task,
                    length: len.value(i),
                    data_chunk: 0,
                    data_file: 0,
                    from_index: from.value(i),
                    to_index: to.value(i),
                    video: spans.as_ref().map(|s| s[i]),
                });
            }
        }
    }
    rows.sort_by_key(|r| r.episode_index);
    Ok(rows)
}

/// The video columns of one batch of the episodes table, when it has them: all four, no nulls,
/// finite non-negative times with `from ≤ to`.
fn read_spans(path: &Path, batch: &RecordBatch) -> Result<Option<Vec<VideoSpan>>, DatasetError> {
    let names = video_columns();
    if batch.column_by_name(&names[0]).is_none() {
        return Ok(None);
    }
    let int = |name: &str| -> Result<&Int64Array, DatasetError> {
        batch
            .column_by_name(name)
            .and_then(|c| c.as_primitive_opt::<Int64Type>())
            .filter(|a| a.null_count() == 0)
            .ok_or_else(|| field(path, name, "missing, or not a non-null int64 column"))
    };
    let float = |name: &str| -> Result<&Float64Array, DatasetError> {
        batch
            .column_by_name(name)
            .and_then(|c| c.as_primitive_opt::<Float64Type>())
            .filter(|a| a.null_count() == 0)
            .ok_or_else(|| field(path, name, "missing, or not a non-null float64 column"))
    };
    let (chunk, file) = (int(&names[0])?, int(&names[1])?);
    let (from, to) = (float(&names[2])?, float(&names[3])?);
    (0..batch.num_rows())
        .map(|i| {
            let span = VideoSpan {
                chunk_index: chunk.value(i),
                file_index: file.value(i),
                from_timestamp: from.value(i),
                to_timestamp: to.value(i),
            };
            let ok = span.from_timestamp.is_finite()
                && span.to_timestamp.is_finite()
                && 0.0 <= span.from_timestamp
                && span.from_timestamp <= span.to_timestamp;
            if ok {
                Ok(span)
            } else {
                Err(field(
                    path,
                    &names[2],
                    format!(
                        "row {i}: {} s to {} s is not a span of a video",
                        span.from_timestamp, span.to_timestamp
                    ),
                ))
            }
        })
        .collect::<Result<_, _>>()
        .map(Some)
}

pub fn write_tasks(root: &Path, tasks: &[String]) -> Result<(), DatasetError> {
    let path = root.join(TASKS_FILE);
    // pandas restores the task strings as the frame's index from this metadata, as LeRobot reads it.
    let pandas = serde_json::json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}],
        "attributes": {},
        "creator": {"library": "zm-data", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0"
    });
    let schema = Arc::new(
        Schema::new(vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("__index_level_0__", DataType::Utf8, true),
        ])
        .with_metadata(std::collections::HashMap::from([(
            "pandas".to_string(),
            pandas.to_string(),
        )])),
    );
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(StringArray::from_iter_values(tasks)),
        ],
    )
    .map_err(|e| DatasetError::parquet(&path, e))?;
    write_table(&path, schema, &batch)
}

/// The task strings by task index.
pub fn read_tasks(root: &Path) -> Result<Vec<String>, DatasetError> {
    let path = root.join(TASKS_FILE);
    let mut tasks: Vec<(i64, String)> = Vec::new();
    for batch in read_table(&path)? {
        let index = batch
            .column_by_name("task_index")
            .and_then(|c| c.as_primitive_opt::<Int64Type>())
            .ok_or_else(|| field(&path, "task_index", "missing or not int64"))?;
        let text = batch
            .column_by_name("__index_level_0__")
            .or_else(|| batch.column_by_name("task"))
            .ok_or_else(|| field(&path, "task", "no task column"))?;
        let text: Vec<String> = match text.data_type() {
            DataType::Utf8 => text
                .as_string::<i32>()
                .iter()
                .map(|s| s.unwrap_or("").into())
                .collect(),
            DataType::LargeUtf8 => text
                .as_string::<i64>()
                .iter()
                .map(|s| s.unwrap_or("").into())
                .collect(),
            other => {
                return Err(field(
                    &path,
                    "task",
                    format!("is {other}, expected strings"),
                ));
            }
        };
        tasks.extend((0..batch.num_rows()).map(|i| (index.value(i), text[i].clone())));
    }
    tasks.sort();
    Ok(tasks.into_iter().map(|(_, t)| t).collect())
}

fn write_table(path: &Path, schema: Arc<Schema>, batch: &RecordBatch) -> Result<(), DatasetError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    }
    let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    let mut w = ArrowWriter::try_new(file, schema, Some(props))
        .map_err(|e| DatasetError::parquet(path, e))?;
    w.write(batch).map_err(|e| DatasetError::parquet(path, e))?;
    w.close().map_err(|e| DatasetError::parquet(path, e))?;
    Ok(())
}

/// Every record batch of a parquet file. A damaged page that makes the parquet crate panic is
/// the file's error, not a crash.
pub fn read_table(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| DatasetError::parquet(path, e))?;
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        reader.collect::<Result<Vec<_>, _>>()
    }))
    .map_err(|_| DatasetError::parquet(path, "damaged page (the parquet decoder panicked)"))?
    .map_err(|e| DatasetError::parquet(path, e))
}

/// `DIR/chunk-*/file-*.parquet`, sorted.
pub fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut files = Vec::new();
    let chunks = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
    for chunk in chunks {
        let chunk = chunk.map_err(|e| DatasetError::io(dir, e))?.path();
        if !chunk.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&chunk).map_err(|e| DatasetError::io(&chunk, e))? {
            let f = f.map_err(|e| DatasetError::io(&chunk, e))?.path();
            if f.extension().is_some_and(|e| e == "parquet") {
                files.push(f);
            }
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(field(dir, "files", "no chunk-XXX/file-XXX.parquet files"));
    }
    Ok(files)
}

fn field(path: &Path, name: &str, message: impl ToString) -> DatasetError {
    DatasetError::Field {
        path: path.to_path_buf(),
        field: name.into(),
        message: message.to_string(),
    }
}
