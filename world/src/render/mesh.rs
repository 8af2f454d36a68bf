//! Triangle meshes: positions, per-triangle materials, and object-space texture coordinates, with
//! the few primitives a kitchen, a hand and a gripper are built from.

use std::f64::consts::TAU;

use nalgebra::{Point3, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::texture::{Rgb, Texture};
use zm_core::pose::Pose;

/// The label of pixels no triangle covers.
pub const LABEL_BACKGROUND: u16 = 0;

/// What a triangle looks like, and which part of the scene it belongs to (`label`, copied into
/// the rendered label map; [`LABEL_BACKGROUND`] is reserved for empty pixels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub color: Rgb,
    pub texture: Texture,
    pub label: u16,
}

impl Material {
    pub fn new(color: Rgb, texture: Texture, label: u16) -> Self {
        Self {
            color,
            texture,
            label,
        }
    }

    /// An untextured material.
    pub fn plain(color: Rgb, label: u16) -> Self {
        Self::new(color, Texture::Plain, label)
    }

    /// The surface colour at an object-space point on a surface with object-space normal
    /// `normal`: the texture is evaluated on the two axes of the surface's dominant plane.
    pub fn albedo(&self, tex: &Point3<f32>, normal: &Vector3<f32>) -> Rgb {
        let (a, b) = dominant_plane_axes(normal);
        self.texture.shade(self.color, tex[a], tex[b])
    }
}

/// The two coordinate axes spanning the plane a surface with this normal is closest to, a
/// horizontal axis first in a z-up frame (so wood grain on cabinet fronts runs horizontally).
pub fn dominant_plane_axes(normal: &Vector3<f32>) -> (usize, usize) {
    let (x, y, z) = (normal.x.abs(), normal.y.abs(), normal.z.abs());
    if z >= x && z >= y {
        (0, 1)
    } else if y >= x {
        (0, 2)
    } else {
        (1, 2)
    }
}

/// One triangle: indices into the mesh's vertices and its material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triangle {
    pub indices: [u32; 3],
    pub material: Material,
}

/// A triangle mesh in some frame (the caller's variable name says which). `tex_coords` are the
/// vertices' object-space positions, fixed when a primitive is built: transforming a mesh moves
/// `positions` only, so textures stick to moving parts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<Point3<f64>>,
    pub tex_coords: Vec<Point3<f32>>,
    pub triangles: Vec<Triangle>,
}

/// A point sampled on a mesh surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceSample {
    pub position: Point3<f64>,
    /// Unit normal of the sampled triangle (its winding decides the sign).
    pub normal: Vector3<f64>,
    /// The textured surface colour (unlit).
    pub albedo: Rgb,
    pub label: u16,
}

impl Mesh {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// Adds a vertex whose texture coordinate is its own position; returns its index.
    pub fn push_vertex(&mut self, position: Point3<f64>) -> u32 {
        self.positions.push(position);
        self.tex_coords.push(position.cast::<f32>());
        (self.positions.len() - 1) as u32
    }

    pub fn push_triangle(&mut self, indices: [u32; 3], material: Material) {
        self.triangles.push(Triangle { indices, material });
    }

    /// Appends another mesh (in the same frame).
    pub fn append(&mut self, other: &Mesh) {
        let offset = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.tex_coords.extend_from_slice(&other.tex_coords);
        self.triangles
            .extend(other.triangles.iter().map(|t| Triangle {
                indices: t.indices.map(|i| i + offset),
                material: t.material,
            }));
    }

    /// Maps every position through `pose` (texture coordinates stay).
    pub fn transform(&mut self, pose: &Pose) {
        self.positions.iter_mut().for_each(|p| *p = pose * *p);
    }

    pub fn transformed(mut self, pose: &Pose) -> Mesh {
        self.transform(pose);
        self
    }

    /// Shifts the texture coordinates, so copies of one primitive do not show the same pattern.
    pub fn offset_texture(&mut self, offset: Vector3<f32>) {
        self.tex_coords.iter_mut().for_each(|t| *t += offset);
    }

    /// Sets every triangle's label.
    pub fn relabel(&mut self, label: u16) {
        self.triangles
            .iter_mut()
            .for_each(|t| t.material.label = label);
    }

    /// An axis-aligned box centred at the origin.
    pub fn cuboid(half_extents: Vector3<f64>, material: Material) -> Mesh {
        let h = half_extents;
        Self::box_between(Point3::from(-h), Point3::from(h), material)
    }

    /// The axis-aligned box spanning `min`..`max`, outward-wound.
    pub fn box_between(min: Point3<f64>, max: Point3<f64>, material: Material) -> Mesh {
        let mut mesh = Mesh::new();
        let corner = |i: usize| {
            Point3::new(
                if i & 1 == 0 { min.x } else { max.x },
                if i & 2 == 0 { min.y } else { max.y },
                if i & 4 == 0 { min.z } else { max.z },
            )
        };
        // Each face as four corner indices, counter-clockwise seen from outside.
        const FACES: [[usize; 4]; 6] = [
            [0, 4, 6, 2], // -x
            [1, 3, 7, 5], // +x
            [0, 1, 5, 4], // -y
            [2, 6, 7, 3], // +y
            [0, 2, 3, 1], // -z
            [4, 5, 7, 6], // +z
        ];
        for face in FACES {
            let ids = face.map(|c| mesh.push_vertex(corner(c)));
            mesh.push_triangle([ids[0], ids[1], ids[2]], material);
            mesh.push_triangle([ids[0], ids[2], ids[3]], material);
        }
        mesh
    }

    /// A planar quad from four corners in order (two triangles).
    pub fn quad(corners: [Point3<f64>; 4], material: Material) -> Mesh {
        let mut mesh = Mesh::new();
        let ids = corners.map(|c| mesh.push_vertex(c));
        mesh.push_triangle([ids[0], ids[1], ids[2]], material);
        mesh.push_triangle([ids[0], ids[2], ids[3]], material);
        mesh
    }

    /// A closed cylinder along z from `z = 0` to `z = height`.
    pub fn cylinder(radius: f64, height: f64, segments: usize, material: Material) -> Mesh {
        Self::frustum(radius, radius, height, segments, material)
    }

    /// A closed truncated cone along z: radius `bottom` at `z = 0`, `top` at `z = height`.
    pub fn frustum(
        bottom: f64,
        top: f64,
        height: f64,
        segments: usize,
        material: Material,
    ) -> Mesh {
        let segments = segments.max(3);
        let mut mesh = Mesh::new();
        let ring = |mesh: &mut Mesh, r: f64, z: f64| -> Vec<u32> {
            (0..segments)
                .map(|k| {
                    let a = TAU * k as f64 / segments as f64;
                    mesh.push_vertex(Point3::new(r * a.cos(), r * a.sin(), z))
                })
                .collect()
        };
        let low = ring(&mut mesh, bottom, 0.0);
        let high = ring(&mut mesh, top, height);
        let low_centre = mesh.push_vertex(Point3::new(0.0, 0.0, 0.0));
        let high_centre = mesh.push_vertex(Point3::new(0.0, 0.0, height));
        for k in 0..segments {
            let n = (k + 1) % segments;
            mesh.push_triangle([low[k], low[n], high[n]], material);
            mesh.push_triangle([low[k], high[n], high[k]], material);
            mesh.push_triangle([low_centre, low[n], low[k]], material);
            mesh.push_triangle([high_centre, high[k], high[n]], material);
        }
        mesh
    }

    /// An ellipsoid centred at the origin with semi-axes `radii`, as a UV sphere.
    pub fn ellipsoid(
        radii: Vector3<f64>,
        rings: usize,
        segments: usize,
        material: Material,
    ) -> Mesh {
        let (rings, segments) = (rings.max(2), segments.max(3));
        let mut mesh = Mesh::new();
        let mut grid = Vec::with_capacity((rings + 1) * segments);
        for i in 0..=rings {
            let polar = std::f64::consts::PI * i as f64 / rings as f64;
            for k in 0..segments {
                let a = TAU * k as f64 / segments as f64;
                let unit = Vector3::new(polar.sin() * a.cos(), polar.sin() * a.sin(), polar.cos());
                grid.push(mesh.push_vertex(Point3::from(unit.component_mul(&radii))));
            }
        }
        for i in 0..rings {
            for k in 0..segments {
                let n = (k + 1) % segments;
                let (a, b) = (grid[i * segments + k], grid[i * segments + n]);
                let (c, d) = (grid[(i + 1) * segments + k], grid[(i + 1) * segments + n]);
                if i > 0 {
                    mesh.push_triangle([a, c, b], material);
                }
                if i + 1 < rings {
                    mesh.push_triangle([b, c, d], material);
                }
            }
        }
        mesh
    }

    /// A box of cross-section `width × thickness` running from `from` to `to` (a limb or a bar).
    /// `up_hint` orients the `thickness` side; any vector not parallel to the segment works.
    pub fn beam(
        from: Point3<f64>,
        to: Point3<f64>,
        width: f64,
        thickness: f64,
        up_hint: Vector3<f64>,
        material: Material,
    ) -> Mesh {
        let axis = to - from;
        let length = axis.norm();
        if length < 1e-9 {
            return Mesh::new();
        }
        let z = axis / length;
        let side = up_hint.cross(&z);
        let x = if side.norm() > 1e-9 {
            side.normalize()
        } else {
            z.cross(&Vector3::x())
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::y)
        };
        let y = z.cross(&x);
        let rotation = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        let pose = Pose::from_parts(
            nalgebra::Translation3::from(from.coords),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rotation),
        );
        Self::box_between(
            Point3::new(-width / 2.0, -thickness / 2.0, 0.0),
            Point3::new(width / 2.0, thickness / 2.0, length),
            material,
        )
        .transformed(&pose)
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t))
            .sum()
    }

    fn triangle_corners(&self, t: usize) -> [Point3<f64>; 3] {
        self.triangles[t]
            .indices
            .map(|i| self.positions[i as usize])
    }

    fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangle_corners(t);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// `count` points spread uniformly by area over the surface, each with its textured colour.
    /// Empty when the mesh has no area.
    pub fn sample_surface<R: Rng + ?Sized>(&self, rng: &mut R, count: usize) -> Vec<SurfaceSample> {
        let cumulative: Vec<f64> = self
            .triangles
            .iter()
            .enumerate()
            .scan(0.0, |acc, (t, _)| {
                *acc += self.triangle_area(t);
                Some(*acc)
            })
            .collect();
        let total = cumulative.last().copied().unwrap_or(0.0);
        if total <= 0.0 {
            return Vec::new();
        }
        (0..count)
            .map(|_| {
                let pick = rng.random::<f64>() * total;
                let t = cumulative
                    .partition_point(|&c| c < pick)
                    .min(cumulative.len() - 1);
                self.sample_triangle(rng, t)
            })
            .collect()
    }

    fn sample_triangle<R: Rng + ?Sized>(&self, rng: &mut R, t: usize) -> SurfaceSample {
        let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let [a, b, c] = self.triangle_corners(t);
        let position = a + (b - a) * u + (c - a) * v;
        let normal = (b - a)
            .cross(&(c - a))
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::z);
        let [ia, ib, ic] = self.triangles[t].indices.map(|i| i as usize);
        let (ta, tb, tc) = (
            self.tex_coords[ia],
            self.tex_coords[ib],
            self.tex_coords[ic],
        );
        let (uf, vf) = (u as f32, v as f32);
        let tex = ta + (tb - ta) * uf + (tc - ta) * vf;
        let tex_normal = (tb - ta).cross(&(tc - ta));
        let material = self.triangles[t].material;
        SurfaceSample {
            position,
            normal,
            albedo: material.albedo(&tex, &tex_normal),
            label: material.label,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn grey() -> Material {
        Material::plain([0.5; 3], 1)
    }

    #[test]
    fn box_has_twelve_outward_triangles() {
        let mesh = Mesh::cuboid(Vector3::new(1.0, 2.0, 3.0), grey());
        assert_eq!(mesh.triangle_count(), 12);
        for t in &mesh.triangles {
            let [a, b, c] = t.indices.map(|i| mesh.positions[i as usize]);
            let normal = (b - a).cross(&(c - a));
            let centre = (a.coords + b.coords + c.coords) / 3.0;
            assert!(normal.dot(&centre) > 0.0, "inward face {:?}", t.indices);
        }
        assert!((mesh.area() - 2.0 * (2.0 * 4.0 + 2.0 * 6.0 + 4.0 * 6.0)).abs() < 1e-9);
    }

    #[test]
    fn append_offsets_indices() {
        let mut a = Mesh::cuboid(Vector3::repeat(1.0), grey());
        let b = Mesh::cuboid(Vector3::repeat(1.0), grey());
        a.append(&b);
        assert_eq!(a.triangle_count(), 24);
        assert!(
            a.triangles[12..]
                .iter()
                .all(|t| t.indices.iter().all(|&i| i >= 24))
        );
    }

    #[test]
    fn surface_samples_lie_on_the_surface() {
        let mesh = Mesh::cuboid(Vector3::new(0.5, 0.25, 0.1), grey());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let samples = mesh.sample_surface(&mut rng, 200);
        assert_eq!(samples.len(), 200);
        for s in samples {
            let p = s.position;
            let on_face = (p.x.abs() - 0.5).abs() < 1e-9
                || (p.y.abs() - 0.25).abs() < 1e-9
                || (p.z.abs() - 0.1).abs() < 1e-9;
            assert!(on_face && p.x.abs() <= 0.5 + 1e-9 && p.y.abs() <= 0.25 + 1e-9);
        }
    }

    #[test]
    fn beam_spans_its_end_points() {
        let from = Point3::new(0.1, 0.2, 0.3);
        let to = Point3::new(0.4, -0.2, 0.5);
        let mesh = Mesh::beam(from, to, 0.02, 0.01, Vector3::z(), grey());
        let axis = (to - from).normalize();
        let along: Vec<f64> = mesh
            .positions
            .iter()
            .map(|p| (p - from).dot(&axis))
            .collect();
        let max = along.iter().cloned().fold(f64::MIN, f64::max);
        let min = along.iter().cloned().fold(f64::MAX, f64::min);
        assert!(min.abs() < 1e-9 && (max - (to - from).norm()).abs() < 1e-9);
    }
}
