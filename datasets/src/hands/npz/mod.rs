//! HaMeR's own per-frame output, saved as an `.npz` with its key names (one row per detection):
//!
//! | key | shape | meaning |
//! |---|---|---|
//! | `pred_keypoints_3d` | (N, 21, 3) | joints relative to the hand, OpenPose order |
//! | `pred_cam_t_full` | (N, 3) | hand translation in the camera of the full image |
//! | `global_orient` | (N, 1, 3, 3) or (N, 3, 3) | hand rotation |
//! | `is_right` | (N,) | 1 right, 0 left |
//! | `confidence` or `scores` | (N,), optional | detector confidence |
//! | `contact` | (N,), optional | 100DOH contact state −1..=4 |
//!
//! Any float, integer or bool dtype is accepted (HaMeR saves f32), in C or Fortran order.
//!
//! **Left hands.** HaMeR only knows right hands: it runs a left hand on a horizontally flipped
//! crop, so its 3-D output for that hand lives in a mirrored camera, x ↦ −x. HaMeR's demo
//! un-mirrors the translation *before* it computes `pred_cam_t_full` (it negates the crop camera's
//! tx), but un-mirrors the joints and vertices only when rendering (`verts[:,0] *= 2·is_right−1`).
//! So for a left hand the camera-frame joints are `(−kx, ky, kz) + pred_cam_t_full`, and for a
//! right hand `k + pred_cam_t_full`. The rotation is mirrored too (the true one is F·R·F with
//! F = diag(−1, 1, 1)), but it is kept raw here, as the fixture schema keeps it, so that
//! [`super::wrist::WristConvention`] alone decides whether to undo it.

mod detections;
mod member;
mod read;
mod write;

pub use detections::HamerDetections;
pub use read::{parse_hamer_npz, read_hamer_npz, read_hands_npz};
pub use write::{NpzFloat, write_hamer_npz};

pub const KEY_KEYPOINTS: &str = "pred_keypoints_3d";
pub const KEY_CAM_T_FULL: &str = "pred_cam_t_full";
pub const KEY_GLOBAL_ORIENT: &str = "global_orient";
pub const KEY_IS_RIGHT: &str = "is_right";
pub const KEY_CONFIDENCE: &str = "confidence";
/// Read when `confidence` is absent (the name ViTPose/detectron pipelines use).
pub const KEY_SCORES: &str = "scores";
pub const KEY_CONTACT: &str = "contact";

/// The confidence given to every detection when the file has none: the first detection of each
/// side then wins, and the two hands tie on confidence.
pub const DEFAULT_CONFIDENCE: f64 = 1.0;

#[cfg(test)]
mod tests;
