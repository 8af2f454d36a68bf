//! Rendering time at the generator's and the simulator's sizes (ignored unless asked for).

use super::*;
use crate::scene::{Kitchen, KitchenConfig};
use rand::SeedableRng;

/// Not a test: where the rasterizer's time goes, on a random kitchen.
#[test]
#[ignore]
fn stage_times() {
    let kitchen = Kitchen::random(
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        &KitchenConfig::default(),
    );
    let mut mesh = kitchen.mesh(&kitchen.rest_state());
    if std::env::var("ZM_PLAIN").is_ok() {
        mesh.triangles
            .iter_mut()
            .for_each(|t| t.material.texture = crate::render::Texture::Plain);
    }
    let camera = Intrinsics::pinhole(456, 256, 250.0, 249.0, 228.0, 128.0);
    let eye = Point3::new(kitchen.layout.length / 2.0, 0.7, 1.4);
    let look = crate::camera_motion::look_at(
        &eye,
        &Point3::new(kitchen.layout.length / 2.0, 0.0, 0.5),
        0.0,
    );
    let t_cw = Pose::from_parts(nalgebra::Translation3::from(eye.coords), look).inverse();
    let settings = RenderSettings::default();
    let n = std::env::var("ZM_TIMING_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200);
    let mut times = [0.0f64; 3];
    let mut covered = 0usize;
    for _ in 0..n {
        let t0 = std::time::Instant::now();
        let centre = t_cw.inverse() * Point3::origin();
        let mut screen = Vec::new();
        for t in 0..mesh.triangles.len() {
            set_up_triangle(
                &mesh,
                t,
                &kitchen.lighting,
                &camera,
                &t_cw,
                &centre,
                &settings,
                &mut screen,
            );
        }
        let t1 = std::time::Instant::now();
        let mut inv_depth = Plane::filled(456, 256, 0.0f32);
        let mut owner = Plane::filled(456, 256, u32::MAX);
        for (k, tri) in screen.iter().enumerate() {
            rasterize(tri, k as u32, &mut inv_depth, &mut owner);
        }
        let t2 = std::time::Instant::now();
        let depth = DepthMap {
            width: 456,
            height: 256,
            data: inv_depth
                .data
                .iter()
                .map(|&iz| if iz > 0.0 { 1.0 / iz } else { f32::INFINITY })
                .collect(),
        };
        let out = shade(&screen, &owner, &depth, &kitchen.lighting);
        let t3 = std::time::Instant::now();
        std::hint::black_box(out);
        covered = screen
            .iter()
            .map(|t| ((t.max[0] - t.min[0]).min(456.0) * (t.max[1] - t.min[1]).min(256.0)) as usize)
            .sum();
        times[0] += (t1 - t0).as_secs_f64();
        times[1] += (t2 - t1).as_secs_f64();
        times[2] += (t3 - t2).as_secs_f64();
    }
    let ms = times.map(|t| t * 1e3 / n as f64);
    eprintln!(
        "setup {:.3} ms, raster {:.3} ms, shade {:.3} ms; {} triangles, bbox area {covered}",
        ms[0],
        ms[1],
        ms[2],
        mesh.triangle_count()
    );
}
