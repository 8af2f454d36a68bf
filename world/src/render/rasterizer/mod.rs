//! A z-buffered triangle rasterizer: RGB, camera-z depth and a per-pixel label map from one
//! camera.
//!
//! Conventions: the camera is OpenCV (x right, y down, z forward) and the pixel `(x, y)` covers
//! `[x, x+1) × [y, y+1)`, so its centre is `(x + 0.5, y + 0.5)` — the convention of
//! [`Intrinsics::project`], so that unprojecting a pixel centre with its depth lands on the
//! surface. Lens distortion is applied per *vertex* (triangle interiors are filled linearly in the
//! distorted image): exact for a pinhole camera, a close approximation for the small distortion
//! of EPIC cameras and small triangles, and wrong for vertices far outside the field of view of a
//! strongly distorted lens. Triangles are clipped against a near plane, drawn two-sided, and
//! shaded flat (Lambert per triangle) with textures evaluated per pixel in a deferred pass, so
//! each visible pixel is textured once whatever the overdraw.

use image::{Rgb as Pixel, RgbImage};
use nalgebra::{Point2, Point3, Vector3};

use super::lighting::Lighting;
use super::mesh::{LABEL_BACKGROUND, Material, Mesh, dominant_plane_axes};
use super::texture::Rgb;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

/// A row-major 2-D buffer, one value per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane<T> {
    width: u32,
    height: u32,
    data: Vec<T>,
}

impl<T: Copy> Plane<T> {
    pub fn filled(width: u32, height: u32, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// The value at pixel `(x, y)`; `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<T> {
        (x < self.width && y < self.height).then(|| self.data[self.index(x, y)])
    }

    /// All values, row by row.
    pub fn as_slice(&self) -> &[T] {
        &self.data
    }

    fn index(&self, x: u32, y: u32) -> usize {
        y as usize * self.width as usize + x as usize
    }
}

/// Camera-frame z in metres per pixel; `f32::INFINITY` where nothing was drawn.
pub type DepthMap = Plane<f32>;
/// The [`Material::label`] of the surface seen at each pixel; [`LABEL_BACKGROUND`] where none.
pub type LabelMap = Plane<u16>;

/// One rendered view.
#[derive(Debug, Clone)]
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthMap,
    pub labels: LabelMap,
    /// The camera it was rendered with.
    pub camera: Intrinsics,
}

/// A pixel lifted to 3-D with its depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudPoint {
    pub pixel: [u32; 2],
    /// In the camera frame, metres.
    pub point: Point3<f64>,
    pub rgb: [u8; 3],
    pub label: u16,
}

impl Frame {
    /// The camera-frame point seen at the centre of pixel `(x, y)`; `None` for background or
    /// outside the image.
    pub fn camera_point(&self, x: u32, y: u32) -> Option<Point3<f64>> {
        let z = self.depth.get(x, y)?;
        z.is_finite().then(|| {
            let centre = Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5);
            self.camera.unproject(&centre, f64::from(z))
        })
    }

    /// Every `stride`-th pixel (in x and y) that sees a surface, lifted to the camera frame.
    pub fn point_cloud(&self, stride: u32) -> Vec<CloudPoint> {
        let stride = stride.max(1);
        let mut cloud = Vec::new();
        for y in (0..self.depth.height()).step_by(stride as usize) {
            for x in (0..self.depth.width()).step_by(stride as usize) {
                if let Some(point) = self.camera_point(x, y) {
                    cloud.push(CloudPoint {
                        pixel: [x, y],
                        point,
                        rgb: self.rgb.get_pixel(x, y).0,
                        label: self.labels.get(x, y).unwrap_or(LABEL_BACKGROUND),
                    });
                }
            }
        }
        cloud
    }
}

/// Rasterizer options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Geometry closer than this camera z (metres) is clipped away.
    pub near: f64,
    /// Skip triangles whose winding normal `(b − a) × (c − a)` points away from the camera.
    /// Right for closed, outward-wound meshes (every [`Mesh`] primitive is; quads face the side
    /// their corners turn counter-clockwise around) and about twice as fast; turn it off for
    /// open meshes seen from both sides.
    pub cull_back_faces: bool,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            near: 0.01,
            cull_back_faces: true,
        }
    }
}

/// Renders `meshes` (all in the world frame) seen by a camera with intrinsics `camera` at pose
/// `t_cw` (world → camera).
pub fn render(meshes: &[&Mesh], lighting: &Lighting, camera: &Intrinsics, t_cw: &Pose) -> Frame {
    render_with(meshes, lighting, camera, t_cw, &RenderSettings::default())
}

/// [`render`] with explicit settings.
pub fn render_with(
    meshes: &[&Mesh],
    lighting: &Lighting,
    camera: &Intrinsics,
    t_cw: &Pose,
    settings: &RenderSettings,
) -> Frame {
    let camera_centre = t_cw.inverse() * Point3::origin();
    let mut screen = Vec::new();
    for mesh in meshes {
        for t in 0..mesh.triangles.len() {
            set_up_triangle(
                mesh,
                t,
                lighting,
                camera,
                t_cw,
                &camera_centre,
                settings,
                &mut screen,
            );
        }
    }
    let (width, height) = (camera.width, camera.height);
    let mut inv_depth = Plane::filled(width, height, 0.0f32);
    let mut owner = Plane::filled(width, height, u32::MAX);
    for (k, tri) in screen.iter().enumerate() {
        rasterize(tri, k as u32, &mut inv_depth, &mut owner);
    }
    let depth = DepthMap {
        width,
        height,
        data: inv_depth
            .data
            .iter()
            .map(|&iz| if iz > 0.0 { 1.0 / iz } else { f32::INFINITY })
            .collect(),
    };
    let (rgb, labels) = shade(&screen, &owner, &depth, lighting);
    Frame {
        rgb,
        depth,
        labels,
        camera: *camera,
    }
}

/// An affine function of the pixel position, `a·x + b·y + c`.
#[derive(Clone, Copy)]
struct Affine([f64; 3]);

impl Affine {
    fn at(&self, x: f64, y: f64) -> f64 {
        self.0[0] * x + self.0[1] * y + self.0[2]
    }

    /// The affine function taking `values[i]` at vertex `i`, given the barycentric functions.
    fn interpolating(barycentric: &[Affine; 3], values: [f64; 3]) -> Affine {
        let mut out = [0.0; 3];
        for (b, v) in barycentric.iter().zip(values) {
            for (o, coefficient) in out.iter_mut().zip(b.0) {
                *o += coefficient * v;
            }
        }
        Affine(out)
    }
}

/// A clipped, projected triangle ready to fill. Every per-pixel quantity is an affine function
/// of the pixel position: the barycentric weights (for the inside test), 1/z, and the texture
/// coordinates divided by z (perspective-correct interpolation).
struct ScreenTriangle {
    barycentric: [Affine; 3],
    inv_z: Affine,
    u_over_z: Affine,
    v_over_z: Affine,
    min: [f64; 2],
    max: [f64; 2],
    material: Material,
    irradiance: Rgb,
}

#[derive(Clone, Copy)]
struct ClipVertex {
    p: Point3<f64>,
    tex: Point3<f32>,
}

#[allow(clippy::too_many_arguments)]
fn set_up_triangle(
    mesh: &Mesh,
    t: usize,
    lighting: &Lighting,
    camera: &Intrinsics,
    t_cw: &Pose,
    camera_centre: &Point3<f64>,
    settings: &RenderSettings,
    out: &mut Vec<ScreenTriangle>,
) {
    let triangle = &mesh.triangles[t];
    let ids = triangle.indices.map(|i| i as usize);
    if ids
        .iter()
        .any(|&i| i >= mesh.positions.len() || i >= mesh.tex_coords.len())
    {
        return;
    }
    let world = ids.map(|i| mesh.positions[i]);
    let Some(mut normal) = (world[1] - world[0])
        .cross(&(world[2] - world[0]))
        .try_normalize(1e-15)
    else {
        return;
    };
    if settings.cull_back_faces && normal.dot(&(camera_centre - world[0])) < 0.0 {
        return;
    }
    let centroid = Point3::from((world[0].coords + world[1].coords + world[2].coords) / 3.0);
    let to_viewer = (camera_centre - centroid)
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::z);
    if normal.dot(&to_viewer) < 0.0 {
        normal = -normal;
    }
    let irradiance = lighting.irradiance(&normal, &to_viewer);
    let tex = ids.map(|i| mesh.tex_coords[i]);
    let (axis_u, axis_v) = dominant_plane_axes(&(tex[1] - tex[0]).cross(&(tex[2] - tex[0])));
    let vertices = [0, 1, 2].map(|k| ClipVertex {
        p: t_cw * world[k],
        tex: tex[k],
    });
    let polygon = clip_near(&vertices, settings.near);
    for k in 1..polygon.len().saturating_sub(1) {
        let corners = [polygon[0], polygon[k], polygon[k + 1]];
        if let Some(screen) = project_triangle(
            &corners,
            camera,
            axis_u,
            axis_v,
            triangle.material,
            irradiance,
        ) {
            out.push(screen);
        }
    }
}

/// Sutherland–Hodgman against the plane `z = near`: 0, 3 or 4 vertices.
fn clip_near(vertices: &[ClipVertex; 3], near: f64) -> Vec<ClipVertex> {
    let mut out = Vec::with_capacity(4);
    for k in 0..3 {
        let (a, b) = (vertices[k], vertices[(k + 1) % 3]);
        let (a_in, b_in) = (a.p.z >= near, b.p.z >= near);
        if a_in {
            out.push(a);
        }
        if a_in != b_in {
            let s = (near - a.p.z) / (b.p.z - a.p.z);
            out.push(ClipVertex {
                p: a.p + (b.p - a.p) * s,
                tex: a.tex + (b.tex - a.tex) * s as f32,
            });
        }
    }
    out
}

fn project_triangle(
    corners: &[ClipVertex; 3],
    camera: &Intrinsics,
    axis_u: usize,
    axis_v: usize,
    material: Material,
    irradiance: Rgb,
) -> Option<ScreenTriangle> {
    let mut s = [[0.0f64; 2]; 3];
    for (k, c) in corners.iter().enumerate() {
        let px = camera.project(&c.p)?;
        if !px.x.is_finite() || !px.y.is_finite() {
            return None;
        }
        s[k] = [px.x, px.y];
    }
    let area =
        (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[1][1] - s[0][1]) * (s[2][0] - s[0][0]);
    if area.abs() < 1e-12 {
        return None;
    }
    // w_i is the signed area of the sub-triangle opposite vertex i, over the whole area.
    let barycentric = [0, 1, 2].map(|i| {
        let (a, b) = (s[(i + 1) % 3], s[(i + 2) % 3]);
        Affine([
            -(b[1] - a[1]) / area,
            (b[0] - a[0]) / area,
            ((b[1] - a[1]) * a[0] - (b[0] - a[0]) * a[1]) / area,
        ])
    });
    let inv_z = corners.map(|c| 1.0 / c.p.z);
    let tex = |axis: usize| [0, 1, 2].map(|k| f64::from(corners[k].tex[axis]) * inv_z[k]);
    Some(ScreenTriangle {
        inv_z: Affine::interpolating(&barycentric, inv_z),
        u_over_z: Affine::interpolating(&barycentric, tex(axis_u)),
        v_over_z: Affine::interpolating(&barycentric, tex(axis_v)),
        barycentric,
        min: [
            s[0][0].min(s[1][0]).min(s[2][0]),
            s[0][1].min(s[1][1]).min(s[2][1]),
        ],
        max: [
            s[0][0].max(s[1][0]).max(s[2][0]),
            s[0][1].max(s[1][1]).max(s[2][1]),
        ],
        material,
        irradiance,
    })
}

/// Pixel-index range whose centres `i + 0.5` fall within `[lo, hi]`, clamped to `0..size`.
fn pixel_span(lo: f64, hi: f64, size: u32) -> Option<(u32, u32)> {
    let first = (lo - 0.5).ceil().max(0.0);
    let last = (hi - 0.5).floor().min(f64::from(size) - 1.0);
    (first <= last).then_some((first as u32, last as u32))
}

/// Allows pixel centres exactly on a shared edge into both triangles, so meshes have no cracks.
const EDGE_TOLERANCE: f64 = -1e-9;

/// The x range (pixel centres) of row `py` where every barycentric weight is ≥ the tolerance,
/// within `[lo, hi]`; `None` when the row misses the triangle.
fn row_span(tri: &ScreenTriangle, py: f64, mut lo: f64, mut hi: f64) -> Option<(f64, f64)> {
    for b in &tri.barycentric {
        let [a, slope_y, c] = b.0;
        let offset = slope_y * py + c - EDGE_TOLERANCE;
        if a > 1e-12 {
            lo = lo.max(-offset / a);
        } else if a < -1e-12 {
            hi = hi.min(-offset / a);
        } else if offset < 0.0 {
            return None;
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Fills the inverse-depth buffer (larger = nearer, 0 = empty) and the owner of each pixel.
fn rasterize(tri: &ScreenTriangle, id: u32, inv_depth: &mut Plane<f32>, owner: &mut Plane<u32>) {
    let Some((x0, x1)) = pixel_span(tri.min[0], tri.max[0], inv_depth.width) else {
        return;
    };
    let Some((y0, y1)) = pixel_span(tri.min[1], tri.max[1], inv_depth.height) else {
        return;
    };
    let width = inv_depth.width as usize;
    let [iz_x, iz_y, iz_c] = tri.inv_z.0;
    for y in y0..=y1 {
        let py = f64::from(y) + 0.5;
        let Some((lo, hi)) = row_span(tri, py, f64::from(x0) + 0.5, f64::from(x1) + 0.5) else {
            continue;
        };
        // The span's pixel indices, widened by one on each side against rounding; the inside
        // test below decides.
        let first = ((lo - 0.5).ceil() as i64 - 1).max(i64::from(x0)) as u32;
        let last = ((hi - 0.5).floor() as i64 + 1).min(i64::from(x1)) as u32;
        let row = y as usize * width;
        let px = f64::from(first) + 0.5;
        // Step the affine functions along the row by adding their x slopes.
        let mut w = tri.barycentric.map(|b| b.at(px, py));
        let step = tri.barycentric.map(|b| b.0[0]);
        let mut iz = iz_x * px + iz_y * py + iz_c;
        for x in first..=last {
            if w[0] >= EDGE_TOLERANCE && w[1] >= EDGE_TOLERANCE && w[2] >= EDGE_TOLERANCE {
                let index = row + x as usize;
                let nearness = iz as f32;
                if nearness > inv_depth.data[index] {
                    inv_depth.data[index] = nearness;
                    owner.data[index] = id;
                }
            }
            for (wi, si) in w.iter_mut().zip(step) {
                *wi += si;
            }
            iz += iz_x;
        }
    }
}

/// The deferred pass: textures and lighting for each pixel's visible triangle (`depth` is its z,
/// which saves recomputing the perspective divide).
fn shade(
    screen: &[ScreenTriangle],
    owner: &Plane<u32>,
    depth: &DepthMap,
    lighting: &Lighting,
) -> (RgbImage, LabelMap) {
    let (width, height) = (owner.width, owner.height);
    let background = to_pixel(lighting.background);
    let mut rgb = RgbImage::from_pixel(width, height, background);
    let mut labels = LabelMap::filled(width, height, LABEL_BACKGROUND);
    let w = width as usize;
    let buffer: &mut [u8] = &mut rgb;
    for (y, row) in buffer.chunks_exact_mut(3 * w).enumerate() {
        let py = y as f64 + 0.5;
        for (x, pixel) in row.chunks_exact_mut(3).enumerate() {
            let index = y * w + x;
            let Some(tri) = screen.get(owner.data[index] as usize) else {
                continue;
            };
            let px = x as f64 + 0.5;
            let z = f64::from(depth.data[index]);
            let u = (tri.u_over_z.at(px, py) * z) as f32;
            let v = (tri.v_over_z.at(px, py) * z) as f32;
            let albedo = tri.material.texture.shade(tri.material.color, u, v);
            let lit = [0, 1, 2].map(|k| albedo[k] * tri.irradiance[k]);
            pixel.copy_from_slice(&to_pixel(lit).0);
            labels.data[index] = tri.material.label;
        }
    }
    (rgb, labels)
}

#[inline]
fn to_pixel(c: Rgb) -> Pixel<u8> {
    // `as u8` saturates (and maps NaN to 0), so no explicit clamp is needed.
    Pixel(c.map(|v| (v * 255.0 + 0.5) as u8))
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod timing;
