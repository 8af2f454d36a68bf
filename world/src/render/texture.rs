//! Procedural surface textures: cheap, seed-free patterns (paint mottling, wood grain, tiles,
//! granite speckle) so rendered frames carry the texture a CNN expects from real kitchens instead
//! of flat colour.
//!
//! Patterns are evaluated at a surface point's *object-space* coordinate (see
//! [`super::Mesh::tex_coords`]), projected on the two axes of the triangle's dominant plane, so a
//! moving drawer keeps its grain. All lookups go through one precomputed tileable noise table, which
//! keeps a textured pixel to a few nanoseconds.

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

/// A colour in display space, each channel in [0, 1].
pub type Rgb = [f32; 3];

/// How a surface's base colour is modulated across the surface. Lengths are metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Texture {
    /// The base colour everywhere.
    #[default]
    Plain,
    /// Smooth mottling (paint, plastic, skin): brightness varies by ±`amplitude` over features
    /// of about `scale` metres.
    Noise { scale: f32, amplitude: f32 },
    /// Wood grain running along the first in-plane axis, rings about `scale` metres apart.
    Wood { scale: f32, amplitude: f32 },
    /// Square tiles of side `size` separated by grout lines `grout_width` wide in colour `grout`.
    Tiles {
        size: f32,
        grout_width: f32,
        grout: Rgb,
    },
    /// Granite-like speckle: fine dark and bright grains over mottling.
    Speckle { scale: f32, amplitude: f32 },
}

const NOISE_SIZE: usize = 256;
const NOISE_MASK: i64 = NOISE_SIZE as i64 - 1;

impl Texture {
    /// The surface colour at the in-plane coordinates `(u, v)` (metres, object space).
    #[inline]
    pub fn shade(&self, base: Rgb, u: f32, v: f32) -> Rgb {
        match *self {
            Texture::Plain => base,
            Texture::Noise { scale, amplitude } => {
                let n = noise(u / scale, v / scale);
                scaled(base, 1.0 + amplitude * (2.0 * n - 1.0))
            }
            Texture::Wood { scale, amplitude } => {
                // Rings along v, bent by low-frequency noise, plus fine fibres along u.
                let bend = 3.0 * noise(u / (scale * 12.0), v / (scale * 3.0));
                let rings = ring_profile(v / scale + bend);
                let fibres = noise(u / (scale * 4.0), v / (scale * 0.08)) - 0.5;
                scaled(base, 1.0 + amplitude * (0.6 * rings + 0.8 * fibres))
            }
            Texture::Tiles {
                size,
                grout_width,
                grout,
            } => tiles(base, u, v, size, grout_width, grout),
            Texture::Speckle { scale, amplitude } => {
                let mottling = noise(u / (scale * 8.0), v / (scale * 8.0)) - 0.5;
                let grain = noise(u / scale, v / scale);
                let speck = if grain > 0.78 {
                    0.9
                } else if grain < 0.22 {
                    -0.9
                } else {
                    0.0
                };
                scaled(base, 1.0 + amplitude * (0.5 * mottling + speck))
            }
        }
    }
}

/// A smooth periodic profile in [−1, 1] with period 1 (a cheap stand-in for a sine).
fn ring_profile(t: f32) -> f32 {
    let f = t - fast_floor(t) as f32;
    8.0 * f * (1.0 - f) - 1.0
}

fn tiles(base: Rgb, u: f32, v: f32, size: f32, grout_width: f32, grout: Rgb) -> Rgb {
    let (tu, tv) = (u / size, v / size);
    let (iu, iv) = (fast_floor(tu), fast_floor(tv));
    let (fu, fv) = (tu - iu as f32, tv - iv as f32);
    let line = grout_width / size;
    if fu < line || fv < line {
        return grout;
    }
    // Each tile gets its own slight tint, as real glazed tiles do.
    let tile_hash = hash2(iu, iv);
    let tint = 0.92 + 0.16 * tile_hash;
    let fine = noise(u / (size * 0.2), v / (size * 0.2)) - 0.5;
    scaled(base, tint + 0.08 * fine)
}

/// `floor` as an integer without a libm call (the baseline x86-64 target has no rounding
/// instruction); saturates far outside any texture coordinate.
fn fast_floor(x: f32) -> i64 {
    let truncated = x as i64;
    if (truncated as f32) > x {
        truncated - 1
    } else {
        truncated
    }
}

fn scaled(c: Rgb, f: f32) -> Rgb {
    [c[0] * f, c[1] * f, c[2] * f]
}

/// Tileable value noise in [0, 1], bilinearly interpolated from the precomputed table; one unit
/// of `(x, y)` is about one feature of the coarsest octave.
#[inline]
pub fn noise(x: f32, y: f32) -> f32 {
    let table = noise_table();
    // The table's coarsest octave has a period of 16 texels.
    let (x, y) = (x * 16.0, y * 16.0);
    let (ix, iy) = (fast_floor(x), fast_floor(y));
    let (fx, fy) = (x - ix as f32, y - iy as f32);
    let at = |i: i64, j: i64| {
        table[((j & NOISE_MASK) as usize) * NOISE_SIZE + (i & NOISE_MASK) as usize]
    };
    let top = at(ix, iy) * (1.0 - fx) + at(ix + 1, iy) * fx;
    let bottom = at(ix, iy + 1) * (1.0 - fx) + at(ix + 1, iy + 1) * fx;
    top * (1.0 - fy) + bottom * fy
}

fn noise_table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(build_noise_table)
}

/// Three octaves of smoothly interpolated lattice noise (periods 16, 8, 4 texels), normalized to
/// [0, 1]. Built from an integer hash, so it is the same on every run and machine.
fn build_noise_table() -> Vec<f32> {
    let mut table = vec![0.0f32; NOISE_SIZE * NOISE_SIZE];
    let octaves = [(16usize, 0.57f32), (8, 0.29), (4, 0.14)];
    for (j, row) in table.chunks_mut(NOISE_SIZE).enumerate() {
        for (i, cell) in row.iter_mut().enumerate() {
            *cell = octaves
                .iter()
                .enumerate()
                .map(|(o, &(period, weight))| weight * lattice(i, j, period, o as i64))
                .sum();
        }
    }
    let (min, max) = table
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let range = (max - min).max(1e-6);
    table.iter_mut().for_each(|v| *v = (*v - min) / range);
    table
}

fn lattice(i: usize, j: usize, period: usize, octave: i64) -> f32 {
    let cells = (NOISE_SIZE / period) as i64;
    let (gx, gy) = ((i / period) as i64, (j / period) as i64);
    let fx = smoothstep((i % period) as f32 / period as f32);
    let fy = smoothstep((j % period) as f32 / period as f32);
    let corner = |dx: i64, dy: i64| hash2((gx + dx) % cells + octave * 1000, (gy + dy) % cells);
    let top = corner(0, 0) * (1.0 - fx) + corner(1, 0) * fx;
    let bottom = corner(0, 1) * (1.0 - fx) + corner(1, 1) * fx;
    top * (1.0 - fy) + bottom * fy
}

fn smoothstep(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// A hash of two integers to [0, 1).
pub fn hash2(x: i64, y: i64) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_stays_in_unit_range_and_varies() {
        let samples: Vec<f32> = (0..500)
            .map(|k| noise(k as f32 * 0.137, k as f32 * 0.071))
            .collect();
        assert!(samples.iter().all(|v| (0.0..=1.0).contains(v)));
        let mean = samples.iter().sum::<f32>() / samples.len() as f32;
        let var = samples.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / samples.len() as f32;
        assert!(var > 0.005, "noise is nearly flat: variance {var}");
    }

    #[test]
    fn tiles_draw_grout_lines() {
        let t = Texture::Tiles {
            size: 0.1,
            grout_width: 0.005,
            grout: [0.2, 0.2, 0.2],
        };
        assert_eq!(t.shade([0.9; 3], 0.102, 0.05), [0.2, 0.2, 0.2]);
        assert_ne!(t.shade([0.9; 3], 0.15, 0.05), [0.2, 0.2, 0.2]);
    }
}
