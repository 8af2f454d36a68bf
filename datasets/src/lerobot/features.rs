//! The features of an exported dataset and their parquet columns, as LeRobot (through Hugging Face
//! `datasets`) writes them: vectors as fixed-size lists, the action chunk as an `Array2D`, images
//! as `{bytes, path}` structs.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::builder::{BooleanBuilder, FixedSizeListBuilder, Float32Builder, ListBuilder};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, Float32Array, Int64Array, RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};

use super::info::Feature;

pub const STATE: &str = "observation.state";
pub const IMAGE: &str = "observation.images.current";
pub const GOAL: &str = "observation.images.goal";
pub const ACTION: &str = "action";
pub const ACTION_IS_PAD: &str = "action_is_pad";
/// The sample's frame number in its source video (EPIC numbering); policies ignore it.
pub const SOURCE_FRAME: &str = "source_frame";
pub const TIMESTAMP: &str = "timestamp";
pub const FRAME_INDEX: &str = "frame_index";
pub const EPISODE_INDEX: &str = "episode_index";
pub const INDEX: &str = "index";
pub const TASK_INDEX: &str = "task_index";

/// Every feature of an exported dataset with its dtype and shape (images at a placeholder size:
/// their size is the dataset's own), in column order.
pub fn expected(chunk: usize) -> Vec<(&'static str, Feature)> {
    vec![
        (STATE, Feature::new("float32", &[6])),
        (IMAGE, Feature::image(1, 1)),
        (GOAL, Feature::image(1, 1)),
        (ACTION, Feature::new("float32", &[chunk, 6])),
        (ACTION_IS_PAD, Feature::new("bool", &[chunk])),
        (SOURCE_FRAME, Feature::new("int64", &[1])),
        (TIMESTAMP, Feature::new("float32", &[1])),
        (FRAME_INDEX, Feature::new("int64", &[1])),
        (EPISODE_INDEX, Feature::new("int64", &[1])),
        (INDEX, Feature::new("int64", &[1])),
        (TASK_INDEX, Feature::new("int64", &[1])),
    ]
}

/// The features as `info.json` lists them, images at `size`; the current image as video when
/// `video` gives its stream's `info` block.
pub fn info_features(
    chunk: usize,
    size: (u32, u32),
    video: Option<serde_json::Value>,
) -> BTreeMap<String, Feature> {
    expected(chunk)
        .into_iter()
        .map(|(name, f)| {
            let f = match (f.dtype.as_str(), name, &video) {
                ("image", IMAGE, Some(info)) => Feature {
                    dtype: "video".into(),
                    info: Some(info.clone()),
                    ..Feature::image(size.0, size.1)
                },
                ("image", _, _) => Feature::image(size.0, size.1),
                _ => f,
            };
            (name.to_string(), f)
        })
        .collect()
}

/// One row of a LeRobot data file.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub state: [f32; 6],
    /// `chunk × 6`, step-major.
    pub action: Vec<f32>,
    pub action_is_pad: Vec<bool>,
    /// Encoded image bytes (JPEG or PNG) and the file name stored beside them.
    pub image: Arc<Vec<u8>>,
    pub image_name: String,
    pub goal: Arc<Vec<u8>>,
    pub goal_name: String,
    pub source_frame: i64,
    pub timestamp: f32,
    pub frame_index: i64,
    pub episode_index: i64,
    pub index: i64,
    pub task_index: i64,
}

fn element(dtype: DataType) -> Arc<Field> {
    Arc::new(Field::new("element", dtype, true))
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// The data file schema, with the Hugging Face features in its metadata so `datasets` restores
/// the `Array2D` and `Image` types. A current image stored as video has no column.
pub fn data_schema(chunk: usize, image_column: bool) -> Schema {
    let array2d = BTreeMap::from([
        (
            "ARROW:extension:name".to_string(),
            "datasets.features.features.Array2DExtensionType".to_string(),
        ),
        (
            "ARROW:extension:metadata".to_string(),
            format!("[[{chunk}, 6], \"float32\"]"),
        ),
    ]);
    let fields = vec![
        Field::new(
            STATE,
            DataType::FixedSizeList(element(DataType::Float32), 6),
            true,
        ),
        Field::new(IMAGE, DataType::Struct(image_fields()), true),
        Field::new(GOAL, DataType::Struct(image_fields()), true),
        Field::new(
            ACTION,
            DataType::List(element(DataType::List(element(DataType::Float32)))),
            true,
        )
        .with_metadata(
            array2d
                .into_iter()
                .collect::<std::collections::HashMap<_, _>>(),
        ),
        Field::new(
            ACTION_IS_PAD,
            DataType::FixedSizeList(element(DataType::Boolean), chunk as i32),
            true,
        ),
        Field::new(SOURCE_FRAME, DataType::Int64, true),
        Field::new(TIMESTAMP, DataType::Float32, true),
        Field::new(FRAME_INDEX, DataType::Int64, true),
        Field::new(EPISODE_INDEX, DataType::Int64, true),
        Field::new(INDEX, DataType::Int64, true),
        Field::new(TASK_INDEX, DataType::Int64, true),
    ];
    let value = |dtype: &str| serde_json::json!({"dtype": dtype, "_type": "Value"});
    let list = |dtype: &str, n: usize| serde_json::json!({"feature": value(dtype), "length": n, "_type": "List"});
    let fields: Vec<Field> = fields
        .into_iter()
        .filter(|f| image_column || f.name() != IMAGE)
        .collect();
    let mut hf = serde_json::json!({"info": {"features": {
        STATE: list("float32", 6),
        IMAGE: {"_type": "Image"},
        GOAL: {"_type": "Image"},
        ACTION: {"shape": [chunk, 6], "dtype": "float32", "_type": "Array2D"},
        ACTION_IS_PAD: list("bool", chunk),
        SOURCE_FRAME: value("int64"),
        TIMESTAMP: value("float32"),
        FRAME_INDEX: value("int64"),
        EPISODE_INDEX: value("int64"),
        INDEX: value("int64"),
        TASK_INDEX: value("int64"),
    }}});
    if !image_column {
        hf["info"]["features"]
            .as_object_mut()
            .expect("built as an object above")
            .remove(IMAGE);
    }
    Schema::new(fields).with_metadata(std::collections::HashMap::from([(
        "huggingface".to_string(),
        hf.to_string(),
    )]))
}

/// Rows to one record batch of [`data_schema`].
pub fn to_batch(
    schema: &Arc<Schema>,
    chunk: usize,
    frames: &[Frame],
) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let mut state =
        FixedSizeListBuilder::new(Float32Builder::new(), 6).with_field(element(DataType::Float32));
    let mut action = ListBuilder::new(
        ListBuilder::new(Float32Builder::new()).with_field(element(DataType::Float32)),
    )
    .with_field(element(DataType::List(element(DataType::Float32))));
    let mut is_pad = FixedSizeListBuilder::new(BooleanBuilder::new(), chunk as i32)
        .with_field(element(DataType::Boolean));
    for f in frames {
        state.values().append_slice(&f.state);
        state.append(true);
        for step in f.action.chunks(6) {
            action.values().values().append_slice(step);
            action.values().append(true);
        }
        action.append(true);
        for &p in &f.action_is_pad {
            is_pad.values().append_value(p);
        }
        is_pad.append(true);
    }
    let images = |bytes: &dyn Fn(&Frame) -> &[u8], name: &dyn Fn(&Frame) -> &str| {
        let b = BinaryArray::from_iter_values(frames.iter().map(bytes));
        let n = StringArray::from_iter_values(frames.iter().map(name));
        Arc::new(StructArray::new(
            image_fields(),
            vec![Arc::new(b) as ArrayRef, Arc::new(n)],
            None,
        )) as ArrayRef
    };
    let ints = |get: fn(&Frame) -> i64| {
        Arc::new(Int64Array::from_iter_values(frames.iter().map(get))) as ArrayRef
    };
    let mut columns: Vec<ArrayRef> = vec![Arc::new(state.finish())];
    // A current image stored as video has no column.
    if schema.column_with_name(IMAGE).is_some() {
        columns.push(images(&|f| f.image.as_slice(), &|f| f.image_name.as_str()));
    }
    columns.extend([
        images(&|f| f.goal.as_slice(), &|f| f.goal_name.as_str()),
        Arc::new(action.finish()),
        Arc::new(is_pad.finish()),
        ints(|f| f.source_frame),
        Arc::new(Float32Array::from_iter_values(
            frames.iter().map(|f| f.timestamp),
        )),
        ints(|f| f.frame_index),
        ints(|f| f.episode_index),
        ints(|f| f.index),
        ints(|f| f.task_index),
    ]);
    RecordBatch::try_new(schema.clone(), columns)
}

/// Reads the rows of one record batch. Lists may come as fixed-size or variable lists at any
/// depth (other writers differ); each row must hold exactly its feature's number of values.
/// Without `image_column` (the current image is video) each frame's image is left empty.
pub fn from_batch(
    batch: &RecordBatch,
    chunk: usize,
    image_column: bool,
    out: &mut Vec<Frame>,
) -> Result<(), String> {
    let col = |name: &str| {
        batch
            .column_by_name(name)
            .ok_or_else(|| format!("missing column '{name}'"))
    };
    let (state, action, pad) = (col(STATE)?, col(ACTION)?, col(ACTION_IS_PAD)?);
    let image = if image_column {
        Some(col(IMAGE)?)
    } else {
        None
    };
    let goal = col(GOAL)?;
    let ints: Vec<&Int64Array> = [SOURCE_FRAME, FRAME_INDEX, EPISODE_INDEX, INDEX, TASK_INDEX]
        .iter()
        .map(|&name| {
            let c = col(name)?;
            if c.null_count() > 0 {
                return Err(format!("column '{name}' has nulls"));
            }
            c.as_primitive_opt::<Int64Type>()
                .ok_or_else(|| format!("column '{name}' is {}, expected int64", c.data_type()))
        })
        .collect::<Result<_, _>>()?;
    let timestamp = col(TIMESTAMP)?;
    let timestamps: Vec<f32> = match timestamp.data_type() {
        DataType::Float32 => timestamp.as_primitive::<Float32Type>().values().to_vec(),
        DataType::Float64 => timestamp
            .as_primitive::<Float64Type>()
            .values()
            .iter()
            .map(|&v| v as f32)
            .collect(),
        other => return Err(format!("column '{TIMESTAMP}' is {other}, expected float32")),
    };
    for (i, &timestamp) in timestamps.iter().enumerate() {
        let s = row_values(STATE, state, i, 6, collect_f32)?;
        let a = row_values(ACTION, action, i, chunk * 6, collect_f32)?;
        let p = row_values(ACTION_IS_PAD, pad, i, chunk, collect_bool_as_f32)?;
        if !s.iter().chain(&a).all(|v| v.is_finite()) {
            return Err(format!("row {i}: a non-finite state or action value"));
        }
        let (image, image_name) = match image {
            Some(column) => image_at(column, i).map_err(|e| format!("row {i}: '{IMAGE}': {e}"))?,
            None => Default::default(),
        };
        let (goal, goal_name) = image_at(goal, i).map_err(|e| format!("row {i}: '{GOAL}': {e}"))?;
        out.push(Frame {
            state: s.try_into().expect("checked length"),
            action: a,
            action_is_pad: p.iter().map(|&x| x != 0.0).collect(),
            image: Arc::new(image),
            image_name,
            goal: Arc::new(goal),
            goal_name,
            source_frame: ints[0].value(i),
            timestamp,
            frame_index: ints[1].value(i),
            episode_index: ints[2].value(i),
            index: ints[3].value(i),
            task_index: ints[4].value(i),
        });
    }
    Ok(())
}

type Collect = fn(&dyn Array, &mut Vec<f32>) -> Result<(), String>;

/// Row `i` of a list column, flattened; it must hold `want` values.
fn row_values(
    name: &str,
    array: &ArrayRef,
    i: usize,
    want: usize,
    collect: Collect,
) -> Result<Vec<f32>, String> {
    let mut v = Vec::with_capacity(want);
    collect(array.slice(i, 1).as_ref(), &mut v).map_err(|e| format!("row {i}: '{name}': {e}"))?;
    if v.len() != want {
        return Err(format!(
            "row {i}: '{name}' holds {} values, expected {want}",
            v.len()
        ));
    }
    Ok(v)
}

fn collect_bool_as_f32(array: &dyn Array, out: &mut Vec<f32>) -> Result<(), String> {
    let mut b = Vec::new();
    collect_bool(array, &mut b)?;
    out.extend(b.iter().map(|&x| f32::from(u8::from(x))));
    Ok(())
}

fn collect_f32(array: &dyn Array, out: &mut Vec<f32>) -> Result<(), String> {
    if array.null_count() > 0 {
        return Err("null values".into());
    }
    match array.data_type() {
        DataType::Float32 => out.extend_from_slice(array.as_primitive::<Float32Type>().values()),
        DataType::Float64 => out.extend(
            array
                .as_primitive::<Float64Type>()
                .values()
                .iter()
                .map(|&v| v as f32),
        ),
        DataType::List(_) => {
            let l = array.as_list::<i32>();
            (0..l.len()).try_for_each(|j| collect_f32(l.value(j).as_ref(), out))?
        }
        DataType::LargeList(_) => {
            let l = array.as_list::<i64>();
            (0..l.len()).try_for_each(|j| collect_f32(l.value(j).as_ref(), out))?
        }
        DataType::FixedSizeList(_, _) => {
            let l = array.as_fixed_size_list();
            (0..l.len()).try_for_each(|j| collect_f32(l.value(j).as_ref(), out))?
        }
        other => return Err(format!("{other} values, expected float32")),
    }
    Ok(())
}

fn collect_bool(array: &dyn Array, out: &mut Vec<bool>) -> Result<(), String> {
    if array.null_count() > 0 {
        return Err("null values".into());
    }
    match array.data_type() {
        DataType::Boolean => out.extend(array.as_boolean().iter().map(|b| b.unwrap_or(false))),
        DataType::List(_) => {
            let l = array.as_list::<i32>();
            (0..l.len()).try_for_each(|j| collect_bool(l.value(j).as_ref(), out))?
        }
        DataType::FixedSizeList(_, _) => {
            let l = array.as_fixed_size_list();
            (0..l.len()).try_for_each(|j| collect_bool(l.value(j).as_ref(), out))?
        }
        other => return Err(format!("{other} values, expected bool")),
    }
    Ok(())
}

/// The bytes and name of row `i`'s `{bytes, path}` image struct.
fn image_at(array: &ArrayRef, i: usize) -> Result<(Vec<u8>, String), String> {
    let s = array.as_struct_opt().ok_or_else(|| {
        format!(
            "is {}, expected a {{bytes, path}} struct",
            array.data_type()
        )
    })?;
    if s.is_null(i) {
        return Err("null image".into());
    }
    let bytes = s.column_by_name("bytes").ok_or("no 'bytes' field")?;
    let data = match bytes.data_type() {
        DataType::Binary => bytes.as_binary::<i32>(),
        _ => return Err(format!("'bytes' is {}, expected binary", bytes.data_type())),
    };
    if data.is_null(i) || data.value(i).is_empty() {
        return Err("the image is stored as a path, not as bytes in the parquet".into());
    }
    let name = s
        .column_by_name("path")
        .and_then(|p| p.as_string_opt::<i32>())
        .filter(|p| !p.is_null(i))
        .map(|p| p.value(i).to_string())
        .unwrap_or_default();
    Ok((data.value(i).to_vec(), name))
}
