//! ACT temporal ensembling (Zhao et al. 2023, LeRobot's `ACTTemporalEnsembler`), on decoded
//! poses.
//!
//! A chunk is predicted at every control step; each future step thus collects several
//! predictions, averaged with weights `w_i = exp(−coeff · i)`, `i = 0` the oldest prediction
//! (a positive coefficient trusts older predictions more; ACT uses 0.01). The arithmetic is
//! LeRobot's online update, so the result equals the closed-form weighted mean.
//!
//! The actions of ZeroMimic are relative to the pose at prediction time, so they are averaged
//! after decoding, as absolute poses in the camera frame: positions arithmetically, rotations as
//! the normalized weighted sum of sign-aligned quaternions (exact for the small spreads between
//! consecutive predictions). This assumes one camera frame across the steps (a fixed robot
//! camera); with a moving camera the poses must first be brought into one frame.

use std::collections::VecDeque;

use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};
use zm_core::pose::Pose;

/// One future step's running average.
#[derive(Debug, Clone)]
struct Slot {
    position: Vector3<f64>,
    /// Sign-aligned weighted mean of the quaternions (`[x, y, z, w]`, not normalized).
    rotation: Vector4<f64>,
    /// Predictions averaged so far.
    count: usize,
}

/// The ensembler's state across control steps.
#[derive(Debug, Clone)]
pub struct TemporalEnsembler {
    weights: Vec<f64>,
    cumulative: Vec<f64>,
    slots: VecDeque<Slot>,
}

impl TemporalEnsembler {
    /// An ensembler for chunks of `chunk` steps with coefficient `coeff`.
    pub fn new(coeff: f64, chunk: usize) -> Self {
        let weights: Vec<f64> = (0..chunk.max(1))
            .map(|i| (-coeff * i as f64).exp())
            .collect();
        let cumulative = weights
            .iter()
            .scan(0.0, |acc, w| {
                *acc += w;
                Some(*acc)
            })
            .collect();
        Self {
            weights,
            cumulative,
            slots: VecDeque::new(),
        }
    }

    /// Forget the past predictions (start of an episode).
    pub fn reset(&mut self) {
        self.slots.clear();
    }

    /// Chunk length this ensembler was made for.
    pub fn chunk_len(&self) -> usize {
        self.weights.len()
    }

    /// Add the chunk predicted at this step; returns the pose to execute now. A chunk of
    /// another length than the ensembler's resets it first.
    pub fn update(&mut self, chunk: &[Pose]) -> Option<Pose> {
        let n = self.weights.len();
        if chunk.len() != n {
            self.reset();
            return chunk.first().copied();
        }
        if self.slots.is_empty() {
            self.slots = chunk.iter().map(slot).collect();
        } else {
            for (s, p) in self.slots.iter_mut().zip(chunk) {
                let q = aligned(&p.rotation, &s.rotation);
                let (old, new) = (self.cumulative[s.count - 1], self.cumulative[s.count]);
                let w = self.weights[s.count];
                s.position = (s.position * old + p.translation.vector * w) / new;
                s.rotation = (s.rotation * old + q * w) / new;
                // LeRobot clamps at n; a slot is popped before its count could reach n, and
                // n − 1 keeps every index in range.
                s.count = (s.count + 1).min(n - 1);
            }
            self.slots.push_back(slot(&chunk[n - 1]));
        }
        self.slots.pop_front().map(|s| to_pose(&s))
    }
}

fn slot(p: &Pose) -> Slot {
    Slot {
        position: p.translation.vector,
        rotation: p.rotation.coords,
        count: 1,
    }
}

/// `q` or `−q`, whichever lies on the side of `reference` (the same rotation).
fn aligned(q: &UnitQuaternion<f64>, reference: &Vector4<f64>) -> Vector4<f64> {
    let c = q.coords;
    if c.dot(reference) < 0.0 { -c } else { c }
}

fn to_pose(s: &Slot) -> Pose {
    let rotation = UnitQuaternion::from_quaternion(Quaternion::from(s.rotation));
    Pose::from_parts(s.position.into(), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn at(x: f64, yaw: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, 0.0, 1.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    #[test]
    fn first_chunk_passes_through() {
        let mut e = TemporalEnsembler::new(0.01, 3);
        let out = e
            .update(&[at(1.0, 0.0), at(2.0, 0.0), at(3.0, 0.0)])
            .unwrap();
        assert!((out.translation.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn matches_the_closed_form_weighted_mean() {
        // Chunks predicted at t = 0, 1, 2 all cover step 2; its ensembled value must be
        // Σ w_i x_i / Σ w_i with i = 0 the oldest (t = 0) prediction.
        let coeff = 0.5;
        let mut e = TemporalEnsembler::new(coeff, 3);
        let chunks = [
            [at(0.0, 0.0), at(1.0, 0.0), at(10.0, 0.30)],
            [at(1.0, 0.0), at(20.0, 0.20), at(0.0, 0.0)],
            [at(30.0, 0.10), at(0.0, 0.0), at(0.0, 0.0)],
        ];
        let mut last = None;
        for c in &chunks {
            last = e.update(c);
        }
        let w: Vec<f64> = (0..3).map(|i| (-coeff * i as f64).exp()).collect();
        let total: f64 = w.iter().sum();
        let want_x = (10.0 * w[0] + 20.0 * w[1] + 30.0 * w[2]) / total;
        let want_yaw = (0.30 * w[0] + 0.20 * w[1] + 0.10 * w[2]) / total;
        let got = last.unwrap();
        assert!(
            (got.translation.x - want_x).abs() < 1e-9,
            "{}",
            got.translation.x
        );
        // Quaternion averaging of rotations about one axis is exact to second order.
        let (_, _, yaw) = got.rotation.euler_angles();
        assert!((yaw - want_yaw).abs() < 1e-3, "{yaw} vs {want_yaw}");
    }

    #[test]
    fn opposite_quaternion_signs_average_as_one_rotation() {
        let mut e = TemporalEnsembler::new(0.0, 2);
        let p = at(0.0, 0.4);
        let flipped = Pose::from_parts(
            p.translation,
            UnitQuaternion::new_unchecked(-p.rotation.into_inner()),
        );
        e.update(&[p, p]);
        let out = e.update(&[flipped, flipped]).unwrap();
        assert!(out.rotation.angle_to(&p.rotation) < 1e-9);
    }
}
