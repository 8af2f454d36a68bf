//! The straight approach: pre-grasp → grasp along the approach axis, collision-checked by
//! casting each gripper box (parry shape cast) against a triangle mesh of the depth image.
//!
//! With a support plane (see [`super::support`]), the surface on it is left out of the mesh
//! and the plane itself is the obstacle: the fingers may touch it, as the grasp sampler lets
//! them, but not reach more than [`SUPPORT_TOLERANCE`] through it.

use nalgebra::{Point2, Point3};
use parry3d_f64::query::{ShapeCastOptions, cast_shapes};
use parry3d_f64::shape::TriMesh;
use zm_core::pose::Pose;

use super::GraspCandidate;
use super::support::{SUPPORT_TOLERANCE, SupportPlane};
use crate::gripper::GripperGeometry;
use crate::robot::CameraFrame;

/// Two neighbouring depths are one surface when within this fraction of each other; triangles
/// across larger jumps are left out so occlusion boundaries do not become walls.
const CONTINUITY: f64 = 0.02;

/// The observed surfaces as a mesh, camera frame.
pub struct SceneCollider {
    /// `None` when every surface seen lies on the support.
    mesh: Option<TriMesh>,
    support: Option<SupportPlane>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApproachError {
    #[error(
        "the {segment} path hits the scene with the gripper's {part} at {fraction:.2} of the way"
    )]
    Collision {
        segment: &'static str,
        part: &'static str,
        fraction: f64,
    },
    #[error("the depth image has no surface to check against")]
    EmptyScene,
}

/// The approach of one grasp (camera frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachPlan {
    pub pre_grasp: Pose,
    pub grasp: Pose,
    pub width: f64,
}

impl SceneCollider {
    /// A mesh over every `stride`-th pixel, without the pixels `exclude` accepts (the gripper's
    /// own image) and, given a `support` plane, without the surface on it.
    pub fn from_frame(
        frame: &CameraFrame,
        stride: u32,
        exclude: &dyn Fn(&Point3<f64>) -> bool,
        support: Option<SupportPlane>,
    ) -> Result<SceneCollider, ApproachError> {
        let s = stride.max(1);
        let (w, h) = (
            frame.depth.width.div_ceil(s),
            frame.depth.height.div_ceil(s),
        );
        let mut index = vec![u32::MAX; (w * h) as usize];
        let mut depth = vec![0.0f64; (w * h) as usize];
        let mut vertices = Vec::new();
        for gy in 0..h {
            for gx in 0..w {
                let (x, y) = (gx * s, gy * s);
                let Some(z) = frame.depth.get(x, y) else {
                    continue;
                };
                let centre = Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5);
                let p = frame.intrinsics.unproject(&centre, f64::from(z));
                if exclude(&p) || support.is_some_and(|plane| plane.holds(&p)) {
                    continue;
                }
                let k = (gy * w + gx) as usize;
                index[k] = vertices.len() as u32;
                depth[k] = f64::from(z);
                vertices.push(p);
            }
        }
        let mut triangles = Vec::new();
        let continuous = |ks: [usize; 3]| {
            let zs = ks.map(|k| depth[k]);
            let lo = zs.iter().cloned().fold(f64::MAX, f64::min);
            let hi = zs.iter().cloned().fold(f64::MIN, f64::max);
            ks.iter().all(|&k| index[k] != u32::MAX) && hi - lo <= CONTINUITY * lo
        };
        for gy in 0..h.saturating_sub(1) {
            for gx in 0..w.saturating_sub(1) {
                let k = (gy * w + gx) as usize;
                let (right, down, diag) = (k + 1, k + w as usize, k + w as usize + 1);
                for tri in [[k, down, right], [right, down, diag]] {
                    if continuous(tri) {
                        triangles.push(tri.map(|t| index[t]));
                    }
                }
            }
        }
        let mesh = match (triangles.is_empty(), support) {
            (true, None) => return Err(ApproachError::EmptyScene),
            (true, Some(_)) => None,
            (false, _) => {
                Some(TriMesh::new(vertices, triangles).map_err(|_| ApproachError::EmptyScene)?)
            }
        };
        Ok(SceneCollider { mesh, support })
    }

    /// The first contact (fraction of the way, 0..1) of any gripper box moving in a straight
    /// line, orientation fixed, from `from` to `to` (camera frame), with the gripper open to
    /// `width`; `None` when the path is free.
    pub fn sweep(
        &self,
        gripper: &GripperGeometry,
        width: f64,
        from: &Pose,
        to: &Pose,
    ) -> Option<(&'static str, f64)> {
        let motion = to.translation.vector - from.translation.vector;
        let names = ["finger", "finger", "palm"];
        let options = ShapeCastOptions {
            max_time_of_impact: 1.0,
            stop_at_penetration: true,
            ..ShapeCastOptions::default()
        };
        gripper
            .collision_boxes(width)
            .iter()
            .zip(names)
            .filter_map(|(b, name)| {
                let through = self
                    .support
                    .and_then(|plane| crossing(&plane, b, from, to))
                    .map(|fraction| (name, fraction));
                let start = from * b.t_tcp_box;
                let hit = self.mesh.as_ref().and_then(|mesh| {
                    cast_shapes(
                        &start,
                        &motion,
                        &b.cuboid(),
                        &Pose::identity(),
                        &nalgebra::Vector3::zeros(),
                        mesh,
                        options,
                    )
                    .ok()
                    .flatten()
                    .map(|hit| (name, hit.time_of_impact))
                });
                [hit, through]
                    .into_iter()
                    .flatten()
                    .min_by(|a, b| a.1.total_cmp(&b.1))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Plans and checks the approach to `grasp`: from `start` (the gripper now) to the
    /// pre-grasp `standoff` metres back along the approach, then straight in, the gripper open.
    pub fn plan(
        &self,
        gripper: &GripperGeometry,
        start: &Pose,
        grasp: &GraspCandidate,
        standoff: f64,
    ) -> Result<ApproachPlan, ApproachError> {
        let width = gripper.max_width;
        let pre_grasp = grasp.t_c_tcp * Pose::translation(0.0, 0.0, -standoff);
        let transfer = Pose::from_parts(start.translation, pre_grasp.rotation);
        for (segment, from, to) in [
            ("transfer", &transfer, &pre_grasp),
            ("approach", &pre_grasp, &grasp.t_c_tcp),
        ] {
            if let Some((part, fraction)) = self.sweep(gripper, width, from, to) {
                return Err(ApproachError::Collision {
                    segment,
                    part,
                    fraction,
                });
            }
        }
        Ok(ApproachPlan {
            pre_grasp,
            grasp: grasp.t_c_tcp,
            width,
        })
    }
}

/// Where on the straight move `from` → `to` (fraction 0..1) box `b` first reaches more than
/// [`SUPPORT_TOLERANCE`] through `plane`; `None` when it never does. A corner's distance to the
/// plane changes linearly along a translation, so the ends decide it.
fn crossing(
    plane: &SupportPlane,
    b: &crate::gripper::TcpBox,
    from: &Pose,
    to: &Pose,
) -> Option<f64> {
    let (d0, d1) = (plane.penetration(from, b), plane.penetration(to, b));
    if d0 > SUPPORT_TOLERANCE {
        return Some(0.0);
    }
    (d1 > SUPPORT_TOLERANCE).then(|| {
        // The deepest corner may change along the way; the bound by the ends is conservative.
        ((SUPPORT_TOLERANCE - d0) / (d1 - d0)).clamp(0.0, 1.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::DepthImage;
    use image::RgbImage;
    use zm_core::camera::Intrinsics;

    /// A wall 1 m ahead.
    fn wall() -> CameraFrame {
        let (w, h) = (60, 40);
        CameraFrame {
            rgb: RgbImage::new(w, h),
            depth: DepthImage {
                width: w,
                height: h,
                data: vec![1.0; (w * h) as usize],
            },
            intrinsics: Intrinsics::pinhole(w, h, 50.0, 50.0, 30.0, 20.0),
            labels: None,
            time_ns: 0,
        }
    }

    #[test]
    fn moving_into_a_wall_hits_it_and_stopping_short_does_not() {
        let collider = SceneCollider::from_frame(&wall(), 1, &|_| false, None).unwrap();
        let g = GripperGeometry::default();
        let from = Pose::translation(0.0, 0.0, 0.5);
        let into = Pose::translation(0.0, 0.0, 1.2);
        let (part, fraction) = collider.sweep(&g, g.max_width, &from, &into).expect("hits");
        assert_eq!(part, "finger");
        // The fingertips (tip = +1 cm) reach z = 1 after 0.49 m of 0.7 m.
        assert!((fraction - 0.49 / 0.7).abs() < 0.02, "{fraction}");
        let short = Pose::translation(0.0, 0.0, 0.9);
        assert!(collider.sweep(&g, g.max_width, &from, &short).is_none());
    }

    #[test]
    fn on_a_support_the_fingers_may_touch_it_but_not_pass_through() {
        let support = SupportPlane {
            normal: nalgebra::Unit::new_normalize(nalgebra::Vector3::new(0.0, 0.0, -1.0)),
            offset: -1.0,
        };
        let collider = SceneCollider::from_frame(&wall(), 1, &|_| false, Some(support)).unwrap();
        let g = GripperGeometry::default();
        let from = Pose::translation(0.0, 0.0, 0.5);
        // The fingertips (tip = +1 cm) end 1 mm into the wall: touching.
        let touching = Pose::translation(0.0, 0.0, 0.991);
        assert!(collider.sweep(&g, g.max_width, &from, &touching).is_none());
        let through = Pose::translation(0.0, 0.0, 1.0);
        let (part, fraction) = collider
            .sweep(&g, g.max_width, &from, &through)
            .expect("hits");
        assert_eq!(part, "finger");
        assert!((fraction - 0.492 / 0.5).abs() < 0.01, "{fraction}");
    }
}
