//! One `.npz` member read as an f64 array in C order, with its NPY header checked before npyz
//! sees it (size limits, overflowing shapes) and any numeric dtype widened.

use std::io::{Cursor, Read};
use std::path::Path;

use npyz::npz::NpzArchive;
use npyz::{DType, NpyFile, Order, TypeChar};

use super::KEY_IS_RIGHT;
use crate::error::ReadError;

/// One member array is never larger than this; HaMeR output for a frame is a few KiB, and the
/// limit keeps a corrupt size field from allocating the machine away.
const MAX_ARRAY_BYTES: u64 = 64 << 20;

/// One member array, in C order, as f64.
pub(super) struct Array {
    pub(super) name: String,
    pub(super) shape: Vec<u64>,
    pub(super) data: Vec<f64>,
}

impl Array {
    /// Checks the shape against the accepted patterns (`None` = any length) and that the first
    /// axis is `rows`; returns the first axis.
    pub(super) fn expect_shape(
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

pub(super) fn read_member(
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

#[cfg(test)]
mod tests {
    use super::*;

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
