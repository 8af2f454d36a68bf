//! A clip's wrist trajectory: per-frame observations, filtered, in a common world frame, and
//! the future poses of each frame re-expressed in that frame's camera.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Translation3};

use super::scale::median;
use zm_core::pose::Pose;

/// One kept frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub frame: u64,
    /// `T_c,wrist` in the frame's own camera, metres.
    pub in_camera: Pose,
    /// `T_w,wrist` in the metric world frame (or, without SfM, the camera frame itself).
    pub in_world: Pose,
    /// `T_cw` metric (identity without SfM).
    pub t_cw: Pose,
}

/// Observations of one clip, by frame.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    pub observations: BTreeMap<u64, Observation>,
}

impl Trajectory {
    /// Removes frames whose wrist strays from the median of its `radius` neighbours on each
    /// side by more than the limits, and returns how many were removed. Detector outliers are
    /// isolated spikes, so a neighbourhood median is robust where a frame-to-frame speed test
    /// would also reject the good frame after a spike.
    pub fn drop_jumps(&mut self, radius: usize, max_m: f64, max_rad: f64) -> u64 {
        let frames: Vec<u64> = self.observations.keys().copied().collect();
        let mut outliers = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            let lo = i.saturating_sub(radius);
            let hi = (i + radius + 1).min(frames.len());
            let neighbours: Vec<&Observation> = (lo..hi)
                .filter(|&j| j != i)
                .map(|j| &self.observations[&frames[j]])
                .collect();
            if neighbours.len() < 2 {
                continue;
            }
            let me = &self.observations[f].in_world;
            let mut axes = [Vec::new(), Vec::new(), Vec::new()];
            for n in &neighbours {
                for (k, axis) in axes.iter_mut().enumerate() {
                    axis.push(n.in_world.translation.vector[k]);
                }
            }
            let centre: Vec<f64> = axes.iter_mut().filter_map(|a| median(a)).collect();
            let dp = ((me.translation.x - centre[0]).powi(2)
                + (me.translation.y - centre[1]).powi(2)
                + (me.translation.z - centre[2]).powi(2))
            .sqrt();
            let mut angles: Vec<f64> = neighbours
                .iter()
                .map(|n| n.in_world.rotation.angle_to(&me.rotation))
                .collect();
            let dr = median(&mut angles).unwrap_or(0.0);
            if dp > max_m || dr > max_rad {
                outliers.push(*f);
            }
        }
        for f in &outliers {
            self.observations.remove(f);
        }
        outliers.len() as u64
    }

    /// The world pose at `frame`: observed, or interpolated between kept neighbours no more than
    /// `max_gap` frames apart.
    pub fn world_at(&self, frame: u64, max_gap: u64) -> Option<Pose> {
        if let Some(o) = self.observations.get(&frame) {
            return Some(o.in_world);
        }
        let (fa, a) = self.observations.range(..frame).next_back()?;
        let (fb, b) = self.observations.range(frame..).next()?;
        if fb - fa > max_gap + 1 {
            return None;
        }
        let t = (frame - fa) as f64 / (fb - fa) as f64;
        Some(interpolate(&a.in_world, &b.in_world, t))
    }

    /// The future poses of the observation at `frame`, `stride` frames apart, expressed in the
    /// camera of `frame`; stops at the first step that cannot be bridged.
    pub fn future_in_current_camera(
        &self,
        frame: u64,
        stride: u64,
        steps: usize,
        max_gap: u64,
    ) -> Vec<Pose> {
        let Some(current) = self.observations.get(&frame) else {
            return Vec::new();
        };
        (1..=steps as u64)
            .map_while(|k| {
                self.world_at(frame + k * stride, max_gap)
                    .map(|w| current.t_cw * w)
            })
            .collect()
    }
}

fn interpolate(a: &Pose, b: &Pose, t: f64) -> Pose {
    let p = a.translation.vector.lerp(&b.translation.vector, t);
    let r = a.rotation.slerp(&b.rotation, t);
    Isometry3::from_parts(Translation3::from(p), r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn obs(frame: u64, x: f64) -> Observation {
        let pose =
            Isometry3::from_parts(Translation3::new(x, 0.0, 0.5), UnitQuaternion::identity());
        Observation {
            frame,
            in_camera: pose,
            in_world: pose,
            t_cw: Pose::identity(),
        }
    }

    fn line(frames: impl Iterator<Item = u64>) -> Trajectory {
        Trajectory {
            observations: frames.map(|f| (f, obs(f, 0.01 * f as f64))).collect(),
        }
    }

    #[test]
    fn a_spike_is_dropped_and_its_neighbours_kept() {
        let mut t = line(1..=20);
        t.observations
            .get_mut(&10)
            .unwrap()
            .in_world
            .translation
            .vector += Vector3::new(0.0, 0.3, 0.0);
        assert_eq!(t.drop_jumps(3, 0.08, 0.8), 1);
        assert!(!t.observations.contains_key(&10) && t.observations.contains_key(&11));
    }

    #[test]
    fn short_gaps_interpolate_and_long_gaps_stop_the_chunk() {
        let t = line((1..=10).chain(13..=20).chain(40..=50));
        let p = t.world_at(12, 3).unwrap();
        assert!((p.translation.x - 0.12).abs() < 1e-12);
        assert!(t.world_at(30, 3).is_none());
        let future = t.future_in_current_camera(18, 2, 10, 3);
        assert_eq!(future.len(), 1, "20 is kept, 22 lies in the long gap");
    }
}
