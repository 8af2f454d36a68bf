//! AnyGrasp / graspnetAPI `GraspGroup` import: an N×17 `.npy` array (float32 or float64) of rows
//! `[score, width, height, depth, R (9, row-major), t (3), object_id]`, in the camera frame of
//! the cloud it was computed on.
//!
//! graspnet's grasp frame has x = approach, y = jaw-closing axis, z = finger height, and `t` the
//! point between the fingers; the import turns it into the crate's TCP convention (z = approach,
//! y = closing) and keeps `t` as the TCP.

use std::io::Read;
use std::path::Path;

use nalgebra::{Matrix3, Point3, Vector3};
use npyz::{DType, NpyFile, Order, TypeChar};
use zm_core::pose::{Pose, pose_from_matrix};

use super::cloud::SceneCloud;
use super::{GraspCandidate, GraspOrigin, GraspSource, GraspSourceError};

/// Columns per grasp.
pub const GRASP_GROUP_COLUMNS: usize = 17;
/// Refuse files claiming more grasps than this (AnyGrasp returns at most a few thousand).
const MAX_GRASPS: u64 = 1_000_000;

#[derive(Debug, thiserror::Error)]
pub enum GraspGroupError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Format { file: String, message: String },
    #[error("{file}: grasp {row}, field '{field}': {message}")]
    Row {
        file: String,
        row: usize,
        field: &'static str,
        message: String,
    },
}

/// graspnet's grasp axes → TCP axes: columns are the TCP x, y, z axes in grasp coordinates.
fn grasp_to_tcp_axes() -> Matrix3<f64> {
    Matrix3::from_columns(&[-Vector3::z(), Vector3::y(), Vector3::x()])
}

/// Grasps imported from a GraspGroup array.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspGroupSource {
    pub candidates: Vec<GraspCandidate>,
}

impl GraspGroupSource {
    pub fn from_file(path: &Path) -> Result<Self, GraspGroupError> {
        let file = path.display().to_string();
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|source| GraspGroupError::Io {
                file: file.clone(),
                source,
            })?;
        Self::from_npy_bytes(&bytes, &file)
    }

    /// Parses `.npy` bytes; `file` names the source in errors.
    pub fn from_npy_bytes(bytes: &[u8], file: &str) -> Result<Self, GraspGroupError> {
        let format = |message: String| GraspGroupError::Format {
            file: file.to_string(),
            message,
        };
        // npyz allocates the header's declared length before reading it: check it fits first.
        if let Some(declared) = npy_header_len(bytes).filter(|&n| n > bytes.len()) {
            return Err(format(format!(
                "the NPY header declares {declared} bytes, the file holds {}",
                bytes.len()
            )));
        }
        // npyz multiplies the declared shape out unchecked (an overflow panics in debug builds):
        // its panic is this file's error.
        let npy = std::panic::catch_unwind(|| NpyFile::new(bytes))
            .map_err(|_| format("bad NPY header: its shape overflows".into()))?
            .map_err(|e| format(format!("bad NPY header: {e}")))?;
        let shape = npy.shape().to_vec();
        let rows = match shape.as_slice() {
            [n, 17] => *n,
            [0] => 0,
            other => {
                return Err(format(format!(
                    "expected an N×{GRASP_GROUP_COLUMNS} array, found shape {other:?}"
                )));
            }
        };
        if rows > MAX_GRASPS {
            return Err(format(format!("{rows} grasps is more than {MAX_GRASPS}")));
        }
        if npy.order() != Order::C {
            return Err(format("Fortran-order arrays are not supported".into()));
        }
        let DType::Plain(type_str) = npy.dtype() else {
            return Err(format("expected a plain float dtype".into()));
        };
        let size = type_str.size_field() as usize;
        // The dtype's size is the file's word: a huge one must not overflow the product.
        let expected = (rows as usize)
            .checked_mul(GRASP_GROUP_COLUMNS)
            .and_then(|n| n.checked_mul(size))
            .ok_or_else(|| format(format!("dtype {type_str} is too wide")))?;
        // The header is followed by the data; a short file is refused before reading it.
        if bytes.len() < expected {
            return Err(format(format!(
                "shape {shape:?} needs {expected} data bytes, the file holds fewer"
            )));
        }
        let values: Vec<f64> = match (type_str.type_char(), type_str.size_field()) {
            (TypeChar::Float, 4) => npy
                .into_vec::<f32>()
                .map(|v| v.into_iter().map(f64::from).collect()),
            (TypeChar::Float, 8) => npy.into_vec::<f64>(),
            _ => {
                return Err(format(format!(
                    "unsupported dtype {type_str} (want f4 or f8)"
                )));
            }
        }
        .map_err(|e| format(format!("cannot read the data: {e}")))?;
        let candidates = values
            .chunks_exact(GRASP_GROUP_COLUMNS)
            .enumerate()
            .map(|(row, v)| parse_row(file, row, v))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { candidates })
    }
}

/// The NPY header's declared end (magic, version, length field and header), when the file
/// starts like an NPY file: version 1 has a 2-byte length, versions 2 and 3 a 4-byte one.
fn npy_header_len(bytes: &[u8]) -> Option<usize> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return None;
    }
    match bytes[6] {
        1 => Some(10 + usize::from(u16::from_le_bytes([bytes[8], bytes[9]]))),
        _ if bytes.len() >= 12 => {
            let n = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
            Some(12usize.saturating_add(n as usize))
        }
        _ => None,
    }
}

fn parse_row(file: &str, row: usize, v: &[f64]) -> Result<GraspCandidate, GraspGroupError> {
    let err = |field: &'static str, message: String| GraspGroupError::Row {
        file: file.to_string(),
        row,
        field,
        message,
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(err("values", format!("column {i} is not finite")));
    }
    let (score, width) = (v[0], v[1]);
    if width < 0.0 {
        return Err(err("width", format!("negative width {width}")));
    }
    let r = Matrix3::from_row_slice(&v[4..13]);
    let orthonormality = (r.transpose() * r - Matrix3::identity()).norm();
    if orthonormality > 1e-3 || r.determinant() < 0.0 {
        return Err(err(
            "rotation",
            format!("not a rotation (‖RᵀR − I‖ = {orthonormality:.2e})"),
        ));
    }
    let t = Vector3::new(v[13], v[14], v[15]);
    let t_c_tcp: Pose = pose_from_matrix(t, &(r * grasp_to_tcp_axes()));
    if !t_c_tcp.rotation.coords.iter().all(|c| c.is_finite()) {
        return Err(err("rotation", "has no nearest rotation".into()));
    }
    Ok(GraspCandidate {
        t_c_tcp,
        width,
        score,
        origin: GraspOrigin::Imported,
    })
}

impl GraspSource for GraspGroupSource {
    fn name(&self) -> &str {
        "graspgroup"
    }

    fn propose(
        &self,
        _cloud: &SceneCloud,
        _focus: Option<&Point3<f64>>,
    ) -> Result<Vec<GraspCandidate>, GraspSourceError> {
        Ok(self.candidates.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy_f32(rows: &[[f32; 17]]) -> Vec<u8> {
        use npyz::WriterBuilder;
        let mut bytes = Vec::new();
        let mut writer = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[rows.len() as u64, 17])
            .writer(&mut bytes)
            .begin_nd()
            .unwrap();
        for row in rows {
            writer.extend(row.iter().copied()).unwrap();
        }
        writer.finish().unwrap();
        bytes
    }

    fn row(score: f32, t: [f32; 3]) -> [f32; 17] {
        // R = identity: grasp x (approach) along camera x.
        let mut r = [0.0f32; 17];
        r[0] = score;
        r[1] = 0.04;
        r[2] = 0.02;
        r[3] = 0.02;
        for (k, v) in [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
            .iter()
            .enumerate()
        {
            r[4 + k] = *v;
        }
        r[13..16].copy_from_slice(&t);
        r
    }

    #[test]
    fn rows_import_with_the_approach_on_tcp_z() {
        let bytes = npy_f32(&[row(0.9, [0.1, 0.0, 0.5]), row(0.4, [0.0, 0.1, 0.6])]);
        let g = GraspGroupSource::from_npy_bytes(&bytes, "g.npy").unwrap();
        assert_eq!(g.candidates.len(), 2);
        let c = g.candidates[0];
        assert!((c.score - 0.9).abs() < 1e-6 && (c.width - 0.04).abs() < 1e-6);
        assert!((c.t_c_tcp.rotation * Vector3::z() - Vector3::x()).norm() < 1e-6);
        assert!((c.t_c_tcp.rotation * Vector3::y() - Vector3::y()).norm() < 1e-6);
        assert!((c.t_c_tcp.translation.vector - Vector3::new(0.1, 0.0, 0.5)).norm() < 1e-6);
    }

    #[test]
    fn wrong_shapes_truncation_and_bad_rows_are_refused() {
        let mut bad = row(0.5, [0.0; 3]);
        bad[4] = 2.0;
        let err = GraspGroupSource::from_npy_bytes(&npy_f32(&[bad]), "g.npy").unwrap_err();
        assert!(err.to_string().contains("rotation"), "{err}");
        let full = npy_f32(&[row(0.5, [0.0; 3])]);
        assert!(GraspGroupSource::from_npy_bytes(&full[..full.len() - 8], "g.npy").is_err());
        assert!(GraspGroupSource::from_npy_bytes(b"not npy", "g.npy").is_err());
    }
}
