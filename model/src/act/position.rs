//! The fixed sinusoidal position tables of ACT, built in f64 and rounded once to f32.
//!
//! LeRobot builds the 1-D table in f64 (numpy) and the 2-D one in f32 (torch); building both in
//! f64 keeps us within one f32 rounding of either.

use crate::math;
use alloc::vec::Vec;

use core::f64::consts::PI;

use burn::tensor::{Device, Tensor, TensorData};

/// `10000^(2·⌊j/2⌋/dim)`: the wavelength shared by the sine at even `j` and cosine at `j + 1`.
fn inverse_frequency(j: usize, dim: usize) -> f64 {
    math::pow(10000.0, (2 * (j / 2)) as f64 / dim as f64)
}

/// Interleaved `[sin(v/f0), cos(v/f0), sin(v/f2), cos(v/f2), ...]` of length `dim`.
fn interleaved(v: f64, dim: usize) -> impl Iterator<Item = f64> {
    (0..dim).map(move |j| {
        let angle = v / inverse_frequency(j, dim);
        if j % 2 == 0 {
            math::sin(angle)
        } else {
            math::cos(angle)
        }
    })
}

/// The CVAE encoder's table (`create_sinusoidal_pos_embedding`): positions `0..n`, row-major
/// `[n, dim]`.
pub fn sinusoid_1d(n_positions: usize, dim: usize) -> Vec<f32> {
    (0..n_positions)
        .flat_map(|p| interleaved(p as f64, dim))
        .map(|v| v as f32)
        .collect()
}

/// The pixel table (`ACTSinusoidalPositionEmbedding2d(d_model / 2)`) for an `h × w` feature
/// map, row-major `[h·w, d_model]` with pixels in (y, x) row-major order.
///
/// Positions run from 1 and are scaled by `2π / (last + 1e-6)`; each token is the y half
/// (`d_model/2` interleaved sin/cos) followed by the x half.
pub fn sinusoid_2d(h: usize, w: usize, d_model: usize) -> Vec<f32> {
    let half = d_model / 2;
    let scaled = |i: usize, n: usize| (i + 1) as f64 / (n as f64 + 1e-6) * (2.0 * PI);
    let mut out = Vec::with_capacity(h * w * d_model);
    for y in 0..h {
        for x in 0..w {
            out.extend(interleaved(scaled(y, h), half).map(|v| v as f32));
            out.extend(interleaved(scaled(x, w), half).map(|v| v as f32));
        }
    }
    out
}

/// [`sinusoid_1d`] as a `[1, n, dim]` tensor.
pub fn sinusoid_1d_tensor(n_positions: usize, dim: usize, device: &Device) -> Tensor<3> {
    let data = TensorData::new(sinusoid_1d(n_positions, dim), [1, n_positions, dim]);
    Tensor::from_data(data, device)
}

/// [`sinusoid_2d`] as a `[1, h·w, d_model]` tensor.
pub fn sinusoid_2d_tensor(h: usize, w: usize, d_model: usize, device: &Device) -> Tensor<3> {
    let data = TensorData::new(sinusoid_2d(h, w, d_model), [1, h * w, d_model]);
    Tensor::from_data(data, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_d_rows_start_with_sin_0_cos_0() {
        let t = sinusoid_1d(3, 8);
        assert_eq!(&t[..4], &[0.0, 1.0, 0.0, 1.0]);
        // Position 1, j = 0: sin(1); j = 3: cos(1 / 10000^(2/8)).
        assert!((t[8] - 1f64.sin() as f32).abs() < 1e-7);
        assert!((t[11] - (1.0 / 10f64).cos() as f32).abs() < 1e-7);
    }

    #[test]
    fn two_d_puts_y_before_x() {
        let (h, w, d) = (2, 3, 8);
        let t = sinusoid_2d(h, w, d);
        assert_eq!(t.len(), h * w * d);
        // Token (y=0, x=1): y half uses position 1/(2+1e-6)·2π, x half 2/(3+1e-6)·2π.
        let tok = &t[d..2 * d];
        let yv = 1.0 / (2.0 + 1e-6) * 2.0 * PI;
        let xv = 2.0 / (3.0 + 1e-6) * 2.0 * PI;
        assert!((tok[0] - yv.sin() as f32).abs() < 1e-7);
        assert!((tok[1] - yv.cos() as f32).abs() < 1e-7);
        assert!((tok[4] - xv.sin() as f32).abs() < 1e-7);
    }
}
