//! What a HaMeR-like hand detector would report for the true hand: metric camera-frame joints and
//! `global_orient`, with position and rotation noise, missed frames (single and in bursts), a few
//! low-confidence frames and rare gross outliers.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::hand_model::{HandModel, global_orient_for};
use crate::hands::{Hand, Side};
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_world::camera_motion::gaussian_vector;

/// The detector's error model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorNoise {
    /// Per-axis position noise across the image plane (camera x and y), metres.
    pub position_sigma_m: f64,
    /// Position noise along the camera z axis: monocular depth is the least certain, metres.
    pub depth_sigma_m: f64,
    /// Per-axis rotation noise, degrees (the mean angle error is about 1.6 times this).
    pub rotation_sigma_deg: f64,
    /// Extra per-joint noise on top of the rigid hand error, metres.
    pub joint_sigma_m: f64,
    /// Chance that a frame's hand is missed on its own.
    pub dropout_rate: f64,
    /// Chance per frame that a burst of 2–5 missed frames starts.
    pub burst_rate: f64,
    /// Chance that a detected hand has a low confidence.
    pub low_confidence_rate: f64,
    /// Chance that a detected hand is grossly wrong (a jump, a depth blow-up or a flipped hand).
    pub outlier_rate: f64,
}

impl Default for DetectorNoise {
    fn default() -> Self {
        Self {
            position_sigma_m: 0.005,
            depth_sigma_m: 0.008,
            rotation_sigma_deg: 1.5,
            joint_sigma_m: 0.002,
            dropout_rate: 0.03,
            burst_rate: 0.01,
            low_confidence_rate: 0.05,
            outlier_rate: 0.01,
        }
    }
}

/// The confidence range of good detections (HaMeR's keypoint-confidence sum over 21 joints, as
/// the fixtures show), and of poor ones.
const GOOD_CONFIDENCE: std::ops::Range<f64> = 12.0..21.0;
const LOW_CONFIDENCE: std::ops::Range<f64> = 1.0..5.0;

impl DetectorNoise {
    /// Which of `frames` frames the detector misses regardless of visibility (bursts included).
    pub fn missed_frames<R: Rng + ?Sized>(&self, rng: &mut R, frames: usize) -> Vec<bool> {
        let mut missed = vec![false; frames];
        let mut k = 0;
        while k < frames {
            if rng.random_bool(self.burst_rate.clamp(0.0, 1.0)) {
                let length = rng.random_range(2..=5);
                missed
                    .iter_mut()
                    .skip(k)
                    .take(length)
                    .for_each(|m| *m = true);
                k += length;
                continue;
            }
            missed[k] |= rng.random_bool(self.dropout_rate.clamp(0.0, 1.0));
            k += 1;
        }
        missed
    }

    /// The detector's report of a right hand whose true wrist is at `t_world_wrist`, seen from
    /// `t_cw`; `None` when the hand is not in view.
    pub fn detect<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        hand: &HandModel,
        grip: f64,
        t_world_wrist: &Pose,
        t_cw: &Pose,
        camera: &Intrinsics,
    ) -> Option<Hand> {
        let t_cam_wrist = t_cw * t_world_wrist;
        if !in_view(hand, grip, &t_cam_wrist, camera) {
            return None;
        }
        let mut noisy = self.perturb(rng, &t_cam_wrist);
        if rng.random_bool(self.outlier_rate.clamp(0.0, 1.0)) {
            noisy = outlier(rng, &noisy);
        }
        let confidence = if rng.random_bool(self.low_confidence_rate.clamp(0.0, 1.0)) {
            rng.random_range(LOW_CONFIDENCE)
        } else {
            rng.random_range(GOOD_CONFIDENCE)
        };
        let mut joints = [[0.0; 3]; crate::hands::JOINT_COUNT];
        for (out, j) in joints.iter_mut().zip(hand.joints_in_wrist_frame(grip)) {
            let extra = if j == Point3::origin() {
                Vector3::zeros()
            } else {
                gaussian_vector(rng, self.joint_sigma_m)
            };
            let p = noisy * j + extra;
            *out = [p.x, p.y, p.z];
        }
        Some(Hand {
            side: Side::Right,
            joints,
            global_orient: global_orient_for(noisy.rotation.to_rotation_matrix().matrix()),
            confidence,
        })
    }

    fn perturb<R: Rng + ?Sized>(&self, rng: &mut R, t_cam_wrist: &Pose) -> Pose {
        let mut offset = gaussian_vector(rng, self.position_sigma_m);
        offset.z = self.depth_sigma_m * gaussian_vector(rng, 1.0).z;
        let turn = gaussian_vector(rng, self.rotation_sigma_deg.to_radians());
        Pose::from_parts(
            Translation3::from(t_cam_wrist.translation.vector + offset),
            UnitQuaternion::from_scaled_axis(turn) * t_cam_wrist.rotation,
        )
    }
}

/// A grossly wrong reconstruction, of one of the kinds HaMeR produces.
fn outlier<R: Rng + ?Sized>(rng: &mut R, pose: &Pose) -> Pose {
    match rng.random_range(0..3) {
        0 => {
            let jump = gaussian_vector(rng, 1.0)
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::x)
                * rng.random_range(0.1..0.4);
            Pose::from_parts(
                Translation3::from(pose.translation.vector + jump),
                pose.rotation,
            )
        }
        1 => {
            // Depth blown up along the viewing ray: the hand looks small and far.
            let scaled = pose.translation.vector * rng.random_range(2.0..4.0);
            Pose::from_parts(Translation3::from(scaled), pose.rotation)
        }
        _ => {
            let axis = gaussian_vector(rng, 1.0)
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::z);
            Pose::from_parts(
                pose.translation,
                UnitQuaternion::from_scaled_axis(axis * std::f64::consts::PI) * pose.rotation,
            )
        }
    }
}

/// Whether enough of the hand is inside the image for a detector to fire: the wrist or the
/// middle knuckle in front of the camera and inside the frame.
fn in_view(hand: &HandModel, grip: f64, t_cam_wrist: &Pose, camera: &Intrinsics) -> bool {
    let joints = hand.joints_in_wrist_frame(grip);
    [0usize, 9].iter().any(|&j| {
        let p = t_cam_wrist * joints[j];
        p.z > 0.05 && camera.project(&p).is_some_and(|px| camera.contains(&px))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_has_the_configured_size() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let hand = HandModel::random(&mut rng);
        let camera = Intrinsics::pinhole(456, 256, 250.0, 249.0, 228.0, 128.0);
        let truth = Pose::from_parts(
            Translation3::new(0.05, 0.1, 0.5),
            UnitQuaternion::from_euler_angles(0.4, 0.2, -0.3),
        );
        let noise = DetectorNoise {
            outlier_rate: 0.0,
            ..DetectorNoise::default()
        };
        let (mut position, mut angle, mut n) = (0.0, 0.0, 0.0);
        for _ in 0..400 {
            let h = noise
                .detect(&mut rng, &hand, 1.0, &truth, &Pose::identity(), &camera)
                .expect("hand in view");
            position += (Vector3::from(h.joints[0]) - truth.translation.vector).norm();
            let r = h.global_orient * crate::hands::wrist::hand_to_gripper_axes();
            let q = UnitQuaternion::from_matrix(&r);
            angle += q.angle_to(&truth.rotation).to_degrees();
            n += 1.0;
        }
        let (position, angle) = (position / n, angle / n);
        assert!(
            (0.005..0.015).contains(&position),
            "mean position error {position} m"
        );
        assert!((1.5..3.5).contains(&angle), "mean rotation error {angle}°");
    }

    #[test]
    fn bursts_and_dropouts_miss_a_few_percent() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let missed = DetectorNoise::default().missed_frames(&mut rng, 10_000);
        let rate = missed.iter().filter(|&&m| m).count() as f64 / 1e4;
        assert!((0.03..0.1).contains(&rate), "{rate}");
    }
}
