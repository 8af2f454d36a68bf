//! An egocentric head camera: a standing person looking at their hand's work area, with slow
//! drift, walking-in-place head bob, and high-frequency jitter.

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;

use zm_core::pose::Pose;

/// A sum of sinusoids with random phases: smooth, bounded, aperiodic-looking drift.
#[derive(Debug, Clone, PartialEq)]
pub struct Wobble {
    /// (amplitude, angular frequency rad/s, phase) per component, per axis.
    terms: Vec<[(f64, f64, f64); 3]>,
}

impl Wobble {
    /// `components` sinusoids per axis with amplitudes up to `amplitude` and periods in
    /// `periods` seconds.
    pub fn random<R: Rng + ?Sized>(
        rng: &mut R,
        components: usize,
        amplitude: f64,
        periods: [f64; 2],
    ) -> Wobble {
        let terms = (0..components)
            .map(|_| {
                [0, 1, 2].map(|_| {
                    let period = rng.random_range(periods[0]..periods[1]);
                    (
                        amplitude * rng.random_range(0.3..1.0),
                        std::f64::consts::TAU / period,
                        rng.random_range(0.0..std::f64::consts::TAU),
                    )
                })
            })
            .collect();
        Wobble { terms }
    }

    pub fn at(&self, t: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for axes in &self.terms {
            for (k, &(a, w, phase)) in axes.iter().enumerate() {
                v[k] += a * (w * t + phase).sin();
            }
        }
        v
    }
}

/// The head's motion for one clip; a pure function of time once drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadMotion {
    /// Where the head stands at rest, world frame.
    pub base: Point3<f64>,
    /// How much the head follows the hand's displacement from its start (a person stepping back
    /// as a drawer comes out).
    pub follow: f64,
    position_drift: Wobble,
    gaze_drift: Wobble,
    bob_amplitude: f64,
    bob_frequency: f64,
    bob_phase: f64,
    roll: Wobble,
    /// Per-frame jitter rotation vectors (radians), drawn up front so rendering order is free.
    jitter: Vec<Vector3<f64>>,
}

impl HeadMotion {
    /// A head standing at `base`, for `frames` frames.
    pub fn random<R: Rng + ?Sized>(rng: &mut R, base: Point3<f64>, frames: usize) -> HeadMotion {
        let jitter_sigma = rng.random_range(0.001..0.004);
        // Jitter is smoothed over a couple of frames: real head shake is not white noise.
        let mut jitter = Vec::with_capacity(frames);
        let mut state = Vector3::zeros();
        for _ in 0..frames {
            let kick = gaussian_vector(rng, jitter_sigma);
            state = state * 0.5 + kick;
            jitter.push(state);
        }
        HeadMotion {
            base,
            follow: rng.random_range(0.1..0.4),
            position_drift: Wobble::random(rng, 2, 0.025, [1.5, 5.0]),
            gaze_drift: Wobble::random(rng, 2, 0.04, [1.0, 4.0]),
            bob_amplitude: rng.random_range(0.002..0.008),
            bob_frequency: rng.random_range(1.4..2.2) * std::f64::consts::TAU,
            bob_phase: rng.random_range(0.0..std::f64::consts::TAU),
            roll: Wobble::random(rng, 1, 0.04, [2.0, 6.0]),
            jitter,
        }
    }

    /// `T_cw` at time `t` (seconds) and frame index `k`, looking at `target` (world), with the
    /// hand displaced by `hand_offset` from where it started.
    pub fn t_cw(&self, t: f64, k: usize, target: &Point3<f64>, hand_offset: &Vector3<f64>) -> Pose {
        let bob =
            Vector3::z() * self.bob_amplitude * (self.bob_frequency * t + self.bob_phase).sin();
        let eye = self.base + self.position_drift.at(t) + bob + hand_offset * self.follow;
        let gaze = target + self.gaze_drift.at(t);
        let roll = self.roll.at(t).x;
        let jitter = self.jitter.get(k).copied().unwrap_or_else(Vector3::zeros);
        let r_wc = look_at(&eye, &gaze, roll) * UnitQuaternion::from_scaled_axis(jitter);
        Pose::from_parts(Translation3::from(eye.coords), r_wc).inverse()
    }
}

/// A vector of three independent zero-mean normals with standard deviation `sigma`.
pub fn gaussian_vector<R: Rng + ?Sized>(rng: &mut R, sigma: f64) -> Vector3<f64> {
    let mut draw = || sigma * rng.sample::<f64, _>(StandardNormal);
    Vector3::new(draw(), draw(), draw())
}

/// The camera-to-world rotation of an OpenCV camera at `eye` looking at `target` (z forward,
/// x right, y down, horizon level in a z-up world), rolled by `roll` radians about its z axis.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>, roll: f64) -> UnitQuaternion<f64> {
    let forward = (target - eye)
        .try_normalize(1e-9)
        .unwrap_or_else(|| -Vector3::z());
    let right = forward
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    let down = forward.cross(&right);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    UnitQuaternion::from_rotation_matrix(&r)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll)
}

/// Where a person's eyes are when working at `reference` (world frame, z up, the furniture's
/// fronts facing +y): 0.4–0.65 m above it, 0.5–0.8 m away, a little to the right
/// (bearing 0.1–0.45 rad towards +x), and at least at `clearance_y` in front. The simulator
/// places its camera by the same rule, as the paper places its camera at an egocentric-like
/// vantage point.
pub fn egocentric_eye<R: Rng + ?Sized>(
    rng: &mut R,
    reference: &Point3<f64>,
    clearance_y: f64,
) -> Point3<f64> {
    let height = (reference.z + rng.random_range(0.4..0.65)).clamp(0.9, 1.75);
    let distance = rng.random_range(0.5..0.8f64);
    let across = (distance.powi(2) - (height - reference.z).powi(2))
        .max(0.0)
        .sqrt()
        .max(0.15);
    let bearing = rng.random_range(0.1..0.45f64);
    Point3::new(
        reference.x + across * bearing.sin(),
        (reference.y + across * bearing.cos()).max(clearance_y),
        height,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn look_at_puts_the_target_on_the_optical_axis() {
        let eye = Point3::new(0.3, 0.6, 1.6);
        let target = Point3::new(0.1, 0.05, 0.7);
        let r_wc = look_at(&eye, &target, 0.0);
        let t_cw = Pose::from_parts(Translation3::from(eye.coords), r_wc).inverse();
        let p = t_cw * target;
        assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9 && p.z > 0.0);
        // World up appears upwards in the image (negative camera y).
        let up = t_cw * (target + Vector3::z() * 0.1);
        assert!(up.y < 0.0);
    }

    #[test]
    fn the_head_keeps_the_target_in_view_while_it_shakes() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let target = Point3::new(0.2, 0.05, 0.6);
        let head = HeadMotion::random(&mut rng, Point3::new(0.4, 0.6, 1.6), 90);
        for k in 0..90 {
            let p = head.t_cw(k as f64 / 30.0, k, &target, &Vector3::zeros()) * target;
            let angle = (p.x.hypot(p.y) / p.z).atan();
            assert!(angle < 0.2, "frame {k}: target {angle} rad off axis");
        }
    }
}
