//! Foxglove's message schemas as JSON Schema documents (the subset of fields this crate writes;
//! the names are Foxglove's, which is what makes Foxglove's panels pick the topics up).

use serde_json::{Value, json};

fn time() -> Value {
    json!({
        "type": "object", "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}
        }
    })
}

fn vector3() -> Value {
    json!({
        "type": "object", "title": "foxglove.Vector3",
        "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}
    })
}

fn quaternion() -> Value {
    json!({
        "type": "object", "title": "foxglove.Quaternion",
        "properties": {
            "x": {"type": "number"}, "y": {"type": "number"},
            "z": {"type": "number"}, "w": {"type": "number"}
        }
    })
}

fn pose() -> Value {
    json!({
        "type": "object", "title": "foxglove.Pose",
        "properties": {"position": vector3(), "orientation": quaternion()}
    })
}

fn color() -> Value {
    json!({
        "type": "object", "title": "foxglove.Color",
        "properties": {
            "r": {"type": "number"}, "g": {"type": "number"},
            "b": {"type": "number"}, "a": {"type": "number"}
        }
    })
}

fn document(name: &str, description: &str, properties: Value) -> Value {
    json!({
        "title": name,
        "description": description,
        "$comment": "Subset of the schema published by Foxglove (github.com/foxglove/schemas)",
        "type": "object",
        "properties": properties
    })
}

/// The JSON Schema of a Foxglove message type by its full name.
pub fn schema(name: &str) -> Option<Value> {
    let doc = match name {
        "foxglove.FrameTransform" => document(
            name,
            "A transform between two reference frames in 3D space",
            json!({
                "timestamp": time(),
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": vector3(),
                "rotation": quaternion()
            }),
        ),
        "foxglove.CompressedImage" => document(
            name,
            "A compressed image",
            json!({
                "timestamp": time(),
                "frame_id": {"type": "string"},
                "data": {"type": "string", "contentEncoding": "base64"},
                "format": {"type": "string"}
            }),
        ),
        "foxglove.RawImage" => document(
            name,
            "A raw image",
            json!({
                "timestamp": time(),
                "frame_id": {"type": "string"},
                "width": {"type": "integer", "minimum": 0},
                "height": {"type": "integer", "minimum": 0},
                "encoding": {"type": "string"},
                "step": {"type": "integer", "minimum": 0},
                "data": {"type": "string", "contentEncoding": "base64"}
            }),
        ),
        "foxglove.CameraCalibration" => document(
            name,
            "Camera calibration parameters",
            json!({
                "timestamp": time(),
                "frame_id": {"type": "string"},
                "width": {"type": "integer", "minimum": 0},
                "height": {"type": "integer", "minimum": 0},
                "distortion_model": {"type": "string"},
                "D": {"type": "array", "items": {"type": "number"}},
                "K": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
                "R": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
                "P": {"type": "array", "items": {"type": "number"}, "minItems": 12, "maxItems": 12}
            }),
        ),
        "foxglove.PoseInFrame" => document(
            name,
            "A timestamped pose for an object or reference frame in 3D space",
            json!({"timestamp": time(), "frame_id": {"type": "string"}, "pose": pose()}),
        ),
        "foxglove.PosesInFrame" => document(
            name,
            "An array of timestamped poses for an object or reference frame in 3D space",
            json!({
                "timestamp": time(),
                "frame_id": {"type": "string"},
                "poses": {"type": "array", "items": pose()}
            }),
        ),
        "foxglove.SceneUpdate" => document(
            name,
            "An update to the entities displayed in a 3D scene",
            json!({
                "deletions": {"type": "array", "items": {
                    "type": "object", "title": "foxglove.SceneEntityDeletion",
                    "properties": {
                        "timestamp": time(),
                        "type": {"type": "integer", "oneOf": [
                            {"title": "MATCHING_ID", "const": 0},
                            {"title": "ALL", "const": 1}
                        ]},
                        "id": {"type": "string"}
                    }
                }},
                "entities": {"type": "array", "items": {
                    "type": "object", "title": "foxglove.SceneEntity",
                    "properties": {
                        "timestamp": time(),
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": {"type": "object", "title": "duration", "properties": {
                            "sec": {"type": "integer"}, "nsec": {"type": "integer"}
                        }},
                        "frame_locked": {"type": "boolean"},
                        "metadata": {"type": "array", "items": {
                            "type": "object", "title": "foxglove.KeyValuePair",
                            "properties": {"key": {"type": "string"}, "value": {"type": "string"}}
                        }},
                        "cubes": {"type": "array", "items": {
                            "type": "object", "title": "foxglove.CubePrimitive",
                            "properties": {"pose": pose(), "size": vector3(), "color": color()}
                        }}
                    }
                }}
            }),
        ),
        "foxglove.Log" => document(
            name,
            "A log message",
            json!({
                "timestamp": time(),
                "level": {"type": "integer", "oneOf": [
                    {"title": "UNKNOWN", "const": 0}, {"title": "DEBUG", "const": 1},
                    {"title": "INFO", "const": 2}, {"title": "WARNING", "const": 3},
                    {"title": "ERROR", "const": 4}, {"title": "FATAL", "const": 5}
                ]},
                "message": {"type": "string"},
                "name": {"type": "string"},
                "file": {"type": "string"},
                "line": {"type": "integer", "minimum": 0}
            }),
        ),
        _ => return None,
    };
    Some(doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_titled_with_its_name() {
        for name in [
            "foxglove.FrameTransform",
            "foxglove.CompressedImage",
            "foxglove.RawImage",
            "foxglove.CameraCalibration",
            "foxglove.PoseInFrame",
            "foxglove.PosesInFrame",
            "foxglove.SceneUpdate",
            "foxglove.Log",
        ] {
            assert_eq!(schema(name).unwrap()["title"], name);
        }
        assert!(schema("foxglove.Nope").is_none());
    }
}
