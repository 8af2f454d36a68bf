//! A small software renderer: triangle meshes with procedural textures, Lambert + ambient
//! lighting, and a z-buffered rasterizer giving RGB, metric depth and per-pixel labels from an
//! [`Intrinsics`](zm_core::camera::Intrinsics) camera at a `T_cw` pose.
//!
//! Shared by the synthetic human-video generator and the robot simulator. It renders one frame on
//! one thread; parallelize across frames.

pub mod camera_effects;
pub mod lighting;
pub mod mesh;
pub mod rasterizer;
pub mod texture;

pub use camera_effects::camera_effects;
pub use lighting::{DirectionalLight, Lighting};
pub use mesh::{LABEL_BACKGROUND, Material, Mesh, SurfaceSample, Triangle};
pub use rasterizer::{
    CloudPoint, DepthMap, Frame, LabelMap, Plane, RenderSettings, render, render_with,
};
pub use texture::{Rgb, Texture};
