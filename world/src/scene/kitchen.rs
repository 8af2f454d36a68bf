//! A randomized egocentric kitchen: a run of base cabinets (drawer stacks and hinged cupboards)
//! under a counter with clutter, optional wall cabinets, tiled floor and backsplash, in a closed
//! room so every pixel sees a surface.
//!
//! World frame: z up, metres; the cabinet fronts lie on the plane `y = 0` facing +y (where the
//! person or robot stands); the counter runs along x from 0 to `layout.length`; the floor is
//! `z = 0` and the back wall `y = -layout.depth`.

use nalgebra::{Point3, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::articulation::{ArticulatedPart, PartKind};
use super::furniture::{self, GAP, HandleStyle, Opening};
use super::labels;
use super::objects::{self, CounterArea};
use super::palette::Palette;
use crate::render::{DirectionalLight, Lighting, Material, Mesh};
use zm_core::pose::Pose;

/// Knobs of the random kitchen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KitchenConfig {
    /// Number of base-cabinet sections, inclusive range; at least 2 (one drawer stack and one
    /// cupboard are always present).
    pub sections: [usize; 2],
    /// Drawers per drawer stack, inclusive range.
    pub drawers_per_stack: [usize; 2],
    /// Objects on the counter, inclusive range.
    pub objects: [usize; 2],
    pub wall_cabinets: bool,
}

impl Default for KitchenConfig {
    fn default() -> Self {
        Self {
            sections: [2, 4],
            drawers_per_stack: [1, 3],
            objects: [3, 7],
            wall_cabinets: true,
        }
    }
}

/// The kitchen's overall dimensions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KitchenLayout {
    /// Height of the counter's top surface.
    pub counter_height: f64,
    /// Depth of the base cabinets (front at y = 0, back wall at y = -depth).
    pub depth: f64,
    /// Length of the cabinet run along x, from 0.
    pub length: f64,
    /// The room's box (floor at z = 0).
    pub room_min: Point3<f64>,
    pub room_max: Point3<f64>,
}

/// The joint positions of a kitchen's parts, indexed like [`Kitchen::parts`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KitchenState {
    pub joint_positions: Vec<f64>,
}

impl KitchenState {
    /// The joint position of part `index` (0 for an unknown part).
    pub fn position(&self, index: usize) -> f64 {
        self.joint_positions.get(index).copied().unwrap_or(0.0)
    }

    /// Sets part `index`'s joint position; ignored for an unknown part.
    pub fn set(&mut self, index: usize, q: f64) {
        if let Some(slot) = self.joint_positions.get_mut(index) {
            *slot = q;
        }
    }
}

/// One generated kitchen.
#[derive(Debug, Clone, PartialEq)]
pub struct Kitchen {
    pub layout: KitchenLayout,
    /// Everything that does not move, in the world frame.
    pub static_mesh: Mesh,
    pub parts: Vec<ArticulatedPart>,
    pub lighting: Lighting,
}

enum Section {
    Drawers(usize),
    Door { hinge_on_left: bool },
}

impl Kitchen {
    /// A new random kitchen; the same RNG state gives the same kitchen.
    pub fn random<R: Rng + ?Sized>(rng: &mut R, config: &KitchenConfig) -> Kitchen {
        let palette = Palette::random(rng);
        let counter_height = rng.random_range(0.86..0.94);
        let depth = rng.random_range(0.55..0.65);
        let plinth = rng.random_range(0.08..0.12);
        let top_thickness = rng.random_range(0.025..0.045);
        let carcass_top = counter_height - top_thickness;
        let sections = random_sections(rng, config);
        let widths: Vec<f64> = sections
            .iter()
            .map(|_| rng.random_range(0.4..0.6))
            .collect();
        let length: f64 = widths.iter().sum();
        let style = random_handle_style(rng);

        let mut static_mesh = Mesh::new();
        let mut parts = Vec::new();
        let mut left = 0.0;
        for (section, width) in sections.iter().zip(&widths) {
            let opening = Opening {
                left,
                right: left + width,
                bottom: plinth,
                top: carcass_top,
            };
            static_mesh.append(&furniture::carcass(&opening, depth, &palette));
            match *section {
                Section::Drawers(count) => {
                    let travel = rng.random_range(0.7..0.85);
                    for k in 0..count {
                        let h = opening.height() / count as f64;
                        let drawer_opening = Opening {
                            bottom: opening.bottom + h * k as f64,
                            top: opening.bottom + h * (k + 1) as f64,
                            ..opening
                        };
                        parts.push(furniture::drawer(
                            &drawer_opening,
                            depth,
                            travel,
                            style,
                            &palette,
                            parts.len(),
                        ));
                    }
                }
                Section::Door { hinge_on_left } => {
                    let shelf_z = opening.bottom + opening.height() * rng.random_range(0.4..0.6);
                    static_mesh.append(&furniture::shelf(&opening, depth, shelf_z, &palette));
                    let max_angle = rng.random_range(1.6..2.0);
                    parts.push(furniture::door(
                        &opening,
                        hinge_on_left,
                        max_angle,
                        style,
                        &palette,
                        parts.len(),
                    ));
                }
            }
            left += width;
        }
        let room_min = Point3::new(-rng.random_range(0.6..1.5), -depth, 0.0);
        let room_max = Point3::new(
            length + rng.random_range(0.6..1.5),
            rng.random_range(2.0..3.0),
            rng.random_range(2.4..2.7),
        );
        let layout = KitchenLayout {
            counter_height,
            depth,
            length,
            room_min,
            room_max,
        };
        static_mesh.append(&counter_top(&layout, top_thickness, plinth, &palette));
        static_mesh.append(&room(&layout, &palette));
        if config.wall_cabinets {
            static_mesh.append(&wall_cabinets(rng, &layout, &widths, style, &palette));
        }
        let area = CounterArea {
            x: [0.03, length - 0.03],
            y: [-depth + 0.04, -0.06],
            z: counter_height,
        };
        let count = rng.random_range(config.objects[0]..=config.objects[1].max(config.objects[0]));
        static_mesh.append(&objects::scatter(rng, &area, count));
        Kitchen {
            layout,
            static_mesh,
            parts,
            lighting: random_lighting(rng),
        }
    }

    /// Every part at joint position 0 (closed).
    pub fn rest_state(&self) -> KitchenState {
        KitchenState {
            joint_positions: self.parts.iter().map(|p| p.joint.clamp(0.0)).collect(),
        }
    }

    /// The whole kitchen in the world frame with its parts at `state`.
    pub fn mesh(&self, state: &KitchenState) -> Mesh {
        let mut mesh = self.static_mesh.clone();
        for (i, part) in self.parts.iter().enumerate() {
            mesh.append(&part.mesh_at(state.position(i)));
        }
        mesh
    }

    /// `T_world_handle` of part `index` at `state`.
    pub fn handle_pose(&self, index: usize, state: &KitchenState) -> Option<Pose> {
        self.parts
            .get(index)
            .map(|p| p.handle_pose(state.position(index)))
    }

    /// Indices of the parts of one kind.
    pub fn parts_of_kind(&self, kind: PartKind) -> Vec<usize> {
        (0..self.parts.len())
            .filter(|&i| self.parts[i].kind == kind)
            .collect()
    }
}

fn random_sections<R: Rng + ?Sized>(rng: &mut R, config: &KitchenConfig) -> Vec<Section> {
    let low = config.sections[0].max(2);
    let count = rng.random_range(low..=config.sections[1].max(low));
    let [dmin, dmax] = config.drawers_per_stack;
    let (dmin, dmax) = (dmin.max(1), dmax.max(dmin.max(1)));
    let drawer_stack = |rng: &mut R| Section::Drawers(rng.random_range(dmin..=dmax));
    let mut sections: Vec<Section> = (0..count)
        .map(|_| {
            if rng.random_bool(0.5) {
                drawer_stack(rng)
            } else {
                Section::Door {
                    hinge_on_left: rng.random_bool(0.5),
                }
            }
        })
        .collect();
    // At least one of each. Sections are either kind, so when one kind is missing every
    // section is of the other kind and changing one of them keeps the other kind present.
    let changed = rng.random_range(0..count);
    if !sections.iter().any(|s| matches!(s, Section::Drawers(_))) {
        sections[changed] = drawer_stack(rng);
    } else if !sections.iter().any(|s| matches!(s, Section::Door { .. })) {
        sections[changed] = Section::Door {
            hinge_on_left: rng.random_bool(0.5),
        };
    }
    sections
}

fn random_handle_style<R: Rng + ?Sized>(rng: &mut R) -> HandleStyle {
    HandleStyle {
        length: rng.random_range(0.1..0.22),
        thickness: rng.random_range(0.01..0.016),
        standoff: rng.random_range(0.025..0.04),
    }
}

fn counter_top(layout: &KitchenLayout, thickness: f64, plinth: f64, palette: &Palette) -> Mesh {
    let counter = Material {
        label: labels::FURNITURE,
        ..palette.counter
    };
    let mut mesh = Mesh::box_between(
        Point3::new(-0.01, -layout.depth, layout.counter_height - thickness),
        Point3::new(layout.length + 0.01, 0.035, layout.counter_height),
        counter,
    );
    // The recessed toe kick under the carcasses.
    let kick = Material {
        color: palette.carcass.color.map(|c| c * 0.5),
        label: labels::FURNITURE,
        ..palette.carcass
    };
    mesh.append(&Mesh::box_between(
        Point3::new(0.0, -layout.depth, 0.0),
        Point3::new(layout.length, -0.06, plinth),
        kick,
    ));
    mesh
}

/// The room's inside: every quad faces into the room (the renderer culls back faces).
fn room(layout: &KitchenLayout, palette: &Palette) -> Mesh {
    let (lo, hi) = (layout.room_min, layout.room_max);
    let label = |m: Material| Material {
        label: labels::ROOM,
        ..m
    };
    let (wall, floor, ceiling, tiles) = (
        label(palette.wall),
        label(palette.floor),
        label(palette.ceiling),
        label(palette.backsplash),
    );
    let p = Point3::new;
    let mut mesh = Mesh::new();
    mesh.append(&Mesh::quad(
        [
            p(lo.x, lo.y, 0.0),
            p(hi.x, lo.y, 0.0),
            p(hi.x, hi.y, 0.0),
            p(lo.x, hi.y, 0.0),
        ],
        floor,
    ));
    mesh.append(&Mesh::quad(
        [
            p(lo.x, lo.y, hi.z),
            p(lo.x, hi.y, hi.z),
            p(hi.x, hi.y, hi.z),
            p(hi.x, lo.y, hi.z),
        ],
        ceiling,
    ));
    mesh.append(&Mesh::quad(
        [
            p(lo.x, lo.y, 0.0),
            p(lo.x, lo.y, hi.z),
            p(hi.x, lo.y, hi.z),
            p(hi.x, lo.y, 0.0),
        ],
        wall,
    ));
    mesh.append(&Mesh::quad(
        [
            p(lo.x, hi.y, 0.0),
            p(hi.x, hi.y, 0.0),
            p(hi.x, hi.y, hi.z),
            p(lo.x, hi.y, hi.z),
        ],
        wall,
    ));
    mesh.append(&Mesh::quad(
        [
            p(lo.x, lo.y, 0.0),
            p(lo.x, hi.y, 0.0),
            p(lo.x, hi.y, hi.z),
            p(lo.x, lo.y, hi.z),
        ],
        wall,
    ));
    mesh.append(&Mesh::quad(
        [
            p(hi.x, lo.y, 0.0),
            p(hi.x, lo.y, hi.z),
            p(hi.x, hi.y, hi.z),
            p(hi.x, hi.y, 0.0),
        ],
        wall,
    ));
    // Tiles behind the counter, just in front of the wall.
    let (y, z0, z1) = (
        lo.y + 0.002,
        layout.counter_height,
        layout.counter_height + 0.6,
    );
    mesh.append(&Mesh::quad(
        [
            p(-0.01, y, z0),
            p(-0.01, y, z1),
            p(layout.length + 0.01, y, z1),
            p(layout.length + 0.01, y, z0),
        ],
        tiles,
    ));
    mesh
}

fn wall_cabinets<R: Rng + ?Sized>(
    rng: &mut R,
    layout: &KitchenLayout,
    widths: &[f64],
    style: HandleStyle,
    palette: &Palette,
) -> Mesh {
    let depth = rng.random_range(0.3..0.36);
    let bottom = layout.counter_height + rng.random_range(0.5..0.6);
    let top = bottom + rng.random_range(0.6..0.75);
    let front_y = -layout.depth + depth;
    let mut mesh = Mesh::box_between(
        Point3::new(0.0, -layout.depth, bottom),
        Point3::new(layout.length, front_y - GAP, top),
        Material {
            label: labels::FURNITURE,
            ..palette.carcass
        },
    );
    let mut left = 0.0;
    for width in widths {
        let opening = Opening {
            left,
            right: left + width,
            bottom,
            top,
        };
        let front = furniture::static_front(&opening, rng.random_bool(0.5), style, palette);
        mesh.append(&front.transformed(&Pose::translation(0.0, front_y, 0.0)));
        left += width;
    }
    mesh
}

fn random_lighting<R: Rng + ?Sized>(rng: &mut R) -> Lighting {
    let warmth = rng.random_range(-0.05..0.08f32);
    let ambient = rng.random_range(0.3..0.45f32);
    let mut lights = vec![DirectionalLight {
        direction: Vector3::new(
            rng.random_range(-0.4..0.4),
            rng.random_range(-0.6..0.2),
            -1.0,
        ),
        color: [1.0 + warmth, 1.0, 1.0 - warmth],
        intensity: rng.random_range(0.35..0.6),
    }];
    if rng.random_bool(0.6) {
        // Daylight from a side window.
        let from_left = rng.random_bool(0.5);
        lights.push(DirectionalLight {
            direction: Vector3::new(
                if from_left { 1.0 } else { -1.0 },
                rng.random_range(-0.5..0.5),
                -0.4,
            ),
            color: [0.95, 0.98, 1.05],
            intensity: rng.random_range(0.1..0.3),
        });
    }
    Lighting {
        ambient: [ambient + warmth * 0.5, ambient, ambient - warmth * 0.5],
        lights,
        headlight: rng.random_range(0.12..0.25),
        background: [0.5, 0.5, 0.5],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_kitchen_has_a_drawer_and_a_door_and_is_reproducible() {
        for seed in 0..40 {
            let make = || {
                Kitchen::random(
                    &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
                    &KitchenConfig::default(),
                )
            };
            let kitchen = make();
            assert!(
                !kitchen.parts_of_kind(PartKind::Drawer).is_empty(),
                "seed {seed}"
            );
            assert!(
                !kitchen.parts_of_kind(PartKind::Door).is_empty(),
                "seed {seed}"
            );
            assert_eq!(kitchen, make());
            let triangles = kitchen.mesh(&kitchen.rest_state()).triangle_count();
            assert!(
                (200..3000).contains(&triangles),
                "seed {seed}: {triangles} triangles"
            );
        }
    }

    #[test]
    fn handles_sit_in_front_of_the_cabinets() {
        let kitchen = Kitchen::random(
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(5),
            &KitchenConfig::default(),
        );
        let state = kitchen.rest_state();
        for i in 0..kitchen.parts.len() {
            let handle = kitchen
                .handle_pose(i, &state)
                .expect("part exists")
                .translation
                .vector;
            assert!(handle.y > 0.02 && handle.y < 0.08, "{handle}");
            assert!(handle.x > 0.0 && handle.x < kitchen.layout.length);
            assert!(handle.z > 0.08 && handle.z < kitchen.layout.counter_height);
        }
    }
}
