//! Affordances: where to make contact, as a pixel, for a task text; and the lift of that pixel
//! to a 3-D point with the depth image.
//!
//! Two sources:
//! - [`VrbJsonAffordance`] reads what VRB (or any affordance model run offline) wrote:
//!
//!   ```json
//!   { "image_size": [456, 256],
//!     "crop": [x0, y0, x1, y1],
//!     "contact_points": [[u, v], ...],
//!     "post_contact": [[u, v], ...] }
//!   ```
//!   `contact_points` are pixels of an image of `image_size`, or, when `crop` is given, fractions
//!   (0..1) of that crop box, as VRB reports them relative to the object crop. The contact pixel
//!   is their mean, scaled to the camera's image size. `crop` and `post_contact` are optional.
//! - [`HandleLabelAffordance`] is the model-free heuristic of the simulator. Among the pixels the
//!   renderer labelled as some handle, it takes each handle's pixels as one region and picks the
//!   region whose centroid lies nearest the image centre (the camera is aimed at the task's
//!   part, as a person would frame it); the contact pixel is that region's pixel nearest its
//!   centroid. It does not know which part is the task's: when the camera centres another
//!   handle, it picks the wrong one. In an object skill's scene the renderer labels the held
//!   object's graspable part (a knife's handle, a cup's body, a bag's top band) as what an
//!   affordance model finds for the task's noun, and the heuristic takes that region first.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Point2, Point3};
use serde::Deserialize;
use zm_world::scene::labels::{self, LabelKind};

use crate::robot::CameraFrame;

#[derive(Debug, thiserror::Error)]
pub enum AffordanceError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a VRB affordance file: {source}")]
    Parse {
        file: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("{file}: field '{field}': {message}")]
    Invalid {
        file: String,
        field: &'static str,
        message: String,
    },
    #[error("no contact found: {0}")]
    NotFound(String),
    #[error("contact pixel ({0:.1}, {1:.1}) has no valid depth nearby")]
    NoDepth(f64, f64),
}

/// Gives the pixel to make contact at.
pub trait Affordance {
    fn name(&self) -> &str;
    fn contact_pixel(
        &self,
        frame: &CameraFrame,
        task: &str,
    ) -> Result<Point2<f64>, AffordanceError>;
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct VrbFile {
    image_size: [u32; 2],
    #[serde(default)]
    crop: Option<[f64; 4]>,
    contact_points: Vec<[f64; 2]>,
    #[serde(default)]
    post_contact: Vec<[f64; 2]>,
    #[serde(default)]
    #[allow(dead_code)]
    task: Option<String>,
}

/// VRB's output, read from a JSON file (format in the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct VrbJsonAffordance {
    /// The contact in pixels of an image of `image_size`.
    pub contact: Point2<f64>,
    pub image_size: [u32; 2],
    /// Post-contact waypoints, same pixels.
    pub post_contact: Vec<Point2<f64>>,
}

impl VrbJsonAffordance {
    pub fn from_file(path: &Path) -> Result<Self, AffordanceError> {
        let (file, text) = crate::read_text(path)
            .map_err(|(file, source)| AffordanceError::Io { file, source })?;
        Self::from_json_str(&text, &file)
    }

    pub fn from_json_str(text: &str, file: &str) -> Result<Self, AffordanceError> {
        let spec: VrbFile =
            serde_json::from_str(text).map_err(|source| AffordanceError::Parse {
                file: file.to_string(),
                source,
            })?;
        let invalid = |field: &'static str, message: &str| AffordanceError::Invalid {
            file: file.to_string(),
            field,
            message: message.to_string(),
        };
        if spec.image_size[0] == 0 || spec.image_size[1] == 0 {
            return Err(invalid("image_size", "must be positive"));
        }
        if spec.contact_points.is_empty() {
            return Err(invalid("contact_points", "is empty"));
        }
        let all = spec
            .contact_points
            .iter()
            .chain(&spec.post_contact)
            .flatten();
        if !all.clone().all(|v| v.is_finite()) {
            return Err(invalid("contact_points", "non-finite value"));
        }
        let to_pixel = |p: &[f64; 2]| match spec.crop {
            Some([x0, y0, x1, y1]) => Point2::new(x0 + p[0] * (x1 - x0), y0 + p[1] * (y1 - y0)),
            None => Point2::new(p[0], p[1]),
        };
        if let Some(crop) = spec.crop
            && (!crop.iter().all(|v| v.is_finite()) || crop[2] <= crop[0] || crop[3] <= crop[1])
        {
            return Err(invalid(
                "crop",
                "must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0",
            ));
        }
        let n = spec.contact_points.len() as f64;
        let sum = spec
            .contact_points
            .iter()
            .map(to_pixel)
            .fold(nalgebra::Vector2::zeros(), |acc, p| acc + p.coords);
        let contact = Point2::from(sum / n);
        let post_contact: Vec<Point2<f64>> = spec.post_contact.iter().map(to_pixel).collect();
        // Finite fractions of a finite crop can still overflow to an infinite pixel.
        if !contact.coords.iter().all(|v| v.is_finite()) {
            return Err(invalid("contact_points", "maps to a non-finite pixel"));
        }
        if !post_contact
            .iter()
            .flat_map(|p| p.coords.iter())
            .all(|v| v.is_finite())
        {
            return Err(invalid("post_contact", "maps to a non-finite pixel"));
        }
        Ok(Self {
            contact,
            image_size: spec.image_size,
            post_contact,
        })
    }
}

impl Affordance for VrbJsonAffordance {
    fn name(&self) -> &str {
        "vrb-json"
    }

    fn contact_pixel(
        &self,
        frame: &CameraFrame,
        _task: &str,
    ) -> Result<Point2<f64>, AffordanceError> {
        let sx = f64::from(frame.intrinsics.width) / f64::from(self.image_size[0]);
        let sy = f64::from(frame.intrinsics.height) / f64::from(self.image_size[1]);
        let p = Point2::new(self.contact.x * sx, self.contact.y * sy);
        if frame.intrinsics.contains(&p) {
            Ok(p)
        } else {
            Err(AffordanceError::NotFound(format!(
                "VRB contact ({:.1}, {:.1}) lies outside the image",
                p.x, p.y
            )))
        }
    }
}

/// The simulator's model-free heuristic (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HandleLabelAffordance;

impl Affordance for HandleLabelAffordance {
    fn name(&self) -> &str {
        "handle-label"
    }

    fn contact_pixel(
        &self,
        frame: &CameraFrame,
        _task: &str,
    ) -> Result<Point2<f64>, AffordanceError> {
        let labels = frame.labels.as_ref().ok_or_else(|| {
            AffordanceError::NotFound("this camera has no label map (sim only)".into())
        })?;
        let mut regions: BTreeMap<u16, Vec<[u32; 2]>> = BTreeMap::new();
        let mut graspable: Vec<[u32; 2]> = Vec::new();
        for y in 0..labels.height() {
            for x in 0..labels.width() {
                let label = labels.get(x, y).unwrap_or(0);
                match labels::decode(label) {
                    LabelKind::Handle(_) => regions.entry(label).or_default().push([x, y]),
                    LabelKind::Graspable => graspable.push([x, y]),
                    _ => {}
                }
            }
        }
        if graspable.len() >= 3 {
            regions = BTreeMap::from([(labels::GRASPABLE, graspable)]);
        }
        let centre = Point2::new(
            f64::from(labels.width()) / 2.0,
            f64::from(labels.height()) / 2.0,
        );
        let centroid = |pixels: &[[u32; 2]]| {
            let n = pixels.len() as f64;
            let (sx, sy) = pixels.iter().fold((0.0, 0.0), |(a, b), p| {
                (a + f64::from(p[0]) + 0.5, b + f64::from(p[1]) + 0.5)
            });
            Point2::new(sx / n, sy / n)
        };
        let best = regions
            .values()
            .filter(|pixels| pixels.len() >= 3)
            .map(|pixels| (centroid(pixels), pixels))
            .min_by(|a, b| (a.0 - centre).norm().total_cmp(&(b.0 - centre).norm()))
            .ok_or_else(|| AffordanceError::NotFound("no handle in view".into()))?;
        let (c, pixels) = best;
        let nearest = pixels
            .iter()
            .map(|p| Point2::new(f64::from(p[0]) + 0.5, f64::from(p[1]) + 0.5))
            .min_by(|a, b| (a - c).norm().total_cmp(&(b - c).norm()))
            .unwrap_or(c);
        Ok(nearest)
    }
}

/// Lifts a pixel to a camera-frame point with its own depth, or, where it has none, the median
/// valid depth in a window of `2·radius + 1` pixels around it. (A window median alone would
/// put a contact on a thin handle onto the surface behind it.)
pub fn lift_pixel(
    frame: &CameraFrame,
    pixel: &Point2<f64>,
    radius: u32,
) -> Result<Point3<f64>, AffordanceError> {
    let (px, py) = (pixel.x.floor() as i64, pixel.y.floor() as i64);
    if px >= 0
        && py >= 0
        && let Some(z) = frame.depth.get(px as u32, py as u32)
    {
        return Ok(frame.intrinsics.unproject(pixel, f64::from(z)));
    }
    let r = i64::from(radius);
    let mut depths: Vec<f32> = Vec::new();
    for y in (py - r)..=(py + r) {
        for x in (px - r)..=(px + r) {
            if x >= 0
                && y >= 0
                && let Some(z) = frame.depth.get(x as u32, y as u32)
            {
                depths.push(z);
            }
        }
    }
    if depths.is_empty() {
        return Err(AffordanceError::NoDepth(pixel.x, pixel.y));
    }
    depths.sort_by(f32::total_cmp);
    let z = f64::from(depths[depths.len() / 2]);
    Ok(frame.intrinsics.unproject(pixel, z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vrb_points_in_a_crop_map_to_pixels() {
        let text = r#"{"image_size": [200, 100], "crop": [100, 50, 200, 100],
            "contact_points": [[0.4, 0.5], [0.6, 0.5]], "post_contact": [[0.5, 0.0]]}"#;
        let a = VrbJsonAffordance::from_json_str(text, "v.json").unwrap();
        assert!((a.contact - Point2::new(150.0, 75.0)).norm() < 1e-12);
        assert!((a.post_contact[0] - Point2::new(150.0, 50.0)).norm() < 1e-12);
    }

    #[test]
    fn bad_vrb_files_name_the_field() {
        let empty = r#"{"image_size": [10, 10], "contact_points": []}"#;
        let err = VrbJsonAffordance::from_json_str(empty, "v.json")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("contact_points") && err.contains("v.json"),
            "{err}"
        );
        let crop =
            r#"{"image_size": [10, 10], "crop": [5, 5, 1, 1], "contact_points": [[0.5, 0.5]]}"#;
        assert!(VrbJsonAffordance::from_json_str(crop, "v.json").is_err());
    }
}
