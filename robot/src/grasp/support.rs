//! The support surface under the objects: the dominant plane of the grasp cloud (the counter
//! a cup stands on, the cabinet front a handle sticks out of), found by RANSAC.
//!
//! Grasp samplers on single-view clouds remove the support plane before sampling (Dex-Net and
//! GPD segment the object from the table): points on the support are not part of what the jaws
//! hold, and seeds there never give a grasp. The fingers may touch the support but not pass
//! through it.

use nalgebra::{Point3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use zm_core::pose::Pose;

use super::cloud::{SceneCloud, scatter};
use crate::gripper::TcpBox;

/// A point this close to the plane lies on it, metres.
pub const SUPPORT_BAND: f64 = 0.004;
/// How far a finger may reach past the plane (the depth image's noise), metres.
pub const SUPPORT_TOLERANCE: f64 = 0.002;
/// The plane must hold this share of the cloud to count as the support.
const MIN_SHARE: f64 = 0.25;
/// Normals within this angle of the plane's normal agree with it (cos 20°).
const NORMAL_AGREEMENT: f64 = 0.94;
const HYPOTHESES: usize = 48;

/// `normal · p = offset` on the plane; `normal` points to the side the camera sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportPlane {
    pub normal: Unit<Vector3<f64>>,
    pub offset: f64,
}

impl SupportPlane {
    /// Signed distance of `p` from the plane, positive on the camera's side.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset
    }

    /// How far the lowest corner of `b` (a gripper box, TCP frame) lies through the plane with
    /// the TCP at `t_c_tcp`: positive when it does, metres.
    pub fn penetration(&self, t_c_tcp: &Pose, b: &TcpBox) -> f64 {
        let (c, h) = (b.t_tcp_box.translation.vector, b.half_extents);
        (0..8)
            .map(|corner| {
                let sign = |bit: usize| if corner & bit == 0 { -1.0 } else { 1.0 };
                let local =
                    Point3::from(c + Vector3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z));
                -self.distance(&(t_c_tcp * local))
            })
            .fold(f64::MIN, f64::max)
    }

    /// Whether `p` lies on the support (within [`SUPPORT_BAND`]).
    pub fn holds(&self, p: &Point3<f64>) -> bool {
        self.distance(p).abs() <= SUPPORT_BAND
    }

    /// The dominant plane of `cloud`: each hypothesis is a sampled point with its normal; the
    /// one with most points within [`SUPPORT_BAND`] whose normals agree wins, refitted to those
    /// points by least squares. `None` when no plane holds a quarter of the cloud. The draws
    /// are seeded by a constant, so a cloud always gives the same plane; users call
    /// [`SceneCloud::support`], which fits it once.
    pub fn fit(cloud: &SceneCloud) -> Option<SupportPlane> {
        let with_normal: Vec<usize> = (0..cloud.len())
            .filter(|&i| cloud.normals[i].is_some())
            .collect();
        if with_normal.len() < 16 {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0x5EED_0F5A_9E00);
        let inliers = |plane: &SupportPlane| -> Vec<usize> {
            with_normal
                .iter()
                .copied()
                .filter(|&i| {
                    plane.holds(&cloud.points[i])
                        && cloud.normals[i]
                            .is_some_and(|n| n.dot(&plane.normal).abs() >= NORMAL_AGREEMENT)
                })
                .collect()
        };
        let best = (0..HYPOTHESES)
            .filter_map(|_| {
                let i = with_normal[rng.random_range(0..with_normal.len())];
                let plane = Self::through(&cloud.points[i], &cloud.normals[i]?)?;
                let support = inliers(&plane);
                Some((plane, support))
            })
            .max_by_key(|(_, support)| support.len())?;
        let refit = Self::least_squares(cloud, &best.1).unwrap_or(best.0);
        (inliers(&refit).len() as f64 >= MIN_SHARE * cloud.len() as f64).then_some(refit)
    }

    /// The plane through `p` with normal `n`, oriented towards the camera at the origin.
    fn through(p: &Point3<f64>, n: &Vector3<f64>) -> Option<SupportPlane> {
        let n = Unit::try_new(*n, 1e-9)?;
        let n = if n.dot(&-p.coords) < 0.0 { -n } else { n };
        Some(SupportPlane {
            normal: n,
            offset: n.dot(&p.coords),
        })
    }

    /// The plane of least squared distance to the points `indices` (the covariance's smallest
    /// eigenvector through their mean).
    fn least_squares(cloud: &SceneCloud, indices: &[usize]) -> Option<SupportPlane> {
        let points: Vec<Point3<f64>> = indices.iter().map(|&i| cloud.points[i]).collect();
        let (mean, eig) = scatter(&points)?;
        let k = eig.eigenvalues.imin();
        let n: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
        Self::through(&mean, &n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A counter seen from above: the plane y = 0.3 (camera y down) with a 5 cm box on it.
    fn counter_with_a_box() -> SceneCloud {
        let (mut points, mut normals) = (Vec::new(), Vec::new());
        for i in 0..60 {
            for j in 0..60 {
                let (x, z) = (-0.15 + 0.005 * i as f64, 0.45 + 0.005 * j as f64);
                let on_box = x.abs() < 0.03 && (z - 0.6).abs() < 0.03;
                let y = if on_box { 0.25 } else { 0.3 };
                points.push(Point3::new(x, y, z));
                normals.push(Some(Vector3::new(0.0, -1.0, 0.0)));
            }
        }
        SceneCloud::from_points(points, normals)
    }

    #[test]
    fn the_counter_is_found_under_the_box_and_the_box_is_off_it() {
        let plane = SupportPlane::fit(&counter_with_a_box()).expect("no plane found");
        assert!((plane.normal.y + 1.0).abs() < 1e-6, "{:?}", plane.normal);
        assert!(plane.distance(&Point3::new(0.0, 0.3, 0.6)).abs() < 1e-6);
        // The box's top is 5 cm above the counter, on the camera's side.
        assert!((plane.distance(&Point3::new(0.0, 0.25, 0.6)) - 0.05).abs() < 1e-6);
        assert!(!plane.holds(&Point3::new(0.0, 0.25, 0.6)));
    }

    #[test]
    fn scattered_points_have_no_support() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let points: Vec<Point3<f64>> = (0..400)
            .map(|_| {
                Point3::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(-0.2..0.2),
                    rng.random_range(0.4..0.8),
                )
            })
            .collect();
        let normals = (0..400)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    -1.0,
                )
                .try_normalize(1e-9)
            })
            .collect();
        assert!(SupportPlane::fit(&SceneCloud::from_points(points, normals)).is_none());
    }
}
