//! Writing and reading back the episode's MCAP file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use image::codecs::jpeg::JpegEncoder;
use mcap::records::{MessageHeader, Metadata};
use serde_json::Value;
use zm_core::pose::Pose;

use super::foxglove::{self, Level};
use super::schemas::schema;
use crate::grasp::GraspCandidate;
use crate::gripper::GripperGeometry;
use crate::robot::CameraFrame;

/// Every topic the log writes, with its Foxglove schema.
pub const TOPICS: [(&str, &str); 9] = [
    ("/tf", "foxglove.FrameTransform"),
    ("/camera/color", "foxglove.CompressedImage"),
    ("/camera/depth", "foxglove.RawImage"),
    ("/camera/calibration", "foxglove.CameraCalibration"),
    ("/policy/pred_poses", "foxglove.PosesInFrame"),
    ("/policy/exec_poses", "foxglove.PosesInFrame"),
    ("/grasp/candidates", "foxglove.SceneUpdate"),
    ("/grasp/contact", "foxglove.PoseInFrame"),
    ("/safety/events", "foxglove.Log"),
];

/// Frame names on `/tf`.
pub const BASE_FRAME: &str = "base";
pub const CAMERA_FRAME: &str = "camera";
pub const TCP_FRAME: &str = "tcp";

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
}

struct Writer {
    file: String,
    mcap: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
}

/// The episode log. A disabled log accepts every call and writes nothing. A write error is
/// kept (the first one), stops further writing and is returned by [`EpisodeLog::finish`]: a
/// failing disk must not stop the robot mid-motion.
pub struct EpisodeLog {
    writer: Option<Writer>,
    error: Option<LogError>,
}

impl EpisodeLog {
    pub fn disabled() -> Self {
        Self {
            writer: None,
            error: None,
        }
    }

    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = path.display().to_string();
        let fail = |message: String| LogError::File {
            file: file.clone(),
            message,
        };
        let out = File::create(path).map_err(|e| fail(format!("cannot create: {e}")))?;
        let mut mcap = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("zm-robot ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(out))
            .map_err(|e| fail(format!("cannot start the MCAP file: {e}")))?;
        let mut channels = BTreeMap::new();
        for (topic, schema_name) in TOPICS {
            let body = schema(schema_name)
                .map(|s| s.to_string())
                .unwrap_or_default();
            let schema_id = mcap
                .add_schema(schema_name, "jsonschema", body.as_bytes())
                .map_err(|e| fail(format!("schema {schema_name}: {e}")))?;
            let channel = mcap
                .add_channel(schema_id, topic, "json", &BTreeMap::new())
                .map_err(|e| fail(format!("channel {topic}: {e}")))?;
            channels.insert(topic, channel);
        }
        Ok(Self {
            writer: Some(Writer {
                file,
                mcap,
                channels,
                sequence: 0,
            }),
            error: None,
        })
    }

    pub fn is_enabled(&self) -> bool {
        self.writer.is_some()
    }

    fn write(&mut self, topic: &str, time_ns: u64, message: &Value) {
        let Some(w) = self.writer.as_mut() else {
            return;
        };
        let Some(&channel_id) = w.channels.get(topic) else {
            return;
        };
        w.sequence += 1;
        let header = MessageHeader {
            channel_id,
            sequence: w.sequence,
            log_time: time_ns,
            publish_time: time_ns,
        };
        let body = message.to_string();
        if let Err(e) = w.mcap.write_to_known_channel(&header, body.as_bytes()) {
            self.error = Some(LogError::File {
                file: w.file.clone(),
                message: format!("writing {topic}: {e}"),
            });
            self.writer = None;
        }
    }

    /// The base→camera and base→tcp transforms.
    pub fn transforms(&mut self, time_ns: u64, t_bc: &Pose, t_b_tcp: &Pose) {
        let camera = foxglove::frame_transform(time_ns, BASE_FRAME, CAMERA_FRAME, t_bc);
        self.write("/tf", time_ns, &camera);
        let tcp = foxglove::frame_transform(time_ns, BASE_FRAME, TCP_FRAME, t_b_tcp);
        self.write("/tf", time_ns, &tcp);
    }

    /// Colour (JPEG), depth and calibration of one frame.
    pub fn camera(&mut self, frame: &CameraFrame) {
        if !self.is_enabled() {
            return;
        }
        let t = frame.time_ns;
        let mut jpeg = Vec::new();
        if JpegEncoder::new_with_quality(&mut jpeg, 85)
            .encode_image(&frame.rgb)
            .is_ok()
        {
            self.write(
                "/camera/color",
                t,
                &foxglove::compressed_image(t, CAMERA_FRAME, &jpeg),
            );
        }
        self.write(
            "/camera/depth",
            t,
            &foxglove::depth_image(t, CAMERA_FRAME, &frame.depth),
        );
        self.write(
            "/camera/calibration",
            t,
            &foxglove::camera_calibration(t, CAMERA_FRAME, &frame.intrinsics),
        );
    }

    /// A predicted chunk (wrist poses, camera frame).
    pub fn predicted(&mut self, time_ns: u64, chunk: &[Pose]) {
        self.write(
            "/policy/pred_poses",
            time_ns,
            &foxglove::poses_in_frame(time_ns, CAMERA_FRAME, chunk),
        );
    }

    /// The TCP pose one executed step reached (base frame).
    pub fn executed(&mut self, time_ns: u64, t_b_tcp: &Pose) {
        self.write(
            "/policy/exec_poses",
            time_ns,
            &foxglove::poses_in_frame(time_ns, BASE_FRAME, std::slice::from_ref(t_b_tcp)),
        );
    }

    pub fn grasps(
        &mut self,
        time_ns: u64,
        candidates: &[GraspCandidate],
        selected: Option<&GraspCandidate>,
        gripper: &GripperGeometry,
    ) {
        let scene = foxglove::grasp_scene(time_ns, CAMERA_FRAME, candidates, selected, gripper);
        self.write("/grasp/candidates", time_ns, &scene);
    }

    /// The lifted affordance point (camera frame).
    pub fn contact(&mut self, time_ns: u64, p_c: &nalgebra::Point3<f64>) {
        let pose = Pose::translation(p_c.x, p_c.y, p_c.z);
        self.write(
            "/grasp/contact",
            time_ns,
            &foxglove::pose_in_frame(time_ns, CAMERA_FRAME, &pose),
        );
    }

    pub fn event(&mut self, time_ns: u64, level: Level, message: &str) {
        self.write(
            "/safety/events",
            time_ns,
            &foxglove::log(time_ns, level, "zm-robot", message),
        );
    }

    /// Writes the `episode` metadata record and closes the file.
    pub fn finish(mut self, metadata: BTreeMap<String, String>) -> Result<(), LogError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let Some(mut w) = self.writer.take() else {
            return Ok(());
        };
        let fail = |message: String| LogError::File {
            file: w.file.clone(),
            message,
        };
        let record = Metadata {
            name: "episode".into(),
            metadata,
        };
        w.mcap
            .write_metadata(&record)
            .map_err(|e| fail(format!("metadata: {e}")))?;
        w.mcap
            .finish()
            .map_err(|e| fail(format!("cannot finish: {e}")))?;
        Ok(())
    }
}

/// What a finished log holds: messages per topic, each topic's schema, and the `episode`
/// metadata.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogSummary {
    pub counts: BTreeMap<String, usize>,
    pub schemas: BTreeMap<String, String>,
    pub metadata: BTreeMap<String, String>,
}

/// Reads a log back with the mcap crate's reader.
pub fn read_back(path: &Path) -> Result<LogSummary, LogError> {
    let file = path.display().to_string();
    let fail = |message: String| LogError::File {
        file: file.clone(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    let mut summary = LogSummary::default();
    for message in mcap::MessageStream::new(&bytes).map_err(|e| fail(e.to_string()))? {
        let message = message.map_err(|e| fail(e.to_string()))?;
        let topic = message.channel.topic.clone();
        if let Some(schema) = &message.channel.schema {
            summary.schemas.insert(topic.clone(), schema.name.clone());
        }
        serde_json::from_slice::<Value>(&message.data)
            .map_err(|e| fail(format!("{topic}: message is not JSON: {e}")))?;
        *summary.counts.entry(topic).or_default() += 1;
    }
    let index = mcap::Summary::read(&bytes)
        .map_err(|e| fail(e.to_string()))?
        .ok_or_else(|| fail("no summary section".into()))?;
    for entry in index
        .metadata_indexes
        .iter()
        .filter(|m| m.name == "episode")
    {
        let record = mcap::read::metadata(&bytes, entry).map_err(|e| fail(e.to_string()))?;
        summary.metadata.extend(record.metadata);
    }
    Ok(summary)
}
