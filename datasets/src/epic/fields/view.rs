//! What a registered frame sees: its pose and camera centre, and the sparse points that
//! project inside its image ([`SeenPoint`]).

use nalgebra::{Point2, Point3};

use super::EpicFields;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

/// A sparse point as one registered frame sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeenPoint {
    /// Index into [`EpicFields::points`].
    pub index: usize,
    /// Where it lands in the image, distortion included.
    pub pixel: Point2<f64>,
    /// Its camera-frame z, in SfM units.
    pub depth: f64,
}

/// How far beyond the image edge (as a fraction of the half-size) a point may project, before
/// distortion, and still be considered. The distortion polynomial folds far-away rays back into
/// the image, so points well outside the view must be dropped before it is applied.
const VIEW_MARGIN: f64 = 1.25;

impl EpicFields {
    /// `T_cw` of a registered frame.
    pub fn t_cw(&self, frame: u64) -> Option<&Pose> {
        self.images.get(&frame)
    }

    /// The camera centre of a registered frame in the world frame (`-Rᵀt`).
    pub fn camera_center(&self, frame: u64) -> Option<Point3<f64>> {
        self.t_cw(frame)
            .map(|t_cw| t_cw.inverse() * Point3::origin())
    }

    /// The sparse points in front of a registered frame's camera that project inside its image.
    pub fn points_seen_from(&self, frame: u64) -> Option<Vec<SeenPoint>> {
        let t_cw = self.t_cw(frame)?;
        let view = ViewLimits::of(&self.camera);
        let seen = self.points.iter().enumerate().filter_map(|(index, point)| {
            let p_cam = t_cw * Point3::from(point.xyz);
            if !view.may_contain(&p_cam) {
                return None;
            }
            let pixel = self.camera.project(&p_cam)?;
            self.camera.contains(&pixel).then_some(SeenPoint {
                index,
                pixel,
                depth: p_cam.z,
            })
        });
        Some(seen.collect())
    }

    /// The camera-frame depths of the sparse points a registered frame sees (see
    /// [`Self::points_seen_from`]), in SfM units.
    pub fn depths_seen_from(&self, frame: u64) -> Option<Vec<f64>> {
        self.points_seen_from(frame)
            .map(|seen| seen.iter().map(|p| p.depth).collect())
    }
}

/// The undistorted tangent range a camera can see, widened by [`VIEW_MARGIN`].
struct ViewLimits {
    max_x: f64,
    max_y: f64,
}

impl ViewLimits {
    fn of(camera: &Intrinsics) -> Self {
        let half_w = camera.cx.max(f64::from(camera.width) - camera.cx);
        let half_h = camera.cy.max(f64::from(camera.height) - camera.cy);
        Self {
            max_x: VIEW_MARGIN * half_w / camera.fx,
            max_y: VIEW_MARGIN * half_h / camera.fy,
        }
    }

    fn may_contain(&self, p_cam: &Point3<f64>) -> bool {
        p_cam.z > 0.0
            && (p_cam.x / p_cam.z).abs() <= self.max_x
            && (p_cam.y / p_cam.z).abs() <= self.max_y
    }
}
