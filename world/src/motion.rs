//! Smooth human-like motion: minimum-jerk profiles and pose interpolation.

use nalgebra::{Translation3, UnitQuaternion};

use zm_core::pose::Pose;

/// The minimum-jerk profile `10s³ − 15s⁴ + 6s⁵` on `[0, 1]` (clamped): zero velocity and
/// acceleration at both ends, as human reaching and pulling movements show.
pub fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// Where a movement from `from` to `to` lasting `frames` frames is at frame `k` (0-based,
/// `k = frames - 1` reaches `to`).
pub fn min_jerk_between(from: f64, to: f64, k: usize, frames: usize) -> f64 {
    let s = if frames <= 1 {
        1.0
    } else {
        k as f64 / (frames - 1) as f64
    };
    from + (to - from) * min_jerk(s)
}

/// Linear position and spherical rotation interpolation between two poses, `s ∈ [0, 1]`.
pub fn interpolate_pose(a: &Pose, b: &Pose, s: f64) -> Pose {
    let translation = a.translation.vector.lerp(&b.translation.vector, s);
    let rotation: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, s);
    Pose::from_parts(Translation3::from(translation), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_starts_and_ends_at_rest() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert!((min_jerk(1.0) - 1.0).abs() < 1e-12);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-12);
        let slope = |s: f64| (min_jerk(s + 1e-6) - min_jerk(s)) / 1e-6;
        assert!(slope(0.0).abs() < 1e-4 && slope(1.0 - 1e-6).abs() < 1e-4);
        assert_eq!(min_jerk_between(2.0, 4.0, 9, 10), 4.0);
    }
}
