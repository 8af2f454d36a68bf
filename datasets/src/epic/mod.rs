//! Readers (and, for the synthetic generator, writers) of the raw EPIC-KITCHENS-100 inputs:
//! the action annotations (`EPIC_100_train.csv`), the verb and noun class tables, the per-video
//! EPIC-Fields reconstructions, and the frame naming of the raw EPIC root.
//!
//! Every reader returns a [`ReadError`](crate::error::ReadError) that names the file and the
//! field (and for CSVs the line), and never panics on damaged input. Every writer replaces its
//! file atomically and writes what its reader reads back unchanged.

pub mod annotations;
pub mod classes;
mod csv_table;
pub mod fields;
mod fields_json;
pub mod frames;
pub mod pylist;

pub use annotations::{
    NARRATION_COLUMNS, Narration, TimestampError, format_timestamp, frame_to_timestamp,
    parse_timestamp, read_annotations, timestamp_to_frame, write_annotations,
};
pub use classes::{CLASS_COLUMNS, ClassEntry, read_classes, write_classes};
pub use fields::{
    BoundingBox, EpicFields, FieldsSummary, SeenPoint, SparsePoint, read_epic_fields,
    write_epic_fields,
};
pub use frames::{
    FRAME_DIGITS, frame_file_name, frame_name, frame_path, parse_frame_name, video_frames_dir,
};
