//! Writing the episode's MCAP file: into a hidden temporary sibling while the episode runs,
//! renamed to its name when it ends, and flushed at every episode-level step so a killed run
//! leaves a file readable up to its last complete chunk (see [`EpisodeLog`]).

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use image::codecs::jpeg::JpegEncoder;
use mcap::records::{MessageHeader, Metadata};
use serde_json::Value;
use zm_core::pose::Pose;

use super::foxglove::{self, Level};
use super::schemas::schema;
use crate::grasp::GraspCandidate;
use crate::gripper::GripperGeometry;
use crate::robot::CameraFrame;

pub use super::reader::{LogSummary, read_back};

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

/// The name of the metadata record that carries the episode's settings and outcome.
pub const EPISODE_METADATA: &str = "episode";

/// The `log` key [`EpisodeLog`]'s drop writes into the `episode` metadata of a log that was
/// never finished, so `zm-robot inspect` says why the outcome is missing.
pub const DROPPED_KEY: &str = "log";
pub const DROPPED_NOTE: &str = "dropped before EpisodeLog::finish: the run ended on an error";

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
}

struct Writer {
    mcap: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
}

/// Where a log is written and where it goes when it ends.
struct Files {
    /// The final name, as errors print it.
    file: String,
    path: PathBuf,
    tmp: PathBuf,
}

/// The episode log. A disabled log accepts every call and writes nothing. A write error is
/// kept (the first one), stops further writing and is returned by [`EpisodeLog::finish`]: a
/// failing disk must not stop the robot mid-motion.
///
/// The file is written to a hidden temporary sibling (`.NAME.tmp-PID-NANOS`) and renamed to
/// its name only when the log ends, so nothing sits under the log's name while the episode
/// runs, and a finished log appears there whole:
///
/// - [`EpisodeLog::finish`] writes the `episode` metadata and the summary, syncs the file,
///   renames it into place and syncs the folder.
/// - Dropped without `finish` (a run that ends on an error and returns early), the log is
///   closed best-effort the same way, with `episode` metadata `log = "dropped before …"` in
///   place of the outcome: a robotics user looks for the log of a failed run under the name
///   they gave, and it holds everything up to the failure. The same holds when writing itself
///   failed: what was written goes under the final name, unfinished, and `finish` returns the
///   error.
/// - A killed process leaves only the temporary file. The log is flushed at each episode-level
///   step (each policy query, the grasp selection, each event): the mcap writer closes its
///   chunk and the buffered bytes go to the OS, so the file holds every completed chunk and
///   [`super::read_partial`] (and `zm-robot inspect`, which finds the temporary file when
///   the log's name is missing) reads it up to the last one. Only `finish` syncs to the disk:
///   a power cut mid-run may lose what the OS had not yet written.
pub struct EpisodeLog {
    writer: Option<Writer>,
    files: Option<Files>,
    error: Option<LogError>,
}

impl EpisodeLog {
    pub fn disabled() -> Self {
        Self {
            writer: None,
            files: None,
            error: None,
        }
    }

    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = path.display().to_string();
        let tmp = zm_core::atomic::sibling(path, "tmp");
        let fail = |message: String| LogError::File {
            file: file.clone(),
            message,
        };
        let out = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| fail(format!("cannot create {}: {e}", tmp.display())))?;
        match Self::start(out) {
            Ok(writer) => Ok(Self {
                writer: Some(writer),
                files: Some(Files {
                    file,
                    path: path.to_path_buf(),
                    tmp,
                }),
                error: None,
            }),
            Err(message) => {
                let _ = std::fs::remove_file(&tmp);
                Err(fail(message))
            }
        }
    }

    /// The MCAP writer with the header, every schema and every channel written.
    fn start(out: File) -> Result<Writer, String> {
        let mut mcap = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("zm-robot ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(out))
            .map_err(|e| format!("cannot start the MCAP file: {e}"))?;
        let mut channels = BTreeMap::new();
        for (topic, schema_name) in TOPICS {
            let body = schema(schema_name)
                .map(|s| s.to_string())
                .unwrap_or_default();
            let schema_id = mcap
                .add_schema(schema_name, "jsonschema", body.as_bytes())
                .map_err(|e| format!("schema {schema_name}: {e}"))?;
            let channel = mcap
                .add_channel(schema_id, topic, "json", &BTreeMap::new())
                .map_err(|e| format!("channel {topic}: {e}"))?;
            channels.insert(topic, channel);
        }
        // The schemas and channels go to the file at once: a killed run's log names them.
        mcap.flush()
            .map_err(|e| format!("cannot write the header: {e}"))?;
        Ok(Writer {
            mcap,
            channels,
            sequence: 0,
        })
    }

    pub fn is_enabled(&self) -> bool {
        self.writer.is_some()
    }

    /// Where the log is being written until it ends (`None` when disabled or ended).
    pub fn unfinished_path(&self) -> Option<&Path> {
        self.files.as_ref().map(|f| f.tmp.as_path())
    }

    /// Keeps the first error and stops writing.
    fn failed(&mut self, what: &str, e: mcap::McapError) {
        let file = self
            .files
            .as_ref()
            .map(|f| f.file.clone())
            .unwrap_or_default();
        self.error = Some(LogError::File {
            file,
            message: format!("{what}: {e}"),
        });
        self.writer = None;
    }

    /// Closes the current chunk and hands the buffered bytes to the OS, so a killed run's file
    /// holds everything up to here.
    fn flush(&mut self) {
        if let Some(w) = self.writer.as_mut()
            && let Err(e) = w.mcap.flush()
        {
            self.failed("flushing", e);
        }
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
            self.failed(&format!("writing {topic}"), e);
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

    /// A predicted chunk (wrist poses, camera frame). Each query is a step of the episode:
    /// the log is flushed after it (the observation it came from included).
    pub fn predicted(&mut self, time_ns: u64, chunk: &[Pose]) {
        self.write(
            "/policy/pred_poses",
            time_ns,
            &foxglove::poses_in_frame(time_ns, CAMERA_FRAME, chunk),
        );
        self.flush();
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
        self.flush();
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

    /// A refusal, a stop or a milestone, flushed at once: the reason a run stopped must
    /// survive a kill right after it.
    pub fn event(&mut self, time_ns: u64, level: Level, message: &str) {
        self.write(
            "/safety/events",
            time_ns,
            &foxglove::log(time_ns, level, "zm-robot", message),
        );
        self.flush();
    }

    /// Writes the `episode` metadata record, closes and syncs the file and renames it to the
    /// log's name. After a write error the unfinished file is renamed all the same (it reads up
    /// to its last complete chunk) and the error is returned.
    pub fn finish(mut self, metadata: BTreeMap<String, String>) -> Result<(), LogError> {
        let Some(files) = self.files.take() else {
            return Ok(());
        };
        let closed = match (self.error.take(), self.writer.take()) {
            (Some(e), _) => Err(e),
            (None, Some(w)) => close(w, metadata).map_err(|message| LogError::File {
                file: files.file.clone(),
                message,
            }),
            (None, None) => Ok(()),
        };
        let published = files.publish();
        closed.and(published)
    }
}

impl Files {
    /// Renames the temporary file to the log's name.
    fn publish(&self) -> Result<(), LogError> {
        zm_core::atomic::publish(&self.tmp, &self.path).map_err(|e| LogError::File {
            file: self.file.clone(),
            message: format!("cannot rename {} into place: {e}", self.tmp.display()),
        })
    }
}

/// Writes the `episode` metadata and the summary, and syncs the file.
fn close(mut w: Writer, metadata: BTreeMap<String, String>) -> Result<(), String> {
    let record = Metadata {
        name: EPISODE_METADATA.into(),
        metadata,
    };
    w.mcap
        .write_metadata(&record)
        .map_err(|e| format!("metadata: {e}"))?;
    w.mcap.finish().map_err(|e| format!("cannot finish: {e}"))?;
    let file = w
        .mcap
        .into_inner()
        .into_inner()
        .map_err(|e| format!("cannot flush: {}", e.error()))?;
    file.sync_all().map_err(|e| format!("cannot sync: {e}"))
}

impl Drop for EpisodeLog {
    /// A log dropped without [`EpisodeLog::finish`] is closed best-effort under its name (see
    /// the type's documentation); what cannot be done is reported on stderr, the only place
    /// left to say it.
    fn drop(&mut self) {
        let Some(files) = self.files.take() else {
            return;
        };
        if let Some(w) = self.writer.take() {
            let note = BTreeMap::from([(DROPPED_KEY.to_string(), DROPPED_NOTE.to_string())]);
            if let Err(message) = close(w, note) {
                eprintln!("zm-robot: {}: {message}", files.file);
            }
        }
        if let Err(e) = files.publish() {
            eprintln!("zm-robot: {e}");
        }
    }
}
