//! The camera's depth image as an organized point cloud with normals and a spatial grid for
//! neighbour queries.

use std::collections::HashMap;
use std::sync::OnceLock;

use nalgebra::{Matrix3, Point2, Point3, SymmetricEigen, U3, Vector3};
use zm_core::camera::Intrinsics;

use super::support::SupportPlane;
use crate::robot::CameraFrame;

/// Points (camera frame) seen by the camera, with unit normals facing the camera where the
/// surface around a point is continuous.
#[derive(Debug, Clone)]
pub struct SceneCloud {
    pub points: Vec<Point3<f64>>,
    /// `None` at depth discontinuities, where no surface normal can be estimated.
    pub normals: Vec<Option<Vector3<f64>>>,
    pub pixels: Vec<[u32; 2]>,
    cell: f64,
    grid: HashMap<[i32; 3], Vec<usize>>,
    /// The support plane, fitted once on first use (the sampler and the approach share it).
    support: OnceLock<Option<SupportPlane>>,
}

/// Two depths belong to one surface when they differ by less than this fraction.
const CONTINUITY: f64 = 0.02;

fn lift(intrinsics: &Intrinsics, x: u32, y: u32, depth: f32) -> Point3<f64> {
    let centre = Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5);
    intrinsics.unproject(&centre, f64::from(depth))
}

impl SceneCloud {
    /// Every `stride`-th pixel with valid depth, optionally only those within `radius` of
    /// `centre` and outside `exclude` (e.g. the gripper itself).
    pub fn from_frame(
        frame: &CameraFrame,
        stride: u32,
        crop: Option<(Point3<f64>, f64)>,
        exclude: &dyn Fn(&Point3<f64>) -> bool,
    ) -> SceneCloud {
        let stride = stride.max(1);
        let depth = &frame.depth;
        let k = &frame.intrinsics;
        let at = |x: i64, y: i64| -> Option<(f32, Point3<f64>)> {
            if x < 0 || y < 0 {
                return None;
            }
            let (x, y) = (x as u32, y as u32);
            depth.get(x, y).map(|z| (z, lift(k, x, y, z)))
        };
        let mut cloud = SceneCloud {
            points: Vec::new(),
            normals: Vec::new(),
            pixels: Vec::new(),
            cell: 0.03,
            grid: HashMap::new(),
            support: OnceLock::new(),
        };
        for y in (0..depth.height).step_by(stride as usize) {
            for x in (0..depth.width).step_by(stride as usize) {
                let Some((z, p)) = at(i64::from(x), i64::from(y)) else {
                    continue;
                };
                if crop.is_some_and(|(c, r)| (p - c).norm() > r) || exclude(&p) {
                    continue;
                }
                let normal = (1..=2)
                    .find_map(|s| organized_normal(&at, i64::from(x), i64::from(y), s, z, &p));
                cloud.push(p, normal, [x, y]);
            }
        }
        cloud
    }

    /// A cloud from explicit points and normals (camera frame).
    pub fn from_points(points: Vec<Point3<f64>>, normals: Vec<Option<Vector3<f64>>>) -> SceneCloud {
        let mut cloud = SceneCloud {
            points: Vec::new(),
            normals: Vec::new(),
            pixels: Vec::new(),
            cell: 0.03,
            grid: HashMap::new(),
            support: OnceLock::new(),
        };
        for (p, n) in points.into_iter().zip(normals) {
            cloud.push(p, n, [0, 0]);
        }
        cloud
    }

    fn key(&self, p: &Point3<f64>) -> [i32; 3] {
        [p.x, p.y, p.z].map(|v| (v / self.cell).floor() as i32)
    }

    fn push(&mut self, p: Point3<f64>, normal: Option<Vector3<f64>>, pixel: [u32; 2]) {
        let key = self.key(&p);
        self.grid.entry(key).or_default().push(self.points.len());
        self.points.push(p);
        self.normals.push(normal);
        self.pixels.push(pixel);
    }

    /// The surface the objects rest on ([`SupportPlane::fit`]), computed on the first call.
    pub fn support(&self) -> Option<SupportPlane> {
        *self.support.get_or_init(|| SupportPlane::fit(self))
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Indices of the points within `radius` of `centre`.
    pub fn within(&self, centre: &Point3<f64>, radius: f64) -> Vec<usize> {
        let reach = (radius / self.cell).ceil() as i32;
        let [cx, cy, cz] = self.key(centre);
        let mut out = Vec::new();
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    let Some(bucket) = self.grid.get(&[cx + dx, cy + dy, cz + dz]) else {
                        continue;
                    };
                    out.extend(
                        bucket
                            .iter()
                            .copied()
                            .filter(|&i| (self.points[i] - centre).norm() <= radius),
                    );
                }
            }
        }
        out
    }
}

/// The mean of `points` and the eigen-decomposition of their scatter matrix: the directions of
/// largest and smallest spread. `None` for fewer than 3 points.
pub fn scatter(points: &[Point3<f64>]) -> Option<(Point3<f64>, SymmetricEigen<f64, U3>)> {
    if points.len() < 3 {
        return None;
    }
    let mean = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    Some((Point3::from(mean), cov.symmetric_eigen()))
}

/// The normal at pixel (x, y) from differences `s` pixels apart to the neighbours on the same
/// surface (central where both sides are, one-sided at an edge); oriented towards the camera.
fn organized_normal(
    at: &dyn Fn(i64, i64) -> Option<(f32, Point3<f64>)>,
    x: i64,
    y: i64,
    s: i64,
    z: f32,
    p: &Point3<f64>,
) -> Option<Vector3<f64>> {
    let same_surface = |n: Option<(f32, Point3<f64>)>| {
        n.filter(|(zn, _)| {
            (f64::from(*zn) - f64::from(z)).abs() <= CONTINUITY * f64::from(z) * s as f64
        })
        .map(|(_, q)| q)
    };
    let tangent = |a: Option<Point3<f64>>, b: Option<Point3<f64>>| match (a, b) {
        (Some(a), Some(b)) => Some(b - a),
        (Some(a), None) => Some(p - a),
        (None, Some(b)) => Some(b - p),
        (None, None) => None,
    };
    let across = tangent(same_surface(at(x - s, y)), same_surface(at(x + s, y)))?;
    let down = tangent(same_surface(at(x, y - s)), same_surface(at(x, y + s)))?;
    let n = across.cross(&down).try_normalize(1e-12)?;
    // Visible surfaces face the camera, which sits at the origin.
    Some(if n.dot(&-p.coords) < 0.0 { -n } else { n })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::DepthImage;
    use image::RgbImage;

    /// A camera looking straight at a wall 1 m away.
    fn wall() -> CameraFrame {
        let (w, h) = (40, 30);
        CameraFrame {
            rgb: RgbImage::new(w, h),
            depth: DepthImage {
                width: w,
                height: h,
                data: vec![1.0; (w * h) as usize],
            },
            intrinsics: Intrinsics::pinhole(w, h, 40.0, 40.0, 20.0, 15.0),
            labels: None,
            time_ns: 0,
        }
    }

    #[test]
    fn a_wall_has_normals_facing_the_camera_and_neighbours_are_found() {
        let cloud = SceneCloud::from_frame(&wall(), 1, None, &|_| false);
        assert_eq!(cloud.len(), 1200);
        // One-sided differences give normals up to the image border.
        let with_normal = cloud.normals.iter().flatten().count();
        assert_eq!(with_normal, 1200);
        for n in cloud.normals.iter().flatten() {
            assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
        }
        let near = cloud.within(&Point3::new(0.0, 0.0, 1.0), 0.05);
        assert!(
            near.iter()
                .all(|&i| (cloud.points[i] - Point3::new(0.0, 0.0, 1.0)).norm() <= 0.05)
        );
        // Pixels are 2.5 cm apart at 1 m: a 5 cm ball holds about π·2² ≈ 12 of them.
        assert!((9..=16).contains(&near.len()), "{}", near.len());
    }
}
