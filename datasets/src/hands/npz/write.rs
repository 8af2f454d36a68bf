//! Writing detections as a HaMeR `.npz` (f32 or f64), atomically.

use std::io::Write;
use std::path::Path;

use npyz::WriterBuilder;
use npyz::npz::NpzWriter;

use super::{
    HamerDetections, KEY_CAM_T_FULL, KEY_CONFIDENCE, KEY_CONTACT, KEY_GLOBAL_ORIENT, KEY_IS_RIGHT,
    KEY_KEYPOINTS,
};

/// The float width [`write_hamer_npz`] stores (HaMeR itself saves f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NpzFloat {
    F32,
    F64,
}

/// Writes detections with HaMeR's key names (`global_orient` as (N, 1, 3, 3), `is_right` as a
/// float, `contact` as i64), atomically via a temporary file renamed over `path`.
/// [`read_hamer_npz`](super::read_hamer_npz) reads it back exactly with [`NpzFloat::F64`].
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

    // A reader never sees half a file (zm_core::atomic).
    zm_core::atomic::write_atomically(path, |file| {
        let mut npz = NpzWriter::new(file);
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
        npz.zip_writer().finish()?;
        Ok(())
    })
}

pub(super) fn write_floats<W: Write + std::io::Seek>(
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
