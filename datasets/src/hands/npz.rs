//! HaMeR's own per-frame output, saved as an `.npz` with its key names (one row per detection):
//!
//! | key | shape | meaning |
//! |---|---|---|
//! | `pred_keypoints_3d` | (N, 21, 3) | joints relative to the hand, OpenPose order |
//! | `pred_cam_t_full` | (N, 3) | hand translation in the camera of the full image |
//! | `global_orient` | (N, 1, 3, 3) or (N, 3, 3) | hand rotation |
//! | `is_right` | (N,) | 1 right, 0 left |
//! | `confidence` or `scores` | (N,), optional | detector confidence |
//! | `contact` | (N,), optional | 100DOH contact state −1..=4 |
//!
//! Any float, integer or bool dtype is accepted (HaMeR saves f32), in C or Fortran order.
//!
//! **Left hands.** HaMeR only knows right hands: it runs a left hand on a horizontally flipped
//! crop, so its 3-D output for that hand lives in a mirrored camera, x ↦ −x. HaMeR's demo
//! un-mirrors the translation *before* it computes `pred_cam_t_full` (it negates the crop camera's
//! tx), but un-mirrors the joints and vertices only when rendering (`verts[:,0] *= 2·is_right−1`).
//! So for a left hand the camera-frame joints are `(−kx, ky, kz) + pred_cam_t_full`, and for a
//! right hand `k + pred_cam_t_full`. The rotation is mirrored too (the true one is F·R·F with
//! F = diag(−1, 1, 1)), but it is kept raw here, as the fixture schema keeps it, so that
//! [`super::wrist::WristConvention`] alone decides whether to undo it.

use std::io::{Cursor, Read, Write};
use std::path::Path;

use nalgebra::Matrix3;
use npyz::npz::{NpzArchive, NpzWriter};
use npyz::{DType, NpyFile, Order, TypeChar, WriterBuilder};

use super::{FrameHands, Hand, JOINT_COUNT, Side, is_contact_state};
use crate::error::{ReadError, read_file};

pub const KEY_KEYPOINTS: &str = "pred_keypoints_3d";
pub const KEY_CAM_T_FULL: &str = "pred_cam_t_full";
pub const KEY_GLOBAL_ORIENT: &str = "global_orient";
pub const KEY_IS_RIGHT: &str = "is_right";
pub const KEY_CONFIDENCE: &str = "confidence";
/// Read when `confidence` is absent (the name ViTPose/detectron pipelines use).
pub const KEY_SCORES: &str = "scores";
pub const KEY_CONTACT: &str = "contact";

/// The confidence given to every detection when the file has none: the first detection of each
/// side then wins, and the two hands tie on confidence.
pub const DEFAULT_CONFIDENCE: f64 = 1.0;

/// One member array is never larger than this; HaMeR output for a frame is a few KiB, and the
/// limit keeps a corrupt size field from allocating the machine away.
const MAX_ARRAY_BYTES: u64 = 64 << 20;

/// HaMeR's detections of one frame, exactly as stored (left hands still mirrored).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HamerDetections {
    /// `pred_keypoints_3d`, in HaMeR's (for left hands mirrored) hand-centred frame.
    pub keypoints_3d: Vec<[[f64; 3]; JOINT_COUNT]>,
    /// `pred_cam_t_full`, already in the true (unflipped) camera.
    pub cam_t_full: Vec<[f64; 3]>,
    pub global_orient: Vec<Matrix3<f64>>,
    pub is_right: Vec<bool>,
    pub confidence: Option<Vec<f64>>,
    pub contact: Option<Vec<i32>>,
}

impl HamerDetections {
    pub fn len(&self) -> usize {
        self.is_right.len()
    }

    pub fn is_empty(&self) -> bool {
        self.is_right.is_empty()
    }

    fn confidence_of(&self, i: usize) -> f64 {
        self.confidence
            .as_ref()
            .and_then(|c| c.get(i).copied())
            .unwrap_or(DEFAULT_CONFIDENCE)
    }

    /// Camera-frame joints of detection `i` (see the module docs for the left-hand mirror).
    pub fn camera_joints(&self, i: usize) -> Option<[[f64; 3]; JOINT_COUNT]> {
        let keypoints = self.keypoints_3d.get(i)?;
        let t = self.cam_t_full.get(i)?;
        let mirror = if *self.is_right.get(i)? { 1.0 } else { -1.0 };
        Some(keypoints.map(|k| [mirror * k[0] + t[0], k[1] + t[1], k[2] + t[2]]))
    }

    /// The best detection per side (highest confidence; the first on a tie; NaN never wins)
    /// as a [`FrameHands`], with its contact state when the file has one.
    pub fn to_frame_hands(&self) -> FrameHands {
        let mut frame = FrameHands::default();
        for side in [Side::Left, Side::Right] {
            let Some(best) = self.best_of(side) else {
                continue;
            };
            let hand = self
                .camera_joints(best)
                .zip(self.global_orient.get(best))
                .map(|(joints, orient)| Hand {
                    side,
                    joints,
                    global_orient: *orient,
                    confidence: self.confidence_of(best),
                });
            let contact = self.contact.as_ref().and_then(|c| c.get(best).copied());
            match side {
                Side::Left => (frame.left, frame.contact_left) = (hand, contact),
                Side::Right => (frame.right, frame.contact_right) = (hand, contact),
            }
        }
        frame
    }

    fn best_of(&self, side: Side) -> Option<usize> {
        let wanted = side == Side::Right;
        let mut best: Option<(usize, f64)> = None;
        for (i, _) in self
            .is_right
            .iter()
            .enumerate()
            .filter(|(_, r)| **r == wanted)
        {
            let confidence = self.confidence_of(i);
            let better = match best {
                None => true,
                // `>` keeps the first on ties and never prefers a NaN.
                Some((_, c)) => confidence > c || c.is_nan() && !confidence.is_nan(),
            };
            if better {
                best = Some((i, confidence));
            }
        }
        best.map(|(i, _)| i)
    }
}

/// Reads a HaMeR `.npz` and keeps the best detection per side.
pub fn read_hands_npz(path: &Path) -> Result<FrameHands, ReadError> {
    Ok(read_hamer_npz(path)?.to_frame_hands())
}

/// Reads a HaMeR `.npz` as stored, every detection.
pub fn read_hamer_npz(path: &Path) -> Result<HamerDetections, ReadError> {
    let bytes = read_file(path)?;
    parse_hamer_npz(path, bytes)
}

/// Parses the bytes of a HaMeR `.npz`; `path` only names the file in errors.
pub fn parse_hamer_npz(path: &Path, bytes: Vec<u8>) -> Result<HamerDetections, ReadError> {
    let mut archive = NpzArchive::new(Cursor::new(bytes))
        .map_err(|e| ReadError::field(path, "(archive)", format!("not a readable .npz: {e}")))?;
    let mut member = |name: &str| read_member(path, &mut archive, name);
    let keypoints = member(KEY_KEYPOINTS)?;
    let cam_t = member(KEY_CAM_T_FULL)?;
    let orient = member(KEY_GLOBAL_ORIENT)?;
    let is_right = member(KEY_IS_RIGHT)?;
    let confidence = match member(KEY_CONFIDENCE)? {
        Some(array) => Some(array),
        None => member(KEY_SCORES)?,
    };
    let contact = member(KEY_CONTACT)?;

    let need = |array: Option<Array>, key: &str| {
        array.ok_or_else(|| ReadError::field(path, key, "missing from the .npz"))
    };
    let is_right = need(is_right, KEY_IS_RIGHT)?;
    let n = is_right.expect_shape(path, KEY_IS_RIGHT, &[&[None]], None)?;
    let keypoints = need(keypoints, KEY_KEYPOINTS)?;
    keypoints.expect_shape(path, KEY_KEYPOINTS, &[&[None, Some(21), Some(3)]], Some(n))?;
    let cam_t = need(cam_t, KEY_CAM_T_FULL)?;
    cam_t.expect_shape(path, KEY_CAM_T_FULL, &[&[None, Some(3)]], Some(n))?;
    let orient = need(orient, KEY_GLOBAL_ORIENT)?;
    let orient_shapes: &[&[Option<u64>]] = &[
        &[None, Some(1), Some(3), Some(3)],
        &[None, Some(3), Some(3)],
    ];
    orient.expect_shape(path, KEY_GLOBAL_ORIENT, orient_shapes, Some(n))?;

    let confidence = match confidence {
        Some(array) => {
            let key = array.name.clone();
            array.expect_shape(path, &key, &[&[None]], Some(n))?;
            Some(array.data)
        }
        None => None,
    };
    let contact = match contact {
        Some(array) => {
            array.expect_shape(path, KEY_CONTACT, &[&[None]], Some(n))?;
            Some(contact_states(path, &array.data)?)
        }
        None => None,
    };
    Ok(HamerDetections {
        keypoints_3d: keypoints
            .data
            .chunks_exact(JOINT_COUNT * 3)
            .map(joints_from_flat)
            .collect(),
        cam_t_full: cam_t
            .data
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
        global_orient: orient
            .data
            .chunks_exact(9)
            .map(Matrix3::from_row_slice)
            .collect(),
        is_right: is_right.data.iter().map(|&x| x > 0.5).collect(),
        confidence,
        contact,
    })
}

fn joints_from_flat(flat: &[f64]) -> [[f64; 3]; JOINT_COUNT] {
    let mut joints = [[0.0; 3]; JOINT_COUNT];
    for (joint, xyz) in joints.iter_mut().zip(flat.chunks_exact(3)) {
        *joint = [xyz[0], xyz[1], xyz[2]];
    }
    joints
}

fn contact_states(path: &Path, values: &[f64]) -> Result<Vec<i32>, ReadError> {
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let state = v as i64;
            if state as f64 == v && is_contact_state(state) {
                Ok(state as i32)
            } else {
                Err(ReadError::field(
                    path,
                    format!("{KEY_CONTACT}[{i}]"),
                    format!("expected a contact state -1..=4, got {v}"),
                ))
            }
        })
        .collect()
}

/// One member array, in C order, as f64.
struct Array {
    name: String,
    shape: Vec<u64>,
    data: Vec<f64>,
}

impl Array {
    /// Checks the shape against the accepted patterns (`None` = any length) and that the first
    /// axis is `rows`; returns the first axis.
    fn expect_shape(
        &self,
        path: &Path,
        key: &str,
        patterns: &[&[Option<u64>]],
        rows: Option<u64>,
    ) -> Result<u64, ReadError> {
        let fits = |pattern: &&[Option<u64>]| {
            pattern.len() == self.shape.len()
                && pattern
                    .iter()
                    .zip(&self.shape)
                    .all(|(want, have)| want.is_none_or(|w| w == *have))
        };
        let describe = |pattern: &[Option<u64>]| {
            let axes: Vec<String> = pattern
                .iter()
                .map(|a| a.map_or("N".to_owned(), |n| n.to_string()))
                .collect();
            format!("({})", axes.join(", "))
        };
        if !patterns.iter().any(fits) {
            let wanted: Vec<String> = patterns.iter().map(|p| describe(p)).collect();
            return Err(ReadError::field(
                path,
                key,
                format!(
                    "expected shape {}, found {:?}",
                    wanted.join(" or "),
                    self.shape
                ),
            ));
        }
        let first = self.shape.first().copied().unwrap_or(0);
        match rows {
            Some(n) if n != first => Err(ReadError::field(
                path,
                key,
                format!("has {first} detections but {KEY_IS_RIGHT} has {n}"),
            )),
            _ => Ok(first),
        }
    }
}

fn read_member(
    path: &Path,
    archive: &mut NpzArchive<Cursor<Vec<u8>>>,
    name: &str,
) -> Result<Option<Array>, ReadError> {
    let error = |message: String| ReadError::field(path, name, message);
    let file_name = npyz::npz::file_name_from_array_name(name);
    // Read the member whole first: the zip reader checks its CRC at the end, so a garbled member
    // is refused before its NPY header is interpreted.
    let bytes = {
        let zip = archive.zip_archive();
        if !zip.file_names().any(|n| n == file_name) {
            return Ok(None);
        }
        let mut entry = zip
            .by_name(&file_name)
            .map_err(|e| error(format!("cannot open the member: {e}")))?;
        let mut bytes = Vec::new();
        (&mut entry)
            .take(MAX_ARRAY_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| error(format!("cannot read the member: {e}")))?;
        if bytes.len() as u64 > MAX_ARRAY_BYTES {
            return Err(error(format!("larger than {MAX_ARRAY_BYTES} bytes")));
        }
        bytes
    };
    check_npy_header(&bytes).map_err(&error)?;
    let npy = NpyFile::new(&bytes[..]).map_err(|e| error(format!("bad NPY header: {e}")))?;
    let shape = npy.shape().to_vec();
    let order = npy.order();
    let data = values_as_f64(npy).map_err(&error)?;
    let data = match order {
        Order::C => data,
        Order::Fortran => fortran_to_c_order(&shape, &data),
    };
    Ok(Some(Array {
        name: name.to_owned(),
        shape,
        data,
    }))
}

/// npyz multiplies the shape's axes and allocates the header's stated length without checks,
/// so a corrupt header could overflow (a panic) or allocate gigabytes. This checks both first:
/// the header fits in the member, every integer tuple in it (the shape is the only one) has a
/// product that cannot overflow, and its element count fits in the data that follows.
fn check_npy_header(bytes: &[u8]) -> Result<(), String> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if bytes.len() < 10 || !bytes.starts_with(MAGIC) {
        return Err("not an NPY array (no magic)".to_owned());
    }
    let (length, start): (usize, usize) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => {
            let field = bytes.get(8..12).ok_or("the NPY header is cut off")?;
            let length = u32::from_le_bytes([field[0], field[1], field[2], field[3]]);
            (
                usize::try_from(length).map_err(|_| "the NPY header is too long")?,
                12,
            )
        }
        major => return Err(format!("unsupported NPY version {major}")),
    };
    let header = bytes
        .get(start..start.saturating_add(length))
        .ok_or("the NPY header is cut off")?;
    let data_len = (bytes.len() - start - length) as u64;
    let header = std::str::from_utf8(header).map_err(|_| "the NPY header is not text")?;
    for tuple in header.split('(').skip(1) {
        let inside = tuple.split(')').next().unwrap_or_default();
        check_shape_tuple(inside, data_len)?;
    }
    Ok(())
}

fn check_shape_tuple(inside: &str, data_len: u64) -> Result<(), String> {
    const MAX_ELEMENTS: u64 = 1 << 40;
    let axes: Vec<&str> = inside
        .split(',')
        .map(str::trim)
        .filter(|a| !a.is_empty())
        .collect();
    if !axes.iter().all(|a| a.bytes().all(|b| b.is_ascii_digit())) {
        return Ok(()); // not an integer tuple, so not a shape; npyz judges it
    }
    let (mut bounded, mut elements) = (1u64, 1u64);
    for axis in axes {
        let n: u64 = axis
            .parse()
            .map_err(|_| format!("shape axis {axis} is too large"))?;
        // The product of the non-zero axes bounds every stride npyz computes.
        bounded = bounded
            .checked_mul(n.max(1))
            .filter(|&b| b <= MAX_ELEMENTS)
            .ok_or_else(|| format!("shape ({inside}) is too large"))?;
        elements = elements.saturating_mul(n);
    }
    if elements > data_len {
        return Err(format!(
            "shape ({inside}) needs more data than the member holds"
        ));
    }
    Ok(())
}

fn values_as_f64(npy: NpyFile<&[u8]>) -> Result<Vec<f64>, String> {
    let DType::Plain(type_str) = npy.dtype() else {
        return Err("expected a plain numeric dtype, found a structured one".to_owned());
    };
    fn widen<T: npyz::Deserialize + Into<f64>>(npy: NpyFile<&[u8]>) -> Result<Vec<f64>, String> {
        let values: Vec<T> = npy
            .into_vec()
            .map_err(|e| format!("cannot read the data: {e}"))?;
        Ok(values.into_iter().map(Into::into).collect())
    }
    fn lossy<T: npyz::Deserialize>(
        npy: NpyFile<&[u8]>,
        to_f64: fn(T) -> f64,
    ) -> Result<Vec<f64>, String> {
        let values: Vec<T> = npy
            .into_vec()
            .map_err(|e| format!("cannot read the data: {e}"))?;
        Ok(values.into_iter().map(to_f64).collect())
    }
    match (type_str.type_char(), type_str.size_field()) {
        (TypeChar::Float, 4) => widen::<f32>(npy),
        (TypeChar::Float, 8) => widen::<f64>(npy),
        (TypeChar::Int, 1) => widen::<i8>(npy),
        (TypeChar::Int, 2) => widen::<i16>(npy),
        (TypeChar::Int, 4) => widen::<i32>(npy),
        (TypeChar::Int, 8) => lossy::<i64>(npy, |v| v as f64),
        (TypeChar::Uint, 1) => widen::<u8>(npy),
        (TypeChar::Uint, 2) => widen::<u16>(npy),
        (TypeChar::Uint, 4) => widen::<u32>(npy),
        (TypeChar::Uint, 8) => lossy::<u64>(npy, |v| v as f64),
        (TypeChar::Bool, 1) => lossy::<bool>(npy, |v| if v { 1.0 } else { 0.0 }),
        _ => Err(format!("unsupported dtype {type_str}")),
    }
}

/// Reorders a Fortran-order (first axis fastest) buffer into C order (last axis fastest).
fn fortran_to_c_order(shape: &[u64], data: &[f64]) -> Vec<f64> {
    let dims: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
    let mut fortran_strides = Vec::with_capacity(dims.len());
    let mut stride = 1usize;
    for &d in &dims {
        fortran_strides.push(stride);
        stride = stride.saturating_mul(d);
    }
    let mut index = vec![0usize; dims.len()];
    let mut out = Vec::with_capacity(data.len());
    for _ in 0..data.len() {
        let offset: usize = index.iter().zip(&fortran_strides).map(|(i, s)| i * s).sum();
        out.push(data.get(offset).copied().unwrap_or(f64::NAN));
        // Advance the C-order multi-index: the last axis fastest.
        for axis in (0..dims.len()).rev() {
            index[axis] += 1;
            if index[axis] < dims[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

/// The float width [`write_hamer_npz`] stores (HaMeR itself saves f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NpzFloat {
    F32,
    F64,
}

/// Writes detections with HaMeR's key names (`global_orient` as (N, 1, 3, 3), `is_right` as a
/// float, `contact` as i64), atomically via a temporary file renamed over `path`.
/// [`read_hamer_npz`] reads it back exactly with [`NpzFloat::F64`].
pub fn write_hamer_npz(
    path: &Path,
    detections: &HamerDetections,
    float: NpzFloat,
) -> std::io::Result<()> {
    let n = detections.len();
    let lengths_agree = detections.keypoints_3d.len() == n
        && detections.cam_t_full.len() == n
        && detections.global_orient.len() == n
        && detections.confidence.as_ref().is_none_or(|c| c.len() == n)
        && detections.contact.as_ref().is_none_or(|c| c.len() == n);
    if !lengths_agree {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "HamerDetections fields have different numbers of detections",
        ));
    }
    let rows = n as u64;
    let keypoints: Vec<f64> = detections
        .keypoints_3d
        .iter()
        .flatten()
        .flatten()
        .copied()
        .collect();
    let cam_t: Vec<f64> = detections.cam_t_full.iter().flatten().copied().collect();
    // nalgebra stores column-major; NPY in C order wants rows.
    let orient: Vec<f64> = detections
        .global_orient
        .iter()
        .flat_map(|m| m.transpose().as_slice().to_vec())
        .collect();
    let is_right: Vec<f64> = detections
        .is_right
        .iter()
        .map(|&r| if r { 1.0 } else { 0.0 })
        .collect();

    let directory = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let mut npz = NpzWriter::new(tempfile::NamedTempFile::new_in(directory)?);
    write_floats(&mut npz, KEY_KEYPOINTS, &[rows, 21, 3], &keypoints, float)?;
    write_floats(&mut npz, KEY_CAM_T_FULL, &[rows, 3], &cam_t, float)?;
    write_floats(
        &mut npz,
        KEY_GLOBAL_ORIENT,
        &[rows, 1, 3, 3],
        &orient,
        float,
    )?;
    write_floats(&mut npz, KEY_IS_RIGHT, &[rows], &is_right, float)?;
    if let Some(confidence) = &detections.confidence {
        write_floats(&mut npz, KEY_CONFIDENCE, &[rows], confidence, float)?;
    }
    if let Some(contact) = &detections.contact {
        let contact: Vec<i64> = contact.iter().map(|&c| i64::from(c)).collect();
        let mut writer = npz
            .array::<i64>(KEY_CONTACT, Default::default())?
            .default_dtype()
            .shape(&[rows])
            .begin_nd()?;
        writer.extend(contact)?;
        writer.finish()?;
    }
    let mut file = npz.zip_writer().finish()?;
    file.flush()?;
    file.persist(path).map_err(|e| e.error)?;
    Ok(())
}

fn write_floats<W: Write + std::io::Seek>(
    npz: &mut NpzWriter<W>,
    name: &str,
    shape: &[u64],
    values: &[f64],
    float: NpzFloat,
) -> std::io::Result<()> {
    match float {
        NpzFloat::F64 => {
            let mut writer = npz
                .array::<f64>(name, Default::default())?
                .default_dtype()
                .shape(shape)
                .begin_nd()?;
            writer.extend(values.iter().copied())?;
            writer.finish()
        }
        NpzFloat::F32 => {
            let mut writer = npz
                .array::<f32>(name, Default::default())?
                .default_dtype()
                .shape(shape)
                .begin_nd()?;
            writer.extend(values.iter().map(|&v| v as f32))?;
            writer.finish()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detection_keypoints(offset: f64) -> [[f64; 3]; JOINT_COUNT] {
        let mut keypoints = [[0.0; 3]; JOINT_COUNT];
        for (i, k) in keypoints.iter_mut().enumerate() {
            let t = offset + i as f64;
            *k = [0.01 * t + 0.003, -0.02 * t.sin(), 0.005 * t.cos()];
        }
        keypoints
    }

    fn sample() -> HamerDetections {
        HamerDetections {
            keypoints_3d: vec![
                detection_keypoints(0.0),
                detection_keypoints(1.0),
                detection_keypoints(2.0),
            ],
            cam_t_full: vec![[0.1, 0.2, 0.6], [-0.15, 0.1, 0.5], [-0.2, 0.05, 0.7]],
            global_orient: vec![
                *nalgebra::Rotation3::from_euler_angles(0.1, 0.2, 0.3).matrix(),
                *nalgebra::Rotation3::from_euler_angles(-1.0, 0.5, 2.0).matrix(),
                *nalgebra::Rotation3::from_euler_angles(0.7, -0.4, -2.5).matrix(),
            ],
            is_right: vec![true, false, false],
            confidence: Some(vec![0.9, 0.4, 0.8]),
            contact: Some(vec![3, -1, 4]),
        }
    }

    #[test]
    fn f64_write_read_round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.npz");
        write_hamer_npz(&path, &sample(), NpzFloat::F64).unwrap();
        assert_eq!(read_hamer_npz(&path).unwrap(), sample());
    }

    #[test]
    fn f32_files_read_to_the_f32_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.npz");
        write_hamer_npz(&path, &sample(), NpzFloat::F32).unwrap();
        let back = read_hamer_npz(&path).unwrap();
        let expected = sample();
        for (a, b) in back.keypoints_3d.iter().zip(&expected.keypoints_3d) {
            for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
                assert_eq!(*x, *y as f32 as f64);
            }
        }
        assert_eq!(back.is_right, expected.is_right);
        assert_eq!(back.contact, expected.contact);
    }

    #[test]
    fn joints_are_keypoints_plus_cam_t_with_left_x_mirrored() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.npz");
        let detections = sample();
        write_hamer_npz(&path, &detections, NpzFloat::F64).unwrap();
        let frame = read_hands_npz(&path).unwrap();

        let right = frame.right.as_ref().unwrap();
        let (k, t) = (detections.keypoints_3d[0][5], detections.cam_t_full[0]);
        assert_eq!(right.joints[5], [k[0] + t[0], k[1] + t[1], k[2] + t[2]]);
        assert_eq!(frame.contact_right, Some(3));

        // Detection 2 beats detection 1 on confidence; its keypoint x is mirrored.
        let left = frame.left.as_ref().unwrap();
        let (k, t) = (detections.keypoints_3d[2][7], detections.cam_t_full[2]);
        assert_eq!(left.joints[7], [-k[0] + t[0], k[1] + t[1], k[2] + t[2]]);
        assert_eq!(left.global_orient, detections.global_orient[2]);
        assert_eq!(left.confidence, 0.8);
        assert_eq!(frame.contact_left, Some(4));
    }

    #[test]
    fn without_confidence_the_first_detection_per_side_wins() {
        let mut detections = sample();
        detections.confidence = None;
        detections.contact = None;
        let frame = detections.to_frame_hands();
        let left = frame.left.unwrap();
        assert_eq!(Some(left.joints), detections.camera_joints(1));
        assert_eq!(left.confidence, DEFAULT_CONFIDENCE);
        assert_eq!(frame.contact_left, None);
    }

    #[test]
    fn missing_keys_and_wrong_shapes_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.npz");
        let mut npz = NpzWriter::create(&path).unwrap();
        write_floats(&mut npz, KEY_IS_RIGHT, &[2], &[1.0, 0.0], NpzFloat::F32).unwrap();
        write_floats(
            &mut npz,
            KEY_KEYPOINTS,
            &[2, 20, 3],
            &[0.0; 120],
            NpzFloat::F32,
        )
        .unwrap();
        npz.zip_writer().finish().unwrap();
        drop(npz);
        let message = read_hamer_npz(&path).unwrap_err().to_string();
        assert!(
            message.contains("f.npz") && message.contains(KEY_KEYPOINTS),
            "{message}"
        );
        assert!(message.contains("(N, 21, 3)"), "{message}");

        let mut npz = NpzWriter::create(&path).unwrap();
        write_floats(&mut npz, KEY_IS_RIGHT, &[1], &[1.0], NpzFloat::F32).unwrap();
        npz.zip_writer().finish().unwrap();
        drop(npz);
        let message = read_hamer_npz(&path).unwrap_err().to_string();
        assert!(
            message.contains(KEY_KEYPOINTS) && message.contains("missing"),
            "{message}"
        );
    }

    #[test]
    fn fortran_order_is_reordered() {
        // A 2×3 matrix [[1,2,3],[4,5,6]] stored column by column.
        let fortran = [1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        assert_eq!(
            fortran_to_c_order(&[2, 3], &fortran),
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
    }

    #[test]
    fn overflowing_shapes_are_refused_before_npyz_sees_them() {
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (0, 18446744073709551615, 4294967296), }";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((header.len() as u16).to_le_bytes());
        bytes.extend(header.as_bytes());
        assert!(check_npy_header(&bytes).is_err());
        let ok = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((ok.len() as u16).to_le_bytes());
        bytes.extend(ok.as_bytes());
        bytes.extend([0u8; 8]);
        assert!(check_npy_header(&bytes).is_ok());
    }
}
