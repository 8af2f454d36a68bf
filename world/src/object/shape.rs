//! The free objects of the object skills, sized as the real ones: what a hand picks up, carries,
//! pours from, cuts with or stirs with, and what it pours into, cuts or stirs.
//!
//! Each object lives in its own frame: the origin at the middle of its footprint on the counter,
//! z up; long objects (cutlery, marker, banana) lie along x with their handle towards −x. An
//! object names where a hand holds it (its grasp bar, in the convention of a furniture handle:
//! x along the bar, z out of the surface towards the approaching hand), the opening of a
//! container, and the working tip of a tool.

use core::f64::consts::FRAC_PI_2;

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::render::{Material, Mesh, Texture};
use crate::scene::labels;
use crate::scene::palette::object_colour;
use zm_core::pose::Pose;

/// What a free object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    Bowl,
    Cup,
    Can,
    Banana,
    Marker,
    Spoon,
    Bag,
    Knife,
    Ladle,
    /// A wooden spatula with a wide flat handle: the stirring tool for jaws that close no
    /// narrower than the spoon's and ladle's handles (see `ObjectStage::random_for_jaws`).
    Spatula,
    Pot,
    Pan,
    Tofu,
    Cake,
}

impl ObjectKind {
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Bowl => "bowl",
            ObjectKind::Cup => "cup",
            ObjectKind::Can => "can",
            ObjectKind::Banana => "banana",
            ObjectKind::Marker => "marker",
            ObjectKind::Spoon => "spoon",
            ObjectKind::Bag => "bag",
            ObjectKind::Knife => "knife",
            ObjectKind::Ladle => "ladle",
            ObjectKind::Spatula => "spatula",
            ObjectKind::Pot => "pot",
            ObjectKind::Pan => "pan",
            ObjectKind::Tofu => "tofu",
            ObjectKind::Cake => "cake",
        }
    }
}

/// A grasp bar on an object: its frame in the object frame (x along the bar, z out of the
/// surface, the hand's fingers pointing along −z) and its length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspBar {
    pub t_object_bar: Pose,
    pub length: f64,
}

/// A container's opening: a disc at `centre` (object frame) facing +z, of `radius`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opening {
    pub centre: Point3<f64>,
    pub radius: f64,
}

/// Length of a spatula's blade, metres.
const SPATULA_BLADE: f64 = 0.09;

/// One free object: its kind, its size and its mesh in its own frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeObject {
    pub kind: ObjectKind,
    /// Footprint radius (containers, cake) or half-width (the rest), metres.
    pub radius: f64,
    /// Height above the counter, metres.
    pub height: f64,
    /// Length along x of lying objects (cutlery, marker, banana, bag, tofu), metres.
    pub length: f64,
    pub mesh: Mesh,
}

impl FreeObject {
    /// A random object of `kind`, sized within the range of the real ones.
    pub fn random<R: Rng + ?Sized>(rng: &mut R, kind: ObjectKind) -> FreeObject {
        let colour = object_colour(rng);
        let material = |rgb: [f32; 3], amplitude: f32| {
            Material::new(
                rgb,
                Texture::Noise {
                    scale: 0.02,
                    amplitude,
                },
                labels::OBJECT,
            )
        };
        let plain = material(colour, 0.08);
        let metal = material([0.72, 0.73, 0.75], 0.05);
        let (radius, height, length, mesh) = match kind {
            ObjectKind::Bowl => {
                let (r, h) = (rng.random_range(0.06..0.08), rng.random_range(0.05..0.07));
                (r, h, 2.0 * r, Mesh::frustum(0.6 * r, r, h, 18, plain))
            }
            ObjectKind::Cup => {
                let (r, h) = (
                    rng.random_range(0.037..0.045),
                    rng.random_range(0.085..0.105),
                );
                let mut cup = Mesh::frustum(0.88 * r, r, h, 16, plain);
                let handle = Mesh::box_between(
                    Point3::new(r - 0.004, -0.006, 0.3 * h),
                    Point3::new(r + 0.022, 0.006, 0.8 * h),
                    plain,
                );
                cup.append(&handle);
                (r, h, 2.0 * r, cup)
            }
            ObjectKind::Can => {
                let (r, h) = (
                    rng.random_range(0.032..0.034),
                    rng.random_range(0.11..0.125),
                );
                (
                    r,
                    h,
                    2.0 * r,
                    Mesh::cylinder(r, h, 16, material(colour, 0.2)),
                )
            }
            ObjectKind::Pot => {
                let (r, h) = (rng.random_range(0.09..0.12), rng.random_range(0.1..0.14));
                let mut pot = Mesh::cylinder(r, h, 20, metal);
                for side in [-1.0, 1.0] {
                    pot.append(&Mesh::box_between(
                        Point3::new(side * r - 0.02, -0.015, 0.8 * h),
                        Point3::new(side * (r + 0.03), 0.015, 0.85 * h),
                        metal,
                    ));
                }
                (r, h, 2.0 * r, pot)
            }
            ObjectKind::Pan => {
                let (r, h) = (rng.random_range(0.1..0.13), rng.random_range(0.04..0.06));
                let mut pan = Mesh::cylinder(r, h, 20, material([0.15, 0.15, 0.16], 0.05));
                pan.append(&Mesh::box_between(
                    Point3::new(-0.012, r - 0.01, 0.75 * h),
                    Point3::new(0.012, r + 0.17, 0.75 * h + 0.012),
                    material([0.1, 0.1, 0.1], 0.05),
                ));
                (r, h, 2.0 * r, pan)
            }
            ObjectKind::Banana => {
                let (r, len) = (rng.random_range(0.016..0.02), rng.random_range(0.17..0.2));
                let yellow = material([0.86, 0.76, 0.2], 0.1);
                let mut banana = Mesh::new();
                for (k, x) in [-0.3, 0.0, 0.3].into_iter().enumerate() {
                    // The middle segment sits lower: the banana's curve.
                    let bow = if k == 1 { 0.0 } else { 0.012 };
                    let segment = Mesh::ellipsoid(Vector3::new(len / 5.0, r, r), 5, 10, yellow);
                    banana.append(&segment.transformed(&Pose::translation(x * len, 0.0, r + bow)));
                }
                (r, 2.0 * r + 0.012, len, banana)
            }
            ObjectKind::Marker => {
                let (r, len) = (0.009, rng.random_range(0.12..0.14));
                let body = Mesh::cylinder(r, len, 10, plain);
                let lying = Pose::from_parts(
                    Translation3::new(-len / 2.0, 0.0, r),
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2),
                );
                (r, 2.0 * r, len, body.transformed(&lying))
            }
            ObjectKind::Spoon => {
                let len = rng.random_range(0.16..0.19);
                let mut spoon = Mesh::box_between(
                    Point3::new(-len / 2.0, -0.006, 0.0),
                    Point3::new(len / 2.0 - 0.04, 0.006, 0.005),
                    metal,
                );
                let bowl = Mesh::ellipsoid(Vector3::new(0.025, 0.018, 0.007), 4, 10, metal);
                spoon.append(&bowl.transformed(&Pose::translation(len / 2.0 - 0.025, 0.0, 0.007)));
                (0.018, 0.014, len, spoon)
            }
            ObjectKind::Ladle => {
                let len = rng.random_range(0.28..0.32);
                let mut ladle = Mesh::box_between(
                    Point3::new(-len / 2.0, -0.008, 0.03),
                    Point3::new(len / 2.0 - 0.07, 0.008, 0.036),
                    metal,
                );
                let bowl = Mesh::ellipsoid(Vector3::new(0.04, 0.04, 0.03), 5, 12, metal);
                ladle.append(&bowl.transformed(&Pose::translation(len / 2.0 - 0.04, 0.0, 0.03)));
                (0.04, 0.06, len, ladle)
            }
            ObjectKind::Spatula => {
                // The widest real wooden spatulas: a flat handle 34–38 mm wide, 14 mm thick.
                let (len, half_width) =
                    (rng.random_range(0.28..0.32), rng.random_range(0.017..0.019));
                let wood = material([0.62, 0.45, 0.27], 0.12);
                let mut spatula = Mesh::box_between(
                    Point3::new(-len / 2.0, -half_width, 0.0),
                    Point3::new(len / 2.0 - SPATULA_BLADE, half_width, 0.014),
                    wood,
                );
                spatula.append(&Mesh::box_between(
                    Point3::new(len / 2.0 - SPATULA_BLADE, -0.03, 0.0),
                    Point3::new(len / 2.0, 0.03, 0.008),
                    wood,
                ));
                (0.03, 0.014, len, spatula)
            }
            ObjectKind::Knife => {
                let len = rng.random_range(0.26..0.3);
                let handle_len = 0.11;
                let mut knife = Mesh::box_between(
                    Point3::new(-len / 2.0, -0.011, 0.0),
                    Point3::new(-len / 2.0 + handle_len, 0.011, 0.02),
                    material([0.12, 0.1, 0.09], 0.05),
                );
                // The blade lies flat: its edge along −y, its spine along +y.
                knife.append(&Mesh::box_between(
                    Point3::new(-len / 2.0 + handle_len, -0.02, 0.008),
                    Point3::new(len / 2.0, 0.015, 0.01),
                    metal,
                ));
                (0.02, 0.02, len, knife)
            }
            ObjectKind::Bag => {
                let (len, half_depth, h) = (
                    rng.random_range(0.13..0.17),
                    rng.random_range(0.03..0.045),
                    rng.random_range(0.18..0.24),
                );
                let bag = Mesh::box_between(
                    Point3::new(-len / 2.0, -half_depth, 0.0),
                    Point3::new(len / 2.0, half_depth, h),
                    material(colour, 0.25),
                );
                (half_depth, h, len, bag)
            }
            ObjectKind::Tofu => {
                let (len, half, h) = (
                    rng.random_range(0.08..0.1),
                    rng.random_range(0.03..0.035),
                    rng.random_range(0.03..0.04),
                );
                let tofu = Mesh::box_between(
                    Point3::new(-len / 2.0, -half, 0.0),
                    Point3::new(len / 2.0, half, h),
                    material([0.93, 0.91, 0.84], 0.05),
                );
                (half, h, len, tofu)
            }
            ObjectKind::Cake => {
                let (r, h) = (rng.random_range(0.08..0.11), rng.random_range(0.06..0.08));
                (
                    r,
                    h,
                    2.0 * r,
                    Mesh::cylinder(r, h, 20, material([0.55, 0.33, 0.2], 0.12)),
                )
            }
        };
        FreeObject {
            kind,
            radius,
            height,
            length,
            mesh,
        }
    }

    /// The radius of a disc on the counter that holds the object's footprint.
    pub fn footprint(&self) -> f64 {
        match self.kind {
            ObjectKind::Pan => self.radius + 0.175,
            ObjectKind::Cup => self.radius + 0.025,
            ObjectKind::Pot => self.radius + 0.035,
            ObjectKind::Bowl | ObjectKind::Can | ObjectKind::Cake => self.radius,
            _ => (self.length / 2.0).hypot(self.radius),
        }
    }

    /// Where a hand holds the object. Upright objects are held from the side facing the object
    /// frame's +y (the frame is turned to face the person), lying ones from above at their
    /// handle; a pan by its handle, a bag pinched at its top edge.
    pub fn grasp_bar(&self) -> GraspBar {
        // x up, z along +y: a vertical bar on the +y side.
        let side =
            UnitQuaternion::from_basis_unchecked(&[Vector3::z(), Vector3::x(), Vector3::y()]);
        let (r, h, len) = (self.radius, self.height, self.length);
        let (position, rotation, bar) = match self.kind {
            ObjectKind::Cup | ObjectKind::Can => (Vector3::new(0.0, r, 0.5 * h), side, 0.6 * h),
            ObjectKind::Bowl | ObjectKind::Pot => (Vector3::new(0.0, r, 0.8 * h), side, 0.3 * h),
            ObjectKind::Pan => {
                // x along +y (the handle), z up.
                let along = UnitQuaternion::from_basis_unchecked(&[
                    Vector3::y(),
                    -Vector3::x(),
                    Vector3::z(),
                ]);
                (Vector3::new(0.0, r + 0.1, 0.75 * h + 0.012), along, 0.12)
            }
            ObjectKind::Bag => {
                // x along the top edge, z towards the person.
                let pinch = UnitQuaternion::from_basis_unchecked(&[
                    Vector3::x(),
                    -Vector3::z(),
                    Vector3::y(),
                ]);
                (Vector3::new(0.0, r, h - 0.03), pinch, 0.6 * len)
            }
            ObjectKind::Knife => (
                Vector3::new(-len / 2.0 + 0.055, 0.0, 0.02),
                UnitQuaternion::identity(),
                0.1,
            ),
            ObjectKind::Spoon | ObjectKind::Ladle | ObjectKind::Spatula => (
                Vector3::new(-len / 4.0, 0.0, h.min(0.036)),
                UnitQuaternion::identity(),
                0.1,
            ),
            ObjectKind::Marker | ObjectKind::Banana | ObjectKind::Tofu | ObjectKind::Cake => (
                Vector3::new(0.0, 0.0, h),
                UnitQuaternion::identity(),
                0.5 * len,
            ),
        };
        GraspBar {
            t_object_bar: Pose::from_parts(Translation3::from(position), rotation),
            length: bar,
        }
    }

    /// The opening of a container (bowl, cup, can, pot, pan), `None` for the rest.
    pub fn opening(&self) -> Option<Opening> {
        let rim = match self.kind {
            ObjectKind::Bowl | ObjectKind::Pot | ObjectKind::Pan => 0.92,
            ObjectKind::Cup => 0.85,
            ObjectKind::Can => 0.75,
            _ => return None,
        };
        Some(Opening {
            centre: Point3::new(0.0, 0.0, self.height),
            radius: rim * self.radius,
        })
    }

    /// The working point of a tool, object frame: the middle of a knife's edge, the bowl of a
    /// spoon or ladle.
    pub fn tip(&self) -> Option<Point3<f64>> {
        match self.kind {
            ObjectKind::Knife => Some(Point3::new(self.length / 2.0 - 0.07, -0.02, 0.009)),
            ObjectKind::Spoon => Some(Point3::new(self.length / 2.0 - 0.025, 0.0, 0.004)),
            ObjectKind::Ladle => Some(Point3::new(self.length / 2.0 - 0.04, 0.0, 0.0)),
            ObjectKind::Spatula => Some(Point3::new(self.length / 2.0 - 0.03, 0.0, 0.004)),
            _ => None,
        }
    }

    /// The object's mesh placed at `pose`, with its pixels labelled `label`.
    pub fn mesh_at(&self, pose: &Pose, label: u16) -> Mesh {
        let mut mesh = self.mesh.clone().transformed(pose);
        mesh.relabel(label);
        mesh
    }

    /// Whether a hand or a gripper may take the object by its surface point `p` (object frame):
    /// a knife, spoon or ladle by its handle, never its blade or bowl; a pan by its handle; a
    /// bag by its top band; a bowl or pot by its upper wall; the rest anywhere.
    pub fn graspable(&self, p: &Point3<f64>) -> bool {
        let (len, h) = (self.length, self.height);
        match self.kind {
            ObjectKind::Knife => p.x < -len / 2.0 + 0.11,
            ObjectKind::Spoon => p.x < len / 2.0 - 0.045,
            ObjectKind::Ladle => p.x < len / 2.0 - 0.08,
            ObjectKind::Spatula => p.x < len / 2.0 - SPATULA_BLADE,
            ObjectKind::Pan => p.y > self.radius,
            ObjectKind::Bag => p.z > h - 0.06,
            ObjectKind::Bowl | ObjectKind::Pot => p.z > 0.6 * h,
            _ => true,
        }
    }

    /// [`Self::mesh_at`], with the triangles of the graspable part labelled `graspable_label`.
    pub fn mesh_with_graspable(&self, pose: &Pose, label: u16, graspable_label: u16) -> Mesh {
        let mut mesh = self.mesh.clone();
        for triangle in &mut mesh.triangles {
            let [a, b, c] = triangle.indices.map(|i| mesh.positions[i as usize].coords);
            let centroid = Point3::from((a + b + c) / 3.0);
            triangle.material.label = if self.graspable(&centroid) {
                graspable_label
            } else {
                label
            };
        }
        mesh.transformed(pose)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    const ALL: [ObjectKind; 14] = [
        ObjectKind::Bowl,
        ObjectKind::Cup,
        ObjectKind::Can,
        ObjectKind::Banana,
        ObjectKind::Marker,
        ObjectKind::Spoon,
        ObjectKind::Bag,
        ObjectKind::Knife,
        ObjectKind::Ladle,
        ObjectKind::Spatula,
        ObjectKind::Pot,
        ObjectKind::Pan,
        ObjectKind::Tofu,
        ObjectKind::Cake,
    ];

    #[test]
    fn objects_stand_on_the_counter_at_their_real_size() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for kind in ALL {
            let object = FreeObject::random(&mut rng, kind);
            let (lo, hi) = object
                .mesh
                .positions
                .iter()
                .fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                    (lo.min(p.z), hi.max(p.z))
                });
            assert!(lo.abs() < 1e-9, "{kind:?} rests on z = 0, lowest at {lo}");
            assert!(
                (hi - object.height).abs() < 0.015,
                "{kind:?}: mesh top {hi}, height {}",
                object.height
            );
            let reach = object
                .mesh
                .positions
                .iter()
                .map(|p| p.coords.xy().norm())
                .fold(0.0, f64::max);
            assert!(reach <= object.footprint() + 1e-9, "{kind:?}: {reach}");
            assert!((0.01..0.35).contains(&object.length), "{kind:?}");
        }
    }

    #[test]
    fn grasp_bars_lie_on_the_object_and_face_outwards() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for kind in ALL {
            let object = FreeObject::random(&mut rng, kind);
            let bar = object.grasp_bar();
            let rotation = bar.t_object_bar.rotation;
            let out = rotation * Vector3::z();
            let centre = bar.t_object_bar.translation.vector;
            assert!(
                centre.xy().norm() <= object.footprint() + 1e-9
                    && (0.0..=object.height + 0.01).contains(&centre.z),
                "{kind:?}: the bar at {centre:?} is off the object"
            );
            // The approach comes from above or from the person's side, never from below.
            assert!(
                out.z > -1e-9 && (out.z > 0.5 || out.y > 0.5),
                "{kind:?}: {out:?}"
            );
            assert!((rotation.into_inner().norm() - 1.0).abs() < 1e-9);
        }
    }
}
