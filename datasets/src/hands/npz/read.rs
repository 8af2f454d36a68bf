//! Reading a HaMeR `.npz`: every key found, its shape checked against the others, and the
//! values gathered into [`HamerDetections`].

use std::io::Cursor;
use std::path::Path;

use nalgebra::Matrix3;
use npyz::npz::NpzArchive;

use super::member::{Array, read_member};
use super::{
    HamerDetections, KEY_CAM_T_FULL, KEY_CONFIDENCE, KEY_CONTACT, KEY_GLOBAL_ORIENT, KEY_IS_RIGHT,
    KEY_KEYPOINTS, KEY_SCORES,
};
use crate::error::{ReadError, read_file};
use crate::hands::{FrameHands, JOINT_COUNT, is_contact_state};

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
