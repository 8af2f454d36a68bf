//! Loose clutter on the counter: boxes, cans, cups, bottles, fruit and cutting boards.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use super::labels;
use super::palette::object_colour;
use crate::render::{Material, Mesh, Texture};
use zm_core::pose::Pose;

/// The counter area objects may stand on: `x` and `y` ranges at height `z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CounterArea {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub z: f64,
}

/// Up to `count` objects standing on `area` without overlapping (placement gives up on an object
/// after a few tries, so crowded counters get fewer).
pub fn scatter<R: Rng + ?Sized>(rng: &mut R, area: &CounterArea, count: usize) -> Mesh {
    let mut mesh = Mesh::new();
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    for _ in 0..count {
        let (object, radius) = random_object(rng);
        for _try in 0..12 {
            let (lo_x, hi_x) = (area.x[0] + radius, area.x[1] - radius);
            let (lo_y, hi_y) = (area.y[0] + radius, area.y[1] - radius);
            if lo_x >= hi_x || lo_y >= hi_y {
                break;
            }
            let (x, y) = (rng.random_range(lo_x..hi_x), rng.random_range(lo_y..hi_y));
            if placed
                .iter()
                .all(|&(px, py, pr)| (px - x).hypot(py - y) > pr + radius + 0.01)
            {
                let yaw = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    rng.random_range(0.0..std::f64::consts::TAU),
                );
                let pose = Pose::from_parts(Translation3::new(x, y, area.z), yaw);
                mesh.append(&object.transformed(&pose));
                placed.push((x, y, radius));
                break;
            }
        }
    }
    mesh
}

/// One object standing on `z = 0` around the origin, with its footprint radius.
fn random_object<R: Rng + ?Sized>(rng: &mut R) -> (Mesh, f64) {
    let material = Material::new(
        object_colour(rng),
        Texture::Noise {
            scale: rng.random_range(0.01..0.05),
            amplitude: rng.random_range(0.03..0.15),
        },
        labels::OBJECT,
    );
    match rng.random_range(0..6) {
        0 => {
            let half = Vector3::new(
                rng.random_range(0.03..0.12),
                rng.random_range(0.02..0.05),
                0.0,
            );
            let height = rng.random_range(0.1..0.3);
            let mesh = Mesh::box_between(
                Point3::new(-half.x, -half.y, 0.0),
                Point3::new(half.x, half.y, height),
                material,
            );
            (mesh, half.xy().norm())
        }
        1 => {
            let r = rng.random_range(0.03..0.06);
            (
                Mesh::cylinder(r, rng.random_range(0.08..0.16), 14, material),
                r,
            )
        }
        2 => {
            let r = rng.random_range(0.035..0.05);
            (
                Mesh::frustum(r * 0.8, r, rng.random_range(0.08..0.11), 14, material),
                r,
            )
        }
        3 => {
            let r = rng.random_range(0.03..0.045);
            let mut bottle = Mesh::cylinder(r, rng.random_range(0.15..0.22), 12, material);
            let neck = Mesh::cylinder(r * 0.35, 0.08, 8, material);
            let top = bottle.positions.iter().map(|p| p.z).fold(0.0, f64::max);
            bottle.append(&neck.transformed(&Pose::translation(0.0, 0.0, top)));
            (bottle, r)
        }
        4 => {
            let r = rng.random_range(0.035..0.05);
            let fruit = Mesh::ellipsoid(Vector3::new(r, r, r * 0.9), 6, 10, material);
            (fruit.transformed(&Pose::translation(0.0, 0.0, r * 0.9)), r)
        }
        _ => {
            let board = Material::new(
                [0.62, 0.46, 0.30],
                Texture::Wood {
                    scale: 0.008,
                    amplitude: 0.15,
                },
                labels::OBJECT,
            );
            let (hx, hy) = (rng.random_range(0.12..0.2), rng.random_range(0.08..0.13));
            let mesh =
                Mesh::box_between(Point3::new(-hx, -hy, 0.0), Point3::new(hx, hy, 0.02), board);
            (mesh, hx.hypot(hy))
        }
    }
}
