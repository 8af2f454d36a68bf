//! [`FieldsSummary`]: registration coverage, scale figures (camera path length, median
//! depth) and the extent of one reconstruction.

use nalgebra::Point3;
use serde::Serialize;

use super::EpicFields;
use zm_core::camera::Intrinsics;

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoundingBox {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// What `zm-data cameras FILE` prints about one EPIC-Fields file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldsSummary {
    pub camera_id: i64,
    pub intrinsics: Intrinsics,
    pub frames_registered: usize,
    pub first_frame: Option<u64>,
    pub last_frame: Option<u64>,
    /// Frames between the first and last registered ones that are not registered.
    pub frames_missing: u64,
    /// The longest run of consecutive unregistered frames inside that range.
    pub longest_gap: u64,
    pub points: usize,
    /// The distance travelled by the camera centre through the registered frames, in frame
    /// order, in SfM units.
    pub camera_path_length: f64,
    /// The median camera-frame depth of the sparse points seen from the sampled frames, in SfM
    /// units; `None` when no frame sees any point.
    pub median_depth: Option<f64>,
    /// How many registered frames (evenly spaced) the median depth was taken over.
    pub depth_frames_sampled: usize,
    pub points_bbox: Option<BoundingBox>,
}

/// The median depth looks at this many registered frames at most, which bounds the work on
/// large reconstructions and is plenty for a typical-scale figure.
const DEPTH_SAMPLE_FRAMES: usize = 64;

impl EpicFields {
    /// Registration coverage, scale figures and extent of the reconstruction.
    pub fn summary(&self) -> FieldsSummary {
        let first_frame = self.images.keys().next().copied();
        let last_frame = self.images.keys().next_back().copied();
        let span = match (first_frame, last_frame) {
            (Some(first), Some(last)) => last - first + 1,
            _ => 0,
        };
        let sampled = self.depth_sample_frames();
        let mut depths: Vec<f64> = sampled
            .iter()
            .filter_map(|&frame| self.depths_seen_from(frame))
            .flatten()
            .collect();
        FieldsSummary {
            camera_id: self.camera_id,
            intrinsics: self.camera,
            frames_registered: self.images.len(),
            first_frame,
            last_frame,
            frames_missing: span - self.images.len() as u64,
            longest_gap: self.longest_gap(),
            points: self.points.len(),
            camera_path_length: self.camera_path_length(),
            median_depth: median(&mut depths),
            depth_frames_sampled: sampled.len(),
            points_bbox: self.points_bbox(),
        }
    }

    fn longest_gap(&self) -> u64 {
        let frames: Vec<u64> = self.images.keys().copied().collect();
        frames
            .windows(2)
            .map(|w| w[1] - w[0] - 1)
            .max()
            .unwrap_or(0)
    }

    fn camera_path_length(&self) -> f64 {
        let centers: Vec<Point3<f64>> = self
            .images
            .values()
            .map(|t_cw| t_cw.inverse() * Point3::origin())
            .collect();
        centers.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    /// Up to [`DEPTH_SAMPLE_FRAMES`] registered frames, evenly spaced, first and last included.
    fn depth_sample_frames(&self) -> Vec<u64> {
        let frames: Vec<u64> = self.images.keys().copied().collect();
        if frames.len() <= DEPTH_SAMPLE_FRAMES {
            return frames;
        }
        let last = frames.len() - 1;
        (0..DEPTH_SAMPLE_FRAMES)
            .map(|i| frames[i * last / (DEPTH_SAMPLE_FRAMES - 1)])
            .collect()
    }

    fn points_bbox(&self) -> Option<BoundingBox> {
        let first = self.points.first()?.xyz;
        let mut bbox = BoundingBox {
            min: first,
            max: first,
        };
        for point in &self.points {
            for axis in 0..3 {
                bbox.min[axis] = bbox.min[axis].min(point.xyz[axis]);
                bbox.max[axis] = bbox.max[axis].max(point.xyz[axis]);
            }
        }
        Some(bbox)
    }
}

/// The median (mean of the two middle values for an even count); reorders `values`.
fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let count = values.len();
    let (lower, &mut upper, _) = values.select_nth_unstable_by(count / 2, f64::total_cmp);
    if !count.is_multiple_of(2) {
        return Some(upper);
    }
    let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((below + upper) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
    }
}
