//! The predicted wrist trajectory drawn on the current frame, as in the paper's Fig. 4: the path
//! from the current wrist through every predicted step, coloured by time (dark → bright), and
//! at every step the wrist orientation as RGB arrows for its x, y, z axes, projected with the
//! camera intrinsics (OPENCV distortion included).

use std::path::Path;

use image::{Rgb, RgbImage};
use nalgebra::{Point3, Vector3};
use serde::Deserialize;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

use crate::draw::{self, Px};
use crate::error::InferError;

/// Sizes of the drawing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OverlayStyle {
    /// Length of the orientation arrows, metres.
    pub axis_length_m: f64,
    /// Path width, pixels.
    pub path_width: f64,
    /// Arrow width, pixels.
    pub axis_width: f64,
}

impl OverlayStyle {
    /// Defaults scaled to the image: 3 cm arrows, a path about 1 % of the image height wide.
    pub fn for_image(img: &RgbImage) -> Self {
        let scale = (f64::from(img.height()) / 256.0).max(0.5);
        Self {
            axis_length_m: 0.03,
            path_width: 2.5 * scale,
            axis_width: 1.5 * scale,
        }
    }
}

/// Colours of the x, y, z arrows.
const AXIS_COLORS: [Rgb<u8>; 3] = [Rgb([230, 25, 25]), Rgb([25, 200, 25]), Rgb([40, 90, 255])];

/// The default camera when none is given: pinhole with `f = 0.55 · width` (about the
/// EPIC-Fields cameras at 456 × 256, f ≈ 250) and the principal point at the centre.
pub fn default_intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = 0.55 * f64::from(width);
    Intrinsics::pinhole(
        width,
        height,
        f,
        f,
        f64::from(width) / 2.0,
        f64::from(height) / 2.0,
    )
}

/// `image` with `current` and the chunk's `poses` (all in its camera frame) drawn on it.
/// `intrinsics` are rescaled when they were given for another image size.
pub fn draw_trajectory(
    image: &RgbImage,
    intrinsics: &Intrinsics,
    current: &Pose,
    poses: &[Pose],
    style: &OverlayStyle,
) -> RgbImage {
    let mut img = image.clone();
    let camera = if (intrinsics.width, intrinsics.height) == img.dimensions() {
        *intrinsics
    } else {
        intrinsics.resized(img.width(), img.height())
    };
    let project = |p: &Point3<f64>| camera.project(p).map(|q| (q.x, q.y));
    let path: Vec<&Pose> = std::iter::once(current).chain(poses).collect();
    let n = (path.len() - 1).max(1) as f64;
    // Orientation arrows first, so the path stays visible on top of them.
    for pose in &path {
        draw_axes(&mut img, &project, pose, style);
    }
    for (k, pair) in path.windows(2).enumerate() {
        let a = project(&pair[0].translation.vector.into());
        let b = project(&pair[1].translation.vector.into());
        if let (Some(a), Some(b)) = (a, b) {
            let color = draw::time_color((k as f64 + 0.5) / n);
            draw::line(&mut img, a, b, style.path_width + 2.0, Rgb([255, 255, 255]));
            draw::line(&mut img, a, b, style.path_width, color);
        }
    }
    for (k, pose) in path.iter().enumerate() {
        if let Some(c) = project(&pose.translation.vector.into()) {
            let radius = if k == 0 { 1.6 } else { 1.0 } * style.path_width;
            draw::disc(&mut img, c, radius + 1.0, Rgb([255, 255, 255]));
            draw::disc(&mut img, c, radius, draw::time_color(k as f64 / n));
        }
    }
    draw_colour_bar(&mut img);
    img
}

fn draw_axes(
    img: &mut RgbImage,
    project: &impl Fn(&Point3<f64>) -> Option<Px>,
    pose: &Pose,
    style: &OverlayStyle,
) {
    let origin: Point3<f64> = pose.translation.vector.into();
    let Some(o) = project(&origin) else {
        return;
    };
    for (axis, color) in AXIS_COLORS.iter().enumerate() {
        let mut e = Vector3::zeros();
        e[axis] = style.axis_length_m;
        if let Some(tip) = project(&(origin + pose.rotation * e)) {
            let head = 2.5 * style.axis_width + 2.0;
            draw::arrow(img, o, tip, style.axis_width, head, *color);
        }
    }
}

/// The time scale: a strip in the bottom-left corner, early on the left.
fn draw_colour_bar(img: &mut RgbImage) {
    let (w, h) = img.dimensions();
    let (bar_w, bar_h) = ((w / 5).max(10), (h / 40).max(3));
    let (x0, y0) = (6.min(w.saturating_sub(bar_w)), h.saturating_sub(bar_h + 6));
    for x in 0..bar_w {
        let c = draw::time_color(f64::from(x) / f64::from(bar_w.max(2) - 1));
        for y in 0..bar_h {
            if x0 + x < w && y0 + y < h {
                img.put_pixel(x0 + x, y0 + y, c);
            }
        }
    }
}

/// COLMAP-style camera JSON as the fixtures hold it:
/// `{"camera": {"model": "OPENCV" | "PINHOLE" | "SIMPLE_PINHOLE", "width", "height", "params"}}`.
#[derive(Deserialize)]
struct CameraFile {
    camera: CameraEntry,
}

#[derive(Deserialize)]
struct CameraEntry {
    model: String,
    width: u32,
    height: u32,
    params: Vec<f64>,
}

/// Read the intrinsics of a camera JSON file.
pub fn read_camera_json(path: &Path) -> Result<Intrinsics, InferError> {
    let text = std::fs::read_to_string(path).map_err(InferError::io(path))?;
    let bad = |why: String| InferError::Usage(format!("{}: {why}", path.display()));
    let file: CameraFile = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let c = file.camera;
    let p = &c.params;
    let mut k = match (c.model.as_str(), p.len()) {
        ("OPENCV", 8) | ("PINHOLE", 4) => {
            Intrinsics::pinhole(c.width, c.height, p[0], p[1], p[2], p[3])
        }
        ("SIMPLE_PINHOLE", 3) => Intrinsics::pinhole(c.width, c.height, p[0], p[0], p[1], p[2]),
        (model, n) => {
            return Err(bad(format!(
                "camera model {model} with {n} params is not supported"
            )));
        }
    };
    if c.model == "OPENCV" {
        k.distortion = [p[4], p[5], p[6], p[7]];
    }
    if !(k.fx > 0.0 && k.fy > 0.0 && c.width > 0 && c.height > 0) {
        return Err(bad("non-positive focal length or size".into()));
    }
    Ok(k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn draws_where_the_poses_project() {
        let img = RgbImage::from_pixel(200, 100, Rgb([0, 0, 0]));
        let k = Intrinsics::pinhole(200, 100, 100.0, 100.0, 100.0, 50.0);
        let at =
            |x: f64| Pose::from_parts(Translation3::new(x, 0.0, 1.0), UnitQuaternion::identity());
        let poses: Vec<Pose> = (1..=5).map(|i| at(0.1 * f64::from(i))).collect();
        let out = draw_trajectory(&img, &k, &at(0.0), &poses, &OverlayStyle::for_image(&img));
        // The path runs along y = 50 from x = 100 to x = 150.
        assert_ne!(out.get_pixel(125, 50).0, [0, 0, 0]);
        // The last step's x axis (red) points right from (150, 50): 3 cm at 1 m = 3 px.
        assert!(out.get_pixel(152, 50).0[0] > 100);
        // Far from the drawing nothing changed.
        assert_eq!(out.get_pixel(10, 10).0, [0, 0, 0]);
        // Behind the camera: skipped, no panic.
        let behind = vec![Pose::from_parts(
            Translation3::new(0.0, 0.0, -1.0),
            UnitQuaternion::identity(),
        )];
        let _ = draw_trajectory(&img, &k, &at(0.0), &behind, &OverlayStyle::for_image(&img));
    }

    #[test]
    fn reads_the_fixture_camera() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared");
        let path = root.join("fixtures/zeromimic_examples/open_drawer/1/camera.json");
        if !path.exists() {
            zm_test_support::skip("overlay reads the fixture camera", "../shared not found");
            return;
        }
        let k = read_camera_json(&path).unwrap();
        assert_eq!((k.width, k.height), (456, 256));
        assert!((k.fx - 250.36).abs() < 0.01 && k.distortion[0] < 0.0);
    }
}
