//! The metric scale of an SfM reconstruction.
//!
//! COLMAP units are arbitrary per video, but HaMeR's hand depth is metric when it is given the
//! true focal length. When the hand first grips furniture or an object (contact state 3 or 4),
//! the touched surface has not moved yet, so SfM triangulated it from the many frames in which it
//! stood still; the sparse points that project near the gripping fingers lie on it. Their median
//! camera depth (SfM units) over the metric depth of the hand's deepest joint (the fingertips
//! wrap behind a handle, so that joint is the one nearest the surface) is one sample of "SfM
//! units per metre". Only the first moments of each contact are used: once the part moves, the
//! hand leaves the triangulated surface behind. A video's scale is the median of its samples,
//! which shrugs off frames where the window caught background points or the detector misjudged
//! depth; the median absolute deviation says how much to trust it.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::epic::EpicFields;

/// Fewer window points than this make a frame's depth too noisy to use.
const MIN_POINTS_IN_WINDOW: usize = 3;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaleEstimate {
    /// SfM units per metre.
    pub scale: f64,
    /// Frames that gave a sample.
    pub support: usize,
    /// Median absolute deviation of the samples, relative to the scale.
    pub relative_mad: f64,
}

/// One frame's sample: SfM depth of the scene around the camera-frame point `p` (metres) over
/// its metric depth.
pub fn frame_ratio(fields: &EpicFields, frame: u64, p: &Point3<f64>, window_px: f64) -> Option<f64> {
    let pixel = fields.camera.project(&p)?;
    let seen = fields.points_seen_from(frame)?;
    let mut depths: Vec<f64> = seen
        .iter()
        .filter(|s| (s.pixel.x - pixel.x).abs() <= window_px && (s.pixel.y - pixel.y).abs() <= window_px)
        .map(|s| s.depth)
        .collect();
    if depths.len() < MIN_POINTS_IN_WINDOW {
        return None;
    }
    let ratio = median(&mut depths)? / p.z;
    (ratio.is_finite() && ratio > 0.0).then_some(ratio)
}

/// Combines frame samples into a video's estimate.
pub fn combine(mut ratios: Vec<f64>) -> Option<ScaleEstimate> {
    let support = ratios.len();
    let scale = median(&mut ratios)?;
    let mut deviations: Vec<f64> = ratios.iter().map(|r| (r - scale).abs()).collect();
    let mad = median(&mut deviations).unwrap_or(0.0);
    Some(ScaleEstimate { scale, support, relative_mad: mad / scale })
}

pub(crate) fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_ignores_outliers() {
        let est = combine(vec![2.0, 2.1, 1.9, 2.0, 50.0, 0.01, 2.05]).unwrap();
        assert!((est.scale - 2.0).abs() < 1e-12);
        assert_eq!(est.support, 7);
        assert!(est.relative_mad < 0.05);
        assert!(combine(vec![]).is_none());
    }
}
