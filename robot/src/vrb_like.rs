//! The VRB-like 2-D baseline of the paper's post-grasp comparison.
//!
//! VRB predicts where the contact point goes in the image, not in 3-D, and gives no
//! orientation. To execute it, the paper samples a target end-point depth at random and
//! interpolates a straight line to it with the gripper's orientation fixed. Here the 2-D
//! prediction is the image projection of a 6-D policy's chunk end, so the baseline differs
//! from that policy only by what a 2-D method cannot know: the depth of the motion and how
//! the wrist turns.

use std::sync::Mutex;

use image::RgbImage;
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

use crate::policy::{ChunkPolicy, PolicyError};

/// How far, at most, the random end depth lies from the wrist's current depth (metres).
pub const END_DEPTH_SPREAD: f64 = 0.25;

/// A 2-D endpoint from `inner`, lifted at a random depth, reached in a straight line.
pub struct VrbLikePolicy<P> {
    inner: P,
    intrinsics: Intrinsics,
    rng: Mutex<ChaCha8Rng>,
    seed: u64,
}

impl<P: ChunkPolicy> VrbLikePolicy<P> {
    pub fn new(inner: P, intrinsics: Intrinsics, seed: u64) -> Self {
        Self {
            inner,
            intrinsics,
            rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)),
            seed,
        }
    }
}

impl<P: ChunkPolicy> ChunkPolicy for VrbLikePolicy<P> {
    fn name(&self) -> &str {
        "vrb-like"
    }

    fn reset(&self) {
        self.inner.reset();
        *self.rng.lock().unwrap_or_else(|e| e.into_inner()) = ChaCha8Rng::seed_from_u64(self.seed);
    }

    fn predict(
        &self,
        current: &RgbImage,
        goal: &RgbImage,
        pose_in_camera: &Pose,
    ) -> Result<Vec<Pose>, PolicyError> {
        let chunk = self.inner.predict(current, goal, pose_in_camera)?;
        let end = chunk
            .last()
            .ok_or(PolicyError::WrongLength {
                expected: 1,
                got: 0,
            })?
            .translation
            .vector;
        let pixel = self
            .intrinsics
            .project(&Point3::from(end))
            .ok_or_else(|| PolicyError::Failed("the 2-D endpoint lies behind the camera".into()))?;
        let start = pose_in_camera.translation.vector;
        let depth = {
            let mut rng = self.rng.lock().unwrap_or_else(|e| e.into_inner());
            (start.z + rng.random_range(-END_DEPTH_SPREAD..=END_DEPTH_SPREAD)).max(0.2)
        };
        let lifted = self.intrinsics.unproject(&pixel, depth).coords;
        let n = chunk.len();
        Ok((1..=n)
            .map(|k| {
                let s = k as f64 / n as f64;
                Pose::from_parts(start.lerp(&lifted, s).into(), pose_in_camera.rotation)
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{Decoded, ZeroMotionPolicy};

    struct Fixed(Vec<Pose>);
    impl ChunkPolicy for Fixed {
        fn name(&self) -> &str {
            "fixed"
        }
        fn predict(&self, _: &RgbImage, _: &RgbImage, _: &Pose) -> Result<Vec<Pose>, PolicyError> {
            Ok(self.0.clone())
        }
    }

    #[test]
    fn keeps_the_pixel_and_the_orientation_and_draws_the_depth() {
        let k = Intrinsics::pinhole(456, 256, 250.0, 250.0, 228.0, 128.0);
        let start = Pose::from_parts(
            nalgebra::Vector3::new(0.0, 0.0, 0.7).into(),
            nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.1, -0.2),
        );
        let end = Pose::translation(0.1, 0.05, 0.6);
        let policy = VrbLikePolicy::new(Fixed(vec![start, end]), k, 7);
        let image = RgbImage::new(4, 4);
        let chunk = policy.predict(&image, &image, &start).unwrap();
        assert_eq!(chunk.len(), 2);
        let last = chunk[1];
        let pixel = k.project(&Point3::from(last.translation.vector)).unwrap();
        let wanted = k.project(&Point3::from(end.translation.vector)).unwrap();
        assert!((pixel - wanted).norm() < 1e-9);
        assert!((last.translation.z - 0.7).abs() <= END_DEPTH_SPREAD + 1e-12);
        assert!(last.rotation.angle_to(&start.rotation) < 1e-12);
        // Reset replays the same random depths.
        policy.reset();
        assert_eq!(policy.predict(&image, &image, &start).unwrap(), chunk);
        // A zero-motion inner policy stays on its own pixel.
        let still = VrbLikePolicy::new(Decoded(ZeroMotionPolicy::default()), k, 1);
        let c = still.predict(&image, &image, &start).unwrap();
        let p0 = k.project(&Point3::from(start.translation.vector)).unwrap();
        let p1 = k.project(&Point3::from(c[9].translation.vector)).unwrap();
        assert!((p0 - p1).norm() < 1e-9);
    }
}
