//! Pinhole camera intrinsics with the OPENCV distortion model (k1, k2, p1, p2), as COLMAP and
//! EPIC-Fields store them.

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

/// Intrinsics of one camera. `distortion` is `[k1, k2, p1, p2]`; all zero is a plain pinhole.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 4],
}

impl Intrinsics {
    /// A distortion-free camera.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: [0.0; 4],
        }
    }

    /// The same camera with the image resized to `width × height` (focal lengths and principal
    /// point scale with the axes).
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            distortion: self.distortion,
        }
    }

    /// Projects a camera-frame point to a pixel. `None` for points at or behind the camera.
    pub fn project(&self, p_cam: &Point3<f64>) -> Option<Point2<f64>> {
        if p_cam.z <= 1e-9 || !p_cam.z.is_finite() {
            return None;
        }
        let (xd, yd) = self.distort(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Lifts a pixel with its depth (the camera-frame z, not the ray length) to a 3-D point.
    pub fn unproject(&self, pixel: &Point2<f64>, depth: f64) -> Point3<f64> {
        let (xn, yn) = self.undistort((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        Point3::new(xn * depth, yn * depth, depth)
    }

    /// Whether a pixel lies inside the image.
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= 0.0
            && pixel.y >= 0.0
            && pixel.x < f64::from(self.width)
            && pixel.y < f64::from(self.height)
    }

    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Inverts [`Self::distort`] by fixed-point iteration, as OpenCV's `undistortPoints` does;
    /// EPIC-Fields distortions are small, so this converges in a few steps.
    fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.distortion == [0.0; 4] {
            return (xd, yd);
        }
        let [k1, k2, p1, p2] = self.distortion;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = (xd - dx) / radial;
            y = (yd - dy) / radial;
        }
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epic_camera() -> Intrinsics {
        Intrinsics {
            width: 456,
            height: 256,
            fx: 250.36462125008464,
            fy: 249.30219441451652,
            cx: 228.0,
            cy: 128.0,
            distortion: [-0.0193, 0.00355, 0.00103, 0.00079],
        }
    }

    #[test]
    fn project_then_unproject_is_identity() {
        let cam = epic_camera();
        for p in [
            Point3::new(0.1, -0.2, 0.7),
            Point3::new(-0.4, 0.3, 1.5),
            Point3::new(0.0, 0.0, 0.3),
        ] {
            let px = cam.project(&p).expect("in front of the camera");
            let back = cam.unproject(&px, p.z);
            assert!((back - p).norm() < 1e-9, "{p} -> {px} -> {back}");
        }
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        assert!(
            epic_camera()
                .project(&Point3::new(0.0, 0.0, -1.0))
                .is_none()
        );
    }

    #[test]
    fn resizing_keeps_the_principal_point_centred() {
        let half = epic_camera().resized(228, 128);
        assert!((half.cx - 114.0).abs() < 1e-12 && (half.cy - 64.0).abs() < 1e-12);
    }
}
