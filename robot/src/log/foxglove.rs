//! Foxglove message bodies as JSON (bytes as base64, time as `{sec, nsec}`).

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use serde_json::{Value, json};
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

use crate::grasp::GraspCandidate;
use crate::gripper::GripperGeometry;
use crate::robot::DepthImage;

pub fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

pub fn pose(p: &Pose) -> Value {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    json!({
        "position": {"x": t.x, "y": t.y, "z": t.z},
        "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}
    })
}

pub fn frame_transform(ns: u64, parent: &str, child: &str, t_parent_child: &Pose) -> Value {
    let p = pose(t_parent_child);
    json!({
        "timestamp": time(ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": p["position"],
        "rotation": p["orientation"]
    })
}

pub fn compressed_image(ns: u64, frame_id: &str, jpeg: &[u8]) -> Value {
    json!({
        "timestamp": time(ns),
        "frame_id": frame_id,
        "data": STANDARD.encode(jpeg),
        "format": "jpeg"
    })
}

/// Depth as a `32FC1` image, NaN where nothing was measured.
pub fn depth_image(ns: u64, frame_id: &str, depth: &DepthImage) -> Value {
    let mut bytes = Vec::with_capacity(depth.data.len() * 4);
    for z in &depth.data {
        let v = if z.is_finite() && *z > 0.0 {
            *z
        } else {
            f32::NAN
        };
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    json!({
        "timestamp": time(ns),
        "frame_id": frame_id,
        "width": depth.width,
        "height": depth.height,
        "encoding": "32FC1",
        "step": depth.width * 4,
        "data": STANDARD.encode(bytes)
    })
}

pub fn camera_calibration(ns: u64, frame_id: &str, k: &Intrinsics) -> Value {
    let [k1, k2, p1, p2] = k.distortion;
    json!({
        "timestamp": time(ns),
        "frame_id": frame_id,
        "width": k.width,
        "height": k.height,
        "distortion_model": "plumb_bob",
        "D": [k1, k2, p1, p2, 0.0],
        "K": [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    })
}

pub fn pose_in_frame(ns: u64, frame_id: &str, p: &Pose) -> Value {
    json!({"timestamp": time(ns), "frame_id": frame_id, "pose": pose(p)})
}

pub fn poses_in_frame(ns: u64, frame_id: &str, poses: &[Pose]) -> Value {
    json!({
        "timestamp": time(ns),
        "frame_id": frame_id,
        "poses": poses.iter().map(pose).collect::<Vec<_>>()
    })
}

/// Grasp candidates as boxes of the open gripper; the selected one green, others shaded red to
/// yellow by score. Replaces whatever an earlier update showed.
pub fn grasp_scene(
    ns: u64,
    frame_id: &str,
    candidates: &[GraspCandidate],
    selected: Option<&GraspCandidate>,
    gripper: &GripperGeometry,
) -> Value {
    let max_score = candidates
        .iter()
        .map(|c| c.score)
        .fold(f64::MIN_POSITIVE, f64::max);
    let entity = |id: String, c: &GraspCandidate, chosen: bool| {
        let s = (c.score / max_score).clamp(0.0, 1.0);
        let colour = if chosen {
            json!({"r": 0.1, "g": 0.9, "b": 0.2, "a": 0.9})
        } else {
            json!({"r": 0.9, "g": 0.2 + 0.7 * s, "b": 0.1, "a": 0.35})
        };
        let cubes: Vec<Value> = gripper
            .collision_boxes(c.width.max(0.005))
            .iter()
            .map(|b| {
                let h = b.half_extents * 2.0;
                json!({
                    "pose": pose(&(c.t_c_tcp * b.t_tcp_box)),
                    "size": {"x": h.x, "y": h.y, "z": h.z},
                    "color": colour
                })
            })
            .collect();
        json!({
            "timestamp": time(ns),
            "frame_id": frame_id,
            "id": id,
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false,
            "metadata": [
                {"key": "score", "value": format!("{:.4}", c.score)},
                {"key": "width", "value": format!("{:.4}", c.width)},
                {"key": "origin", "value": format!("{:?}", c.origin)}
            ],
            "cubes": cubes
        })
    };
    let mut entities: Vec<Value> = candidates
        .iter()
        .enumerate()
        .map(|(i, c)| entity(format!("grasp_{i}"), c, false))
        .collect();
    if let Some(c) = selected {
        entities.push(entity("selected".into(), c, true));
    }
    json!({
        "deletions": [{"timestamp": time(ns), "type": 1, "id": ""}],
        "entities": entities
    })
}

/// Foxglove log levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info = 2,
    Warning = 3,
    Error = 4,
}

pub fn log(ns: u64, level: Level, name: &str, message: &str) -> Value {
    json!({
        "timestamp": time(ns),
        "level": level as i32,
        "message": message,
        "name": name,
        "file": "",
        "line": 0
    })
}
