//! `meta/info.json`: the dataset's shape, its features, and the block that carries what LeRobot
//! has no field for (the action representation, the chunk, the cameras).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{INFO_FILE, features};
use crate::format::{ClipInfo, DatasetError};
use crate::taxonomy::Skill;
use crate::video::Codec;
use zm_core::action::ActionRepr;

/// The LeRobot format version this build writes and reads.
pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per `chunk-XXX` directory, LeRobot's default.
pub const CHUNKS_SIZE: u64 = 1000;
/// A data file is closed at the first episode boundary after this size, LeRobot's default.
pub const DATA_FILE_MB: u64 = 100;
/// A video file is closed at the first episode boundary after this size.
pub const VIDEO_FILE_MB: u64 = 200;
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";

/// The largest image side an import accepts (far above EPIC's 456×256).
pub const MAX_IMAGE_SIDE: usize = 8192;

/// One feature: `{dtype, shape, names}`, as LeRobot writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    pub dtype: String,
    pub shape: Vec<usize>,
    #[serde(default)]
    pub names: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<serde_json::Value>,
}

impl Feature {
    pub fn new(dtype: &str, shape: &[usize]) -> Self {
        Self {
            dtype: dtype.into(),
            shape: shape.to_vec(),
            names: None,
            info: None,
        }
    }

    /// An image feature; LeRobot needs the three axis names on every visual feature.
    pub fn image(width: u32, height: u32) -> Self {
        Self {
            names: Some(serde_json::json!(["height", "width", "channels"])),
            ..Self::new("image", &[height as usize, width as usize, 3])
        }
    }
}

/// What a zeromimic policy needs to know about the data that LeRobot's info has no field for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZeromimicInfo {
    pub skill: Skill,
    pub action_repr: ActionRepr,
    pub chunk: usize,
    pub stride: usize,
    pub sfm: bool,
    /// The source video's frame rate (the dataset's `fps` is samples per second).
    pub source_fps: f64,
    /// One entry per episode, in episode order.
    pub clips: Vec<ClipInfo>,
    #[serde(default)]
    pub provenance: serde_json::Value,
}

/// `meta/info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    #[serde(default)]
    pub robot_type: Option<String>,
    pub total_episodes: u64,
    pub total_frames: u64,
    pub total_tasks: u64,
    pub chunks_size: u64,
    #[serde(default)]
    pub data_files_size_in_mb: u64,
    #[serde(default)]
    pub video_files_size_in_mb: u64,
    pub fps: u32,
    pub splits: BTreeMap<String, String>,
    pub data_path: String,
    #[serde(default)]
    pub video_path: Option<String>,
    pub features: BTreeMap<String, Feature>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zeromimic: Option<ZeromimicInfo>,
}

impl Info {
    /// Reads and checks `meta/info.json` under `root`: the version first (a v2.1 dataset is
    /// refused with LeRobot's own conversion command), then the fields.
    pub fn read(root: &Path) -> Result<Self, DatasetError> {
        let path = root.join(INFO_FILE);
        let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
        let value: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|e| field(&path, "info.json", e))?;
        let version = value
            .get("codebase_version")
            .and_then(|v| v.as_str())
            .ok_or_else(|| field(&path, "codebase_version", "missing or not a string"))?;
        if !version.starts_with("v3.") {
            return Err(DatasetError::Field {
                path: path.clone(),
                field: "codebase_version".into(),
                message: if version.starts_with("v2") {
                    format!(
                        "{version} is LeRobot's older layout; this build reads {CODEBASE_VERSION}. \
                         Convert it with `python -m lerobot.datasets.v30.convert_dataset_v21_to_v30 \
                         --repo-id=REPO_ID --root=DIR` (lerobot ≥ 0.4)"
                    )
                } else {
                    format!(
                        "{version} is not a LeRobot version this build reads ({CODEBASE_VERSION})"
                    )
                },
            });
        }
        let info: Info = serde_json::from_value(value).map_err(|e| field(&path, "info.json", e))?;
        info.check().map_err(|(f, m)| field(&path, &f, m))?;
        Ok(info)
    }

    /// What an imported dataset must hold: the zeromimic block, and the features with the
    /// shapes its chunk implies.
    fn check(&self) -> Result<(), (String, String)> {
        let Some(z) = &self.zeromimic else {
            return Err((
                "zeromimic".into(),
                "missing: the action representation, chunk and cameras are not recorded. \
                 This build imports LeRobot datasets written by `zm-data export-lerobot` \
                 (or carrying the same block)"
                    .into(),
            ));
        };
        if self.fps == 0 {
            return Err(("fps".into(), "must be at least 1".into()));
        }
        if z.chunk == 0 || z.chunk > crate::format::MAX_CHUNK {
            return Err((
                "zeromimic.chunk".into(),
                format!("{} is outside 1..={}", z.chunk, crate::format::MAX_CHUNK),
            ));
        }
        if z.clips.len() as u64 != self.total_episodes {
            return Err((
                "zeromimic.clips".into(),
                format!(
                    "{} clips for {} episodes",
                    z.clips.len(),
                    self.total_episodes
                ),
            ));
        }
        if z.stride == 0 {
            return Err(("zeromimic.stride".into(), "must be at least 1".into()));
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, c) in z.clips.iter().enumerate() {
            c.check()
                .map_err(|(f, m)| (format!("zeromimic.clips[{i}].{f}"), m))?;
            // The import names the clip's frame folder and goal image by it.
            let id = &c.narration_id;
            let safe = !id.is_empty()
                && !id.starts_with('.')
                && id
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || "_-.".contains(ch));
            if !safe {
                return Err((
                    format!("zeromimic.clips[{i}].narration_id"),
                    format!("{id:?} cannot name a directory (letters, digits, '_', '-', '.')"),
                ));
            }
            if !ids.insert(id.as_str()) {
                return Err((
                    format!("zeromimic.clips[{i}].narration_id"),
                    format!("{id:?} names two clips"),
                ));
            }
        }
        for (name, want) in features::expected(z.chunk) {
            let Some(have) = self.features.get(name) else {
                return Err((format!("features.{name}"), "missing".into()));
            };
            let as_video = have.dtype == "video" && want.dtype == "image";
            if as_video && name != features::IMAGE {
                return Err((
                    format!("features.{name}"),
                    format!(
                        "is stored as video; this build reads only {} as video",
                        features::IMAGE
                    ),
                ));
            }
            if as_video && self.video_path.is_none() {
                return Err((
                    "video_path".into(),
                    format!("missing, but {name} is stored as video"),
                ));
            }
            let shape_ok = match want.shape.as_slice() {
                // Image sizes are the dataset's own; only the layout is fixed.
                // Bounded, because the import checks every image against this size.
                [_, _, 3] if want.dtype == "image" => {
                    let side = 1..=MAX_IMAGE_SIDE;
                    have.shape.len() == 3
                        && have.shape[2] == 3
                        && side.contains(&have.shape[0])
                        && side.contains(&have.shape[1])
                }
                _ => have.shape == want.shape,
            };
            if (have.dtype != want.dtype && !as_video) || !shape_ok {
                return Err((
                    format!("features.{name}"),
                    format!(
                        "is {} {:?}, expected {} {:?}",
                        have.dtype, have.shape, want.dtype, want.shape
                    ),
                ));
            }
        }
        Ok(())
    }

    pub fn zeromimic(&self) -> &ZeromimicInfo {
        self.zeromimic
            .as_ref()
            .expect("Info::read checks the zeromimic block")
    }

    /// Whether the current image is stored as video (else as images in the parquet).
    pub fn image_is_video(&self) -> bool {
        self.features[features::IMAGE].dtype == "video"
    }

    /// `[width, height]` of the current-image feature.
    pub fn image_size(&self) -> (u32, u32) {
        let s = &self.features[features::IMAGE].shape;
        (s[1] as u32, s[0] as u32)
    }
}

/// A video feature's `info` block, as LeRobot reads it from the stream.
pub fn video_info(codec: Codec, size: (u32, u32), fps: u32) -> serde_json::Value {
    serde_json::json!({
        "video.height": size.1,
        "video.width": size.0,
        "video.codec": codec.ffmpeg_name(),
        "video.pix_fmt": "yuv420p",
        "video.is_depth_map": false,
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": false,
    })
}

/// `data/chunk-XXX/file-XXX.parquet` and its episode-metadata sibling for one file index.
pub fn file_path(kind: &str, file_index: u64) -> String {
    format!(
        "{kind}/chunk-{:03}/file-{:03}.parquet",
        file_index / CHUNKS_SIZE,
        file_index % CHUNKS_SIZE
    )
}

fn field(path: &Path, field: &str, e: impl ToString) -> DatasetError {
    DatasetError::Field {
        path: path.to_path_buf(),
        field: field.into(),
        message: e.to_string(),
    }
}
