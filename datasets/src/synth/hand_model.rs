//! A simple articulated human right hand: 21 joints in OpenPose order around the wrist, and a
//! mesh of boxes (palm, finger segments, forearm) to render.
//!
//! The wrist frame is the official ZeroMimic wrist frame, `global_orient · M` with
//! M = [[0,0,−1],[0,1,0],[1,0,0]]: z runs from the wrist along the fingers, x points to the thumb
//! (radial) side of a right hand, y out of the back of the hand; the palm faces −y. So HaMeR's
//! `global_orient` for a hand whose wrist frame is `R` is `R · Mᵀ`.

use nalgebra::{Matrix3, Point3, Vector3};
use rand::Rng;

use crate::hands::JOINT_COUNT;
use crate::hands::wrist::hand_to_gripper_axes;
use zm_core::pose::Pose;
use zm_world::render::{Material, Mesh, Rgb, Texture};
use zm_world::scene::labels;

pub use zm_world::hand::GRASP_POINT;

/// One person's hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandModel {
    /// Overall size factor (1 = an average adult hand, 18.5 cm long).
    pub size: f64,
    pub skin: Rgb,
    pub sleeve: Rgb,
}

const SKIN_TONES: [Rgb; 5] = [
    [0.93, 0.76, 0.65],
    [0.85, 0.64, 0.50],
    [0.72, 0.52, 0.38],
    [0.55, 0.38, 0.26],
    [0.40, 0.27, 0.18],
];

/// Fingers as (knuckle position in the wrist frame at size 1, segment lengths).
const FINGERS: [([f64; 3], [f64; 3]); 4] = [
    ([0.024, 0.0, 0.088], [0.040, 0.024, 0.019]),   // index
    ([0.003, 0.002, 0.092], [0.044, 0.027, 0.020]), // middle
    ([-0.017, 0.0, 0.086], [0.041, 0.026, 0.019]),  // ring
    ([-0.035, -0.003, 0.076], [0.032, 0.019, 0.017]), // pinky
];

/// Flexion of the three finger joints at a full grasp, radians.
const FINGER_CURL: [f64; 3] = [1.2, 1.5, 0.9];

impl HandModel {
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> HandModel {
        let tone = SKIN_TONES[rng.random_range(0..SKIN_TONES.len())];
        HandModel {
            size: rng.random_range(0.9..1.1),
            skin: tone.map(|c| (c + rng.random_range(-0.03..0.03f32)).clamp(0.0, 1.0)),
            sleeve: {
                // Clothing: mostly muted greys, blues and browns.
                let grey = rng.random_range(0.12..0.7f32);
                [0, 1, 2].map(|_| (grey + rng.random_range(-0.1..0.1f32)).clamp(0.0, 1.0))
            },
        }
    }

    /// The 21 joints (OpenPose order, `[0]` the wrist at the origin) in the wrist frame, with the
    /// grip closed by `grip` (0 = open flat hand, 1 = fist around a bar).
    pub fn joints_in_wrist_frame(&self, grip: f64) -> [Point3<f64>; JOINT_COUNT] {
        let s = self.size;
        let grip = grip.clamp(0.0, 1.0);
        let mut joints = [Point3::origin(); JOINT_COUNT];
        // Thumb: from the base of the palm, out to the radial side, curling towards the palm.
        let thumb_base = Point3::new(0.022, -0.012, 0.028) * s;
        let thumb_dir = Vector3::new(0.55, -0.35 - 0.4 * grip, 0.75 - 0.2 * grip).normalize();
        let thumb_bend = Vector3::new(-0.5 * grip, -0.3 * grip, 0.0);
        let thumb_lengths = [0.040f64, 0.032, 0.028];
        joints[1] = thumb_base;
        let mut direction = thumb_dir;
        for (k, length) in thumb_lengths.iter().enumerate() {
            joints[2 + k] = joints[1 + k] + direction * (*length * s);
            direction = (direction + thumb_bend).normalize();
        }
        for (f, (knuckle, lengths)) in FINGERS.iter().enumerate() {
            let base = 5 + 4 * f;
            joints[base] = Point3::from(Vector3::from(*knuckle) * s);
            let mut angle = 0.0;
            for k in 0..3 {
                angle += grip * FINGER_CURL[k];
                // Flexion turns the finger from +z towards the palm (−y).
                let direction = Vector3::new(0.0, -angle.sin(), angle.cos());
                joints[base + 1 + k] = joints[base + k] + direction * lengths[k] * s;
            }
        }
        joints
    }

    /// The hand and forearm in the world frame for a wrist at `t_world_wrist`; the forearm runs
    /// back from the wrist towards `elbow` (world).
    pub fn mesh(&self, t_world_wrist: &Pose, grip: f64, elbow: &Point3<f64>) -> Mesh {
        let skin = Material::new(
            self.skin,
            Texture::Noise {
                scale: 0.03,
                amplitude: 0.06,
            },
            labels::HAND,
        );
        let sleeve = Material::new(
            self.sleeve,
            Texture::Noise {
                scale: 0.05,
                amplitude: 0.1,
            },
            labels::HAND,
        );
        let s = self.size;
        let joints = self.joints_in_wrist_frame(grip).map(|j| t_world_wrist * j);
        let back_of_hand = t_world_wrist.rotation * Vector3::y();
        let mut mesh = Mesh::box_between(
            Point3::new(-0.045 * s, -0.013 * s, 0.0),
            Point3::new(0.036 * s, 0.011 * s, 0.09 * s),
            skin,
        )
        .transformed(t_world_wrist);
        let mut limb = |from: Point3<f64>, to: Point3<f64>, width: f64, material: Material| {
            mesh.append(&Mesh::beam(
                from,
                to,
                width,
                width * 0.85,
                back_of_hand,
                material,
            ));
        };
        for chain in [
            [1, 2, 3, 4],
            [5, 6, 7, 8],
            [9, 10, 11, 12],
            [13, 14, 15, 16],
            [17, 18, 19, 20],
        ] {
            for pair in chain.windows(2) {
                limb(joints[pair[0]], joints[pair[1]], 0.018 * s, skin);
            }
        }
        limb(
            t_world_wrist * Point3::new(0.0, 0.0, 0.01),
            *elbow,
            0.055 * s,
            skin,
        );
        let sleeve_start = joints[0] + (elbow - joints[0]) * 0.45;
        limb(sleeve_start, *elbow, 0.075 * s, sleeve);
        mesh
    }
}

/// HaMeR's `global_orient` for a hand whose wrist frame has rotation `r_wrist` (same frame):
/// `r_wrist · Mᵀ`, so that `global_orient · M = r_wrist`.
pub fn global_orient_for(r_wrist: &Matrix3<f64>) -> Matrix3<f64> {
    r_wrist * hand_to_gripper_axes().transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_closed_hand_wraps_around_the_grasp_point() {
        let hand = HandModel::random(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
        let open = hand.joints_in_wrist_frame(0.0);
        let closed = hand.joints_in_wrist_frame(1.0);
        let grasp = Point3::from(GRASP_POINT);
        let tips = [8, 12, 16, 20];
        let mean_tip_distance = |j: &[Point3<f64>; JOINT_COUNT]| {
            tips.iter().map(|&t| (j[t] - grasp).norm()).sum::<f64>() / 4.0
        };
        assert!(
            mean_tip_distance(&closed) < 0.045,
            "{}",
            mean_tip_distance(&closed)
        );
        assert!(mean_tip_distance(&open) > mean_tip_distance(&closed) + 0.03);
        // Open fingers point along +z; the index finger is on the thumb (+x) side.
        assert!(open[8].z > 0.15 && open[5].x > open[17].x);
    }

    #[test]
    fn global_orient_times_m_gives_the_wrist_frame_back() {
        let r = *nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.0).matrix();
        let g = global_orient_for(&r);
        assert!((g * hand_to_gripper_axes() - r).norm() < 1e-12);
    }
}
