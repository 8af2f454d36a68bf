//! The metric scale of an SfM reconstruction.
//!
//! COLMAP units are arbitrary per video, but HaMeR's hand depth is metric when it is given the
//! true focal length. When the hand first grips furniture or an object (contact state 3 or 4),
//! the touched surface has not moved yet, so SfM triangulated it from the many frames in which it
//! stood still; the sparse points that project near the gripping fingers lie on it. Their median
//! camera depth (SfM units) over the metric depth of the hand's deepest joint (the fingertips
//! wrap behind a handle, so that joint is the one nearest the surface) is one sample of "SfM
//! units per metre". Only the first moments of each contact are used: once the part moves, the
//! hand leaves the triangulated surface behind. The samples of all such frames of a video are
//! pooled and the video's scale is their nearest dense cluster ([`nearest_cluster_ratio`]), which shrugs off
//! the background seen past an edge and frames where the detector misjudged depth; the spread of
//! the cluster says how much to trust it.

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

/// The scene depths (SfM units) around the camera-frame point `p` (metres) in one frame, each
/// divided by `p`'s metric depth: candidate "SfM units per metre" values.
pub fn window_ratios(fields: &EpicFields, frame: u64, p: &Point3<f64>, window_px: f64) -> Vec<f64> {
    let Some(pixel) = fields.camera.project(p) else {
        return Vec::new();
    };
    let Some(seen) = fields.points_seen_from(frame) else {
        return Vec::new();
    };
    seen.iter()
        .filter(|s| {
            (s.pixel.x - pixel.x).abs() <= window_px && (s.pixel.y - pixel.y).abs() <= window_px
        })
        .map(|s| s.depth / p.z)
        .filter(|r| r.is_finite() && *r > 0.0)
        .collect()
}

/// The scale from the pooled window ratios of many frames: the nearest dense cluster.
///
/// The touched surface is the nearest static surface around the gripping fingers, and it gives
/// the same ratio in every frame, so its points pile up in one narrow cluster; points of the
/// background seen past an edge lie behind it and spread over larger ratios. A median would be
/// pulled toward the background. So the estimate is the smallest ratio at which a cluster of
/// `bandwidth` half-width (in log space, 0.03 ≈ ±3 %) holds a tenth of all the points, which
/// also steps over a few stray points in front.
pub fn nearest_cluster_ratio(ratios: &[f64], bandwidth: f64) -> Option<ScaleEstimate> {
    if ratios.len() < MIN_POINTS_IN_WINDOW {
        return None;
    }
    let mut logs: Vec<f64> = ratios.iter().map(|r| r.ln()).collect();
    logs.sort_by(f64::total_cmp);
    let needed = (logs.len() / 10).max(MIN_POINTS_IN_WINDOW);
    let mut hi = 0;
    for lo in 0..logs.len() {
        while hi < logs.len() && logs[hi] - logs[lo] <= 2.0 * bandwidth {
            hi += 1;
        }
        if hi - lo >= needed {
            let mut cluster: Vec<f64> = logs[lo..hi].to_vec();
            let centre = median(&mut cluster)?;
            let mut deviations: Vec<f64> = cluster.iter().map(|l| (l - centre).abs()).collect();
            return Some(ScaleEstimate {
                scale: centre.exp(),
                support: hi - lo,
                relative_mad: median(&mut deviations).unwrap_or(0.0),
            });
        }
    }
    None
}

pub(crate) fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_cluster_wins_over_background_behind() {
        // A surface at ratio 2.0 (with 1 % noise) and a background spread from 2.3 to 4.
        let mut ratios: Vec<f64> = (0..30)
            .map(|i| 2.0 * (1.0 + 0.01 * ((i % 7) as f64 - 3.0) / 3.0))
            .collect();
        ratios.extend((0..40).map(|i| 2.3 + 1.7 * i as f64 / 40.0));
        let est = nearest_cluster_ratio(&ratios, 0.03).unwrap();
        assert!((est.scale / 2.0 - 1.0).abs() < 0.01, "{est:?}");
        assert!(est.support >= 30);
        assert!(nearest_cluster_ratio(&[1.0], 0.03).is_none());
    }
}
