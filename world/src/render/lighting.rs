//! Lambert + ambient lighting, evaluated once per triangle (flat shading).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::texture::Rgb;

/// A light infinitely far away.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DirectionalLight {
    /// The direction the light travels, in the world frame (need not be unit length).
    pub direction: Vector3<f64>,
    pub color: Rgb,
    pub intensity: f32,
}

/// How a scene is lit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Light reaching every surface equally.
    pub ambient: Rgb,
    pub lights: Vec<DirectionalLight>,
    /// A light travelling along the viewing ray (a head-mounted lamp): surfaces facing the camera
    /// brighten, grazing ones darken, which keeps unlit sides readable.
    pub headlight: f32,
    /// The colour of pixels no triangle covers.
    pub background: Rgb,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            ambient: [0.35; 3],
            lights: vec![DirectionalLight {
                direction: Vector3::new(0.3, 0.5, -1.0),
                color: [1.0; 3],
                intensity: 0.55,
            }],
            headlight: 0.2,
            background: [0.55, 0.6, 0.65],
        }
    }
}

impl Lighting {
    /// The factor a surface's albedo is multiplied by, for a unit `normal` facing the viewer and
    /// the unit direction `to_viewer` from the surface to the camera.
    pub fn irradiance(&self, normal: &Vector3<f64>, to_viewer: &Vector3<f64>) -> Rgb {
        let mut total = self.ambient;
        for light in &self.lights {
            let towards_light = -light
                .direction
                .try_normalize(1e-12)
                .unwrap_or_else(Vector3::z);
            let lambert = normal.dot(&towards_light).max(0.0) as f32 * light.intensity;
            for (t, c) in total.iter_mut().zip(light.color) {
                *t += c * lambert;
            }
        }
        let head = self.headlight * normal.dot(to_viewer).abs() as f32;
        total.map(|t| t + head)
    }
}
