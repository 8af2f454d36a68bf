//! Rendering one planned frame: the kitchen at the frame's joint state (and the free objects of
//! an object skill) plus the hand, camera
//! effects (exposure, vignetting, sensor noise), JPEG encoding, and the sparse SfM points the
//! frame contributes.

use image::codecs::jpeg::JpegEncoder;
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::clip::ClipPlan;
use zm_world::render::{self, Frame, camera_effects};
use zm_world::scene::labels::{self, LabelKind};

/// A rendered frame, ready to write.
#[derive(Debug, Clone)]
pub struct RenderedFrame {
    pub jpeg: Vec<u8>,
    /// Metric world points with their colour that an SfM system would have triangulated from
    /// this frame (static surfaces only: not the hand nor the moving part).
    pub points: Vec<(Point3<f64>, [u8; 3])>,
}

/// The raw render (RGB before camera effects, depth, labels) of frame index `k` of `plan`.
pub fn render_plan_frame(plan: &ClipPlan, k: usize) -> Option<Frame> {
    let frame = plan.frames.get(k)?;
    let mut parts = render::Mesh::new();
    for (i, part) in plan.kitchen.parts.iter().enumerate() {
        parts.append(&part.mesh_at(frame.state.position(i)));
    }
    if let Some(stage) = plan.object_stage() {
        if let Some(companion) = &stage.companion {
            parts.append(&companion.object.mesh_at(&companion.pose, labels::OBJECT));
        }
        let held = frame.held.unwrap_or(stage.held.pose);
        parts.append(&stage.held.object.mesh_at(&held, labels::HELD));
    }
    let hand = plan
        .hand
        .mesh(&frame.t_world_wrist, frame.grip, &frame.elbow);
    Some(render::render(
        &[&plan.kitchen.static_mesh, &parts, &hand],
        &plan.kitchen.lighting,
        &plan.camera,
        &frame.t_cw,
    ))
}

/// Renders, post-processes and encodes frame index `k`, and samples `points` sparse points.
pub fn render_frame(
    plan: &ClipPlan,
    k: usize,
    points: usize,
    jpeg_quality: u8,
) -> Result<Option<RenderedFrame>, image::ImageError> {
    let Some(frame) = render_plan_frame(plan, k) else {
        return Ok(None);
    };
    let mut rng = ChaCha8Rng::seed_from_u64(plan.frame_seed);
    rng.set_stream(k as u64);
    let sampled = sample_points(&mut rng, plan, k, &frame, points);
    let mut rgb = frame.rgb;
    camera_effects(&mut rgb, plan.exposure, rng.random());
    let mut jpeg = Vec::new();
    JpegEncoder::new_with_quality(&mut jpeg, jpeg_quality).encode_image(&rgb)?;
    Ok(Some(RenderedFrame {
        jpeg,
        points: sampled,
    }))
}

/// Up to `count` random pixels on surfaces at rest, lifted to the world with a few millimetres of
/// triangulation noise.
fn sample_points(
    rng: &mut ChaCha8Rng,
    plan: &ClipPlan,
    k: usize,
    frame: &Frame,
    count: usize,
) -> Vec<(Point3<f64>, [u8; 3])> {
    let Some(t_wc) = plan.frames.get(k).map(|f| f.t_cw.inverse()) else {
        return Vec::new();
    };
    let (width, height) = (frame.depth.width(), frame.depth.height());
    // SfM triangulates a drawer or door from the many frames in which it stands still (in a real
    // video it rests at its start position before and after the narrated action), so its surface
    // is in the reconstruction while at rest and missing once it moves.
    // The same holds for a free object: in the reconstruction until the hand moves it.
    let part_moved = match (plan.part(), plan.frames.first()) {
        (Some(part), Some(first)) => {
            (plan.frames[k].state.position(part) - first.state.position(part)).abs() > 1e-6
        }
        _ => false,
    };
    let held_moved = match (
        plan.frames.first().and_then(|f| f.held),
        plan.frames[k].held,
    ) {
        (Some(rest), Some(now)) => {
            (rest.translation.vector - now.translation.vector).norm() > 1e-6
                || rest.rotation.angle_to(&now.rotation) > 1e-6
        }
        _ => false,
    };
    let mut out = Vec::with_capacity(count);
    // Rejected pixels (hand, moving part) do not count, so allow a few retries per point.
    for _ in 0..count * 3 {
        if out.len() == count || width == 0 || height == 0 {
            break;
        }
        let (x, y) = (rng.random_range(0..width), rng.random_range(0..height));
        let label = frame.labels.get(x, y).unwrap_or(render::LABEL_BACKGROUND);
        let moving = match labels::decode(label) {
            LabelKind::Part(i) | LabelKind::Handle(i) => part_moved && plan.part() == Some(i),
            LabelKind::Held => held_moved,
            _ => false,
        };
        if moving
            || matches!(
                labels::decode(label),
                LabelKind::Hand | LabelKind::Background
            )
        {
            continue;
        }
        if let Some(p) = frame.camera_point(x, y) {
            let noise = zm_world::camera_motion::gaussian_vector(rng, 0.003);
            out.push((t_wc * p + noise, frame.rgb.get_pixel(x, y).0));
        }
    }
    out
}
