//! Randomized kitchen looks: the colours and textures of one kitchen, drawn once per scene.

use rand::Rng;
use rand::seq::IndexedRandom;

use crate::render::{Material, Rgb, Texture};

/// The materials one kitchen is built from (labels are set where they are used).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palette {
    pub fronts: Material,
    pub carcass: Material,
    pub interior: Material,
    pub counter: Material,
    pub handle: Material,
    pub wall: Material,
    pub backsplash: Material,
    pub floor: Material,
    pub ceiling: Material,
}

const FRONT_COLOURS: [Rgb; 8] = [
    [0.92, 0.91, 0.88], // white
    [0.88, 0.83, 0.72], // cream
    [0.62, 0.45, 0.30], // oak
    [0.45, 0.30, 0.20], // walnut
    [0.55, 0.57, 0.58], // grey
    [0.20, 0.25, 0.38], // navy
    [0.35, 0.45, 0.38], // sage
    [0.75, 0.62, 0.45], // birch
];

const COUNTER_COLOURS: [Rgb; 5] = [
    [0.18, 0.18, 0.19], // black granite
    [0.85, 0.85, 0.83], // white stone
    [0.55, 0.40, 0.26], // butcher block
    [0.45, 0.43, 0.40], // grey stone
    [0.70, 0.64, 0.55], // beige laminate
];

const HANDLE_COLOURS: [Rgb; 4] = [
    [0.75, 0.76, 0.78], // steel
    [0.12, 0.12, 0.13], // black
    [0.70, 0.55, 0.30], // brass
    [0.45, 0.46, 0.48], // dark steel
];

const WALL_COLOURS: [Rgb; 5] = [
    [0.90, 0.88, 0.82],
    [0.80, 0.84, 0.86],
    [0.86, 0.80, 0.70],
    [0.75, 0.80, 0.72],
    [0.93, 0.93, 0.93],
];

const TILE_COLOURS: [Rgb; 5] = [
    [0.95, 0.95, 0.93],
    [0.55, 0.70, 0.75],
    [0.30, 0.32, 0.35],
    [0.78, 0.62, 0.50],
    [0.66, 0.74, 0.62],
];

impl Palette {
    pub fn random<R: Rng + ?Sized>(rng: &mut R) -> Palette {
        let front = pick_jittered(rng, &FRONT_COLOURS);
        let woody = front[0] - front[2] > 0.2;
        let front_texture = if woody {
            Texture::Wood {
                scale: rng.random_range(0.008..0.02),
                amplitude: rng.random_range(0.08..0.18),
            }
        } else {
            Texture::Noise {
                scale: rng.random_range(0.05..0.2),
                amplitude: rng.random_range(0.02..0.06),
            }
        };
        let counter = pick_jittered(rng, &COUNTER_COLOURS);
        let counter_texture = if counter[0] - counter[2] > 0.2 {
            Texture::Wood {
                scale: 0.01,
                amplitude: 0.12,
            }
        } else {
            Texture::Speckle {
                scale: rng.random_range(0.002..0.006),
                amplitude: rng.random_range(0.15..0.35),
            }
        };
        let tile = pick_jittered(rng, &TILE_COLOURS);
        Palette {
            fronts: Material::new(front, front_texture, 0),
            carcass: Material::new(scaled(front, 0.9), front_texture, 0),
            interior: Material::new(
                jitter(rng, [0.80, 0.76, 0.68]),
                Texture::Noise {
                    scale: 0.1,
                    amplitude: 0.05,
                },
                0,
            ),
            counter: Material::new(counter, counter_texture, 0),
            handle: Material::new(
                pick(rng, &HANDLE_COLOURS),
                Texture::Noise {
                    scale: 0.02,
                    amplitude: 0.05,
                },
                0,
            ),
            wall: Material::new(
                pick_jittered(rng, &WALL_COLOURS),
                Texture::Noise {
                    scale: 0.3,
                    amplitude: 0.04,
                },
                0,
            ),
            backsplash: Material::new(
                tile,
                Texture::Tiles {
                    size: rng.random_range(0.07..0.16),
                    grout_width: 0.004,
                    grout: scaled(tile, 0.7),
                },
                0,
            ),
            floor: Material::new(
                jitter(rng, [0.55, 0.50, 0.45]),
                Texture::Tiles {
                    size: rng.random_range(0.25..0.5),
                    grout_width: 0.006,
                    grout: [0.35, 0.33, 0.30],
                },
                0,
            ),
            ceiling: Material::plain([0.92, 0.92, 0.90], 0),
        }
    }
}

/// A random object colour: saturated packaging, fruit, crockery.
pub fn object_colour<R: Rng + ?Sized>(rng: &mut R) -> Rgb {
    let hue = rng.random_range(0.0..6.0f32);
    let saturation = rng.random_range(0.3..0.9f32);
    let value = rng.random_range(0.35..0.95f32);
    hsv(hue, saturation, value)
}

fn hsv(hue: f32, saturation: f32, value: f32) -> Rgb {
    let c = value * saturation;
    let x = c * (1.0 - ((hue % 2.0) - 1.0).abs());
    let (r, g, b) = match hue as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [r + m, g + m, b + m]
}

fn pick<R: Rng + ?Sized>(rng: &mut R, choices: &[Rgb]) -> Rgb {
    choices.choose(rng).copied().unwrap_or([0.5; 3])
}

fn pick_jittered<R: Rng + ?Sized>(rng: &mut R, choices: &[Rgb]) -> Rgb {
    let c = pick(rng, choices);
    jitter(rng, c)
}

fn jitter<R: Rng + ?Sized>(rng: &mut R, c: Rgb) -> Rgb {
    c.map(|v| (v + rng.random_range(-0.04..0.04f32)).clamp(0.0, 1.0))
}

fn scaled(c: Rgb, f: f32) -> Rgb {
    c.map(|v| v * f)
}
