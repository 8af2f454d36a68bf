//! The EPIC-Fields JSON format, read in one streaming pass with typed visitors (the real files are
//! several MB, so no `serde_json::Value` tree is built) and written back for the generator.
//!
//! While it parses, the reader keeps the path of the value it is in (`images.frame_0000000001.jpg[2]`,
//! `points[17][4]`, `camera.params`), so that an error, from the JSON syntax or from a value that
//! makes no sense, names the field it happened in.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fmt;
use std::io;

use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::ser::{Serialize, SerializeMap, Serializer};

use super::fields::{EpicFields, SparsePoint};
use super::frames::{frame_name, parse_frame_name};
use zm_core::camera::Intrinsics;
use zm_core::pose::{Pose, pose_from_colmap, pose_to_colmap};

/// How far from 1 a stored quaternion's norm may be. COLMAP writes unit quaternions at full
/// precision; a norm off by more than this means the numbers were damaged, not rounded.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

/// The camera models the reader understands, with their COLMAP parameter lists.
const SUPPORTED_MODELS: &str = "OPENCV (fx,fy,cx,cy,k1,k2,p1,p2), PINHOLE (fx,fy,cx,cy), \
     SIMPLE_PINHOLE (f,cx,cy), SIMPLE_RADIAL (f,cx,cy,k), RADIAL (f,cx,cy,k1,k2)";

/// Parses a whole EPIC-Fields document. The error carries the path of the field it arose in.
pub(super) fn parse(bytes: &[u8]) -> Result<EpicFields, (String, serde_json::Error)> {
    let path = FieldPath::default();
    let mut deserializer = serde_json::Deserializer::from_slice(bytes);
    let fields = Document { path: &path }
        .deserialize(&mut deserializer)
        .map_err(|e| (path.render(), e))?;
    deserializer
        .end()
        .map_err(|e| ("(after the document)".to_owned(), e))?;
    Ok(fields)
}

/// Writes the document as EPIC-Fields does, with the camera always as `OPENCV` (the model
/// [`Intrinsics`] holds). Non-finite numbers, which JSON cannot hold, are refused.
pub(super) fn write(writer: &mut impl io::Write, fields: &EpicFields) -> io::Result<()> {
    check_finite(fields)?;
    serde_json::to_writer(writer, &DocumentOut(fields))?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Where the parser is.

enum Segment {
    Key(String),
    Index(usize),
}

/// The path of the value being parsed. Entries are popped only on success, so after an error it
/// still points at the value that failed.
#[derive(Default)]
struct FieldPath(RefCell<Vec<Segment>>);

impl FieldPath {
    fn push_key(&self, key: &str) {
        self.0.borrow_mut().push(Segment::Key(key.to_owned()));
    }

    fn push_index(&self, index: usize) {
        self.0.borrow_mut().push(Segment::Index(index));
    }

    fn pop(&self) {
        self.0.borrow_mut().pop();
    }

    fn render(&self) -> String {
        let segments = self.0.borrow();
        if segments.is_empty() {
            return "(top level)".to_owned();
        }
        let mut out = String::new();
        for segment in segments.iter() {
            match segment {
                Segment::Key(key) if out.is_empty() => out.push_str(key),
                Segment::Key(key) => {
                    out.push('.');
                    out.push_str(key);
                }
                Segment::Index(i) => out.push_str(&format!("[{i}]")),
            }
        }
        out
    }

    /// An error about the child `key` of the current value.
    fn error_at<E: de::Error>(&self, key: &str, message: impl fmt::Display) -> E {
        self.push_key(key);
        E::custom(message)
    }
}

fn set_once<T, E: de::Error>(slot: &mut Option<T>, value: T) -> Result<(), E> {
    if slot.is_some() {
        return Err(E::custom("the key appears twice"));
    }
    *slot = Some(value);
    Ok(())
}

fn required<T, E: de::Error>(path: &FieldPath, key: &str, slot: Option<T>) -> Result<T, E> {
    slot.ok_or_else(|| path.error_at(key, "missing"))
}

// ---------------------------------------------------------------------------------------------
// The top level: {"camera": ..., "images": ..., "points": ...}; other keys are ignored.

#[derive(Clone, Copy)]
struct Document<'p> {
    path: &'p FieldPath,
}

impl<'de> DeserializeSeed<'de> for Document<'_> {
    type Value = EpicFields;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<EpicFields, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for Document<'_> {
    type Value = EpicFields;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an EPIC-Fields object with \"camera\", \"images\" and \"points\"")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<EpicFields, A::Error> {
        let path = self.path;
        let (mut camera, mut images, mut points) = (None, None, None);
        while let Some(key) = map.next_key::<String>()? {
            path.push_key(&key);
            match key.as_str() {
                "camera" => set_once(&mut camera, map.next_value_seed(CameraSeed { path })?)?,
                "images" => set_once(&mut images, map.next_value_seed(ImagesSeed { path })?)?,
                "points" => set_once(&mut points, map.next_value_seed(PointsSeed { path })?)?,
                _ => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
            path.pop();
        }
        let (camera_id, camera) = required(path, "camera", camera)?;
        Ok(EpicFields {
            camera_id,
            camera,
            images: required(path, "images", images)?,
            points: required(path, "points", points)?,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// "camera": {"id", "model", "width", "height", "params"}

#[derive(Clone, Copy)]
struct CameraSeed<'p> {
    path: &'p FieldPath,
}

impl<'de> DeserializeSeed<'de> for CameraSeed<'_> {
    type Value = (i64, Intrinsics);

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for CameraSeed<'_> {
    type Value = (i64, Intrinsics);

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a camera object with id, model, width, height and params")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let path = self.path;
        let (mut id, mut model, mut width, mut height, mut params) = (None, None, None, None, None);
        while let Some(key) = map.next_key::<String>()? {
            path.push_key(&key);
            match key.as_str() {
                "id" => set_once(&mut id, map.next_value::<i64>()?)?,
                "model" => set_once(&mut model, map.next_value::<String>()?)?,
                "width" => set_once(&mut width, map.next_value::<u32>()?)?,
                "height" => set_once(&mut height, map.next_value::<u32>()?)?,
                "params" => set_once(&mut params, map.next_value_seed(NumberList { path })?)?,
                _ => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
            path.pop();
        }
        let id = required(path, "id", id)?;
        let model: String = required(path, "model", model)?;
        let width = required(path, "width", width)?;
        let height = required(path, "height", height)?;
        let params: Vec<f64> = required(path, "params", params)?;
        if width == 0 || height == 0 {
            return Err(path.error_at(
                if width == 0 { "width" } else { "height" },
                "the image size must be positive",
            ));
        }
        let camera = intrinsics_from_colmap(&model, width, height, &params)
            .map_err(|(key, message)| path.error_at::<A::Error>(key, message))?;
        Ok((id, camera))
    }
}

/// Builds [`Intrinsics`] from a COLMAP camera model and its parameter list. The error names the
/// camera key at fault.
fn intrinsics_from_colmap(
    model: &str,
    width: u32,
    height: u32,
    params: &[f64],
) -> Result<Intrinsics, (&'static str, String)> {
    let expected = match model {
        "OPENCV" => 8,
        "PINHOLE" | "SIMPLE_RADIAL" => 4,
        "SIMPLE_PINHOLE" => 3,
        "RADIAL" => 5,
        _ => {
            return Err((
                "model",
                format!("unsupported camera model {model:?}; supported: {SUPPORTED_MODELS}"),
            ));
        }
    };
    if params.len() != expected {
        return Err((
            "params",
            format!(
                "model {model} takes {expected} parameters, found {}",
                params.len()
            ),
        ));
    }
    let p = params;
    let (fx, fy, cx, cy, distortion) = match model {
        "OPENCV" => (p[0], p[1], p[2], p[3], [p[4], p[5], p[6], p[7]]),
        "PINHOLE" => (p[0], p[1], p[2], p[3], [0.0; 4]),
        "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], [0.0; 4]),
        "SIMPLE_RADIAL" => (p[0], p[0], p[1], p[2], [p[3], 0.0, 0.0, 0.0]),
        _ => (p[0], p[0], p[1], p[2], [p[3], p[4], 0.0, 0.0]),
    };
    if !(fx > 0.0 && fy > 0.0) {
        return Err((
            "params",
            format!("focal lengths must be positive, found {fx}, {fy}"),
        ));
    }
    Ok(Intrinsics {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion,
    })
}

// ---------------------------------------------------------------------------------------------
// "images": {"frame_0000000001.jpg": [qw, qx, qy, qz, tx, ty, tz], ...}

#[derive(Clone, Copy)]
struct ImagesSeed<'p> {
    path: &'p FieldPath,
}

impl<'de> DeserializeSeed<'de> for ImagesSeed<'_> {
    type Value = BTreeMap<u64, Pose>;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for ImagesSeed<'_> {
    type Value = BTreeMap<u64, Pose>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an object from frame names to [qw, qx, qy, qz, tx, ty, tz]")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let path = self.path;
        let mut images = BTreeMap::new();
        while let Some(key) = map.next_key::<String>()? {
            path.push_key(&key);
            let frame = parse_frame_name(&key).ok_or_else(|| {
                de::Error::custom("not a frame name like \"frame_0000000001.jpg\"")
            })?;
            let entry = map.next_value_seed(Numbers::<7> { path })?;
            let t_cw = colmap_pose(entry).map_err(de::Error::custom)?;
            if images.insert(frame, t_cw).is_some() {
                return Err(de::Error::custom(format!(
                    "frame {frame} is registered twice"
                )));
            }
            path.pop();
        }
        Ok(images)
    }
}

/// `T_cw` from a stored `[qw, qx, qy, qz, tx, ty, tz]`, refusing quaternions that are not
/// (nearly) unit length.
fn colmap_pose(entry: [f64; 7]) -> Result<Pose, String> {
    let [qw, qx, qy, qz, tx, ty, tz] = entry;
    let norm = (qw * qw + qx * qx + qy * qy + qz * qz).sqrt();
    // Written so that a NaN norm fails the test too.
    let is_unit = (norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE;
    if !is_unit {
        return Err(format!(
            "quaternion [{qw}, {qx}, {qy}, {qz}] has norm {norm}, expected a unit quaternion"
        ));
    }
    Ok(pose_from_colmap([qw, qx, qy, qz], [tx, ty, tz]))
}

// ---------------------------------------------------------------------------------------------
// "points": [[x, y, z, r, g, b], ...], colours as integers or floats in 0..=255

#[derive(Clone, Copy)]
struct PointsSeed<'p> {
    path: &'p FieldPath,
}

impl<'de> DeserializeSeed<'de> for PointsSeed<'_> {
    type Value = Vec<SparsePoint>;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for PointsSeed<'_> {
    type Value = Vec<SparsePoint>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of [x, y, z, r, g, b]")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let path = self.path;
        let mut points = Vec::with_capacity(seq.size_hint().unwrap_or(0));
        loop {
            path.push_index(points.len());
            let Some(entry) = seq.next_element_seed(Numbers::<6> { path })? else {
                path.pop();
                return Ok(points);
            };
            let [x, y, z, r, g, b] = entry;
            let mut rgb = [0u8; 3];
            for (channel, (slot, value)) in rgb.iter_mut().zip([r, g, b]).enumerate() {
                *slot = colour_byte(value).ok_or_else(|| {
                    path.push_index(3 + channel);
                    de::Error::custom(format!("colour {value} is outside 0..=255"))
                })?;
            }
            points.push(SparsePoint {
                xyz: [x, y, z],
                rgb,
            });
            path.pop();
        }
    }
}

fn colour_byte(value: f64) -> Option<u8> {
    (0.0..=255.0).contains(&value).then(|| value.round() as u8)
}

// ---------------------------------------------------------------------------------------------
// Number arrays.

/// Exactly `N` numbers (integers are accepted where floats are stored).
#[derive(Clone, Copy)]
struct Numbers<'p, const N: usize> {
    path: &'p FieldPath,
}

impl<'de, const N: usize> DeserializeSeed<'de> for Numbers<'_, N> {
    type Value = [f64; N];

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de, const N: usize> Visitor<'de> for Numbers<'_, N> {
    type Value = [f64; N];

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "an array of {N} numbers")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = [0.0; N];
        for (i, slot) in out.iter_mut().enumerate() {
            self.path.push_index(i);
            let Some(value) = seq.next_element::<f64>()? else {
                self.path.pop();
                return Err(de::Error::invalid_length(i, &self));
            };
            *slot = value;
            self.path.pop();
        }
        if seq.next_element::<IgnoredAny>()?.is_some() {
            return Err(de::Error::custom(format!("more than {N} numbers")));
        }
        Ok(out)
    }
}

/// Any number of numbers (the camera's parameter list, whose length depends on the model).
#[derive(Clone, Copy)]
struct NumberList<'p> {
    path: &'p FieldPath,
}

impl<'de> DeserializeSeed<'de> for NumberList<'_> {
    type Value = Vec<f64>;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for NumberList<'_> {
    type Value = Vec<f64>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of numbers")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::new();
        loop {
            self.path.push_index(out.len());
            let Some(value) = seq.next_element::<f64>()? else {
                self.path.pop();
                return Ok(out);
            };
            out.push(value);
            self.path.pop();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Writing.

struct DocumentOut<'a>(&'a EpicFields);

#[derive(serde::Serialize)]
struct CameraOut {
    id: i64,
    model: &'static str,
    width: u32,
    height: u32,
    params: [f64; 8],
}

struct ImagesOut<'a>(&'a BTreeMap<u64, Pose>);

impl Serialize for DocumentOut<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let fields = self.0;
        let c = &fields.camera;
        let [k1, k2, p1, p2] = c.distortion;
        let camera = CameraOut {
            id: fields.camera_id,
            model: "OPENCV",
            width: c.width,
            height: c.height,
            params: [c.fx, c.fy, c.cx, c.cy, k1, k2, p1, p2],
        };
        let points = fields.points.iter().map(|p| {
            let ([x, y, z], [r, g, b]) = (p.xyz, p.rgb);
            (x, y, z, r, g, b)
        });
        let mut map = serializer.serialize_map(Some(3))?;
        map.serialize_entry("camera", &camera)?;
        map.serialize_entry("images", &ImagesOut(&fields.images))?;
        map.serialize_entry("points", &PointsOut(points))?;
        map.end()
    }
}

impl Serialize for ImagesOut<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(
            self.0
                .iter()
                .map(|(&frame, t_cw)| (frame_name(frame), pose_to_colmap(t_cw))),
        )
    }
}

/// A sequence serialized from an iterator that can be cloned (serialization takes `&self`).
struct PointsOut<I>(I);

impl<I, T> Serialize for PointsOut<I>
where
    I: Iterator<Item = T> + Clone,
    T: Serialize,
{
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.0.clone())
    }
}

fn check_finite(fields: &EpicFields) -> io::Result<()> {
    let invalid = |what: String| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("EPIC-Fields cannot store a non-finite {what}"),
        )
    };
    let c = &fields.camera;
    let camera_numbers = [c.fx, c.fy, c.cx, c.cy];
    if !camera_numbers
        .iter()
        .chain(&c.distortion)
        .all(|v| v.is_finite())
    {
        return Err(invalid("camera parameter".into()));
    }
    for (frame, t_cw) in &fields.images {
        if !pose_to_colmap(t_cw).iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("pose of frame {frame}")));
        }
    }
    for (i, point) in fields.points.iter().enumerate() {
        if !point.xyz.iter().all(|v| v.is_finite()) {
            return Err(invalid(format!("point {i}")));
        }
    }
    Ok(())
}
