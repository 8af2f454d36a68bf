//! Staging an object skill: which object the hand holds, what stands beside it (the container
//! poured into or stirred, the food cut), where they stand on the counter, and the path of the
//! held object through the skill. The generator films a person following the path; the
//! simulator stages the same scene for the robot and judges it by the same geometry.
//!
//! The motions, for the manipulation phase `s ∈ [0, 1]` (each segment minimum-jerk):
//! - **picking**: lift 10–25 cm, drifting a little and turning a little;
//! - **placing**: carry 15–35 cm in an arc to a goal spot, lower onto it;
//! - **pouring**: carry the opening above the target's, then tilt 60–120° about the horizontal
//!   axis across the direction to the target, pivoting on the leading rim;
//! - **cutting**: bring the knife's edge above the food in a vertical plane set by the food's
//!   pose (across its long axis, leaning up to 15°), then one downward stroke through it;
//! - **stirring**: lower the tool's tip into the container, then 1.5–2 circles near its bottom,
//!   the tool's lean sweeping round with the tip.

use core::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rand::seq::IndexedRandom;

use super::shape::{FreeObject, ObjectKind};
use crate::motion::{interpolate_pose, min_jerk};
use crate::skill::ObjectSkill;
use zm_core::pose::Pose;

/// The counter strip a staged scene stands on: `x` and `y` ranges at height `z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageArea {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub z: f64,
}

/// An object standing still during the skill.
#[derive(Debug, Clone, PartialEq)]
pub struct Placed {
    pub object: FreeObject,
    pub pose: Pose,
}

/// One staged object skill.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectStage {
    pub skill: ObjectSkill,
    /// The object the hand holds, at its start pose.
    pub held: Placed,
    /// The container poured into or stirred, or the food cut.
    pub companion: Option<Placed>,
    pub motion: ObjectMotion,
}

/// The path of the held object through the manipulation.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectMotion {
    /// Straight to `end` (picking), or in an arc `arc` metres high (placing).
    Carry { end: Pose, arc: f64 },
    /// Carry to `over`, then tilt by `angle` about `axis` through the world point `pivot`.
    Pour {
        over: Pose,
        pivot: Point3<f64>,
        axis: Unit<Vector3<f64>>,
        angle: f64,
    },
    /// Carry to `above` (the edge over the food), then move down by `depth`.
    Cut { above: Pose, depth: f64 },
    /// Carry the tip (object point `tip`, `reach` from the grip) above `centre`, lower it, then
    /// circle `turns` times at `radius`, the tool leaning `lean` from vertical towards
    /// `heading`.
    Stir {
        centre: Point3<f64>,
        radius: f64,
        turns: f64,
        lean: f64,
        heading: f64,
        tip: Point3<f64>,
        reach: f64,
    },
}

/// The fraction of the manipulation spent carrying before the skill's own movement.
const CARRY: f64 = 0.45;

/// How high a lying tool (a knife, a spoon, a ladle) is lifted on its way to its working pose.
const CUT_LIFT: f64 = 0.08;

impl ObjectMotion {
    /// The held object's world pose at `s ∈ [0, 1]` of the manipulation, from `start`.
    pub fn pose_at(&self, start: &Pose, s: f64) -> Pose {
        let s = s.clamp(0.0, 1.0);
        let phase = |from: f64, to: f64| min_jerk((s - from) / (to - from));
        match self {
            ObjectMotion::Carry { end, arc } => {
                let m = min_jerk(s);
                let mut pose = interpolate_pose(start, end, m);
                pose.translation.vector.z += 4.0 * arc * m * (1.0 - m);
                pose
            }
            ObjectMotion::Pour {
                over,
                pivot,
                axis,
                angle,
            } => {
                let carried = interpolate_pose(start, over, phase(0.0, CARRY));
                let tilt = UnitQuaternion::from_axis_angle(axis, angle * phase(CARRY, 1.0));
                let about = Pose::from_parts(Translation3::from(pivot.coords), tilt)
                    * Pose::translation(-pivot.x, -pivot.y, -pivot.z);
                about * carried
            }
            ObjectMotion::Cut { above, depth } => {
                // Lifted clear of the counter while it turns edge-down.
                let m = phase(0.0, CARRY);
                let mut pose = interpolate_pose(start, above, m);
                pose.translation.vector.z += 4.0 * CUT_LIFT * m * (1.0 - m);
                pose.translation.vector.z -= depth * phase(CARRY, 1.0);
                pose
            }
            ObjectMotion::Stir {
                centre,
                radius,
                turns,
                lean,
                heading,
                tip,
                reach,
            } => {
                // The tool swings about the hand as the tip circles (a cone, without the wrist
                // twisting round): the grip stays where it was when the tip first touched down.
                let rest = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), *heading)
                    * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2 - lean);
                let rest_direction = rest * Vector3::x();
                let tip_at = |angle: f64| {
                    centre.coords + Vector3::new(angle.cos(), angle.sin(), 0.0) * *radius
                };
                let grip = tip_at(0.0) - rest_direction * *reach;
                let stir_at = |angle: f64, lift: f64| {
                    let at = tip_at(angle) + Vector3::z() * lift;
                    let direction = (at - grip - Vector3::z() * lift).normalize();
                    let swing = UnitQuaternion::rotation_between(&rest_direction, &direction)
                        .unwrap_or_else(UnitQuaternion::identity);
                    let rotation = swing * rest;
                    Pose::from_parts(Translation3::from(at - rotation * tip.coords), rotation)
                };
                let lower = 0.25;
                if s < lower {
                    // Lifted clear of the counter while it turns upright.
                    let m = min_jerk(s / lower);
                    let mut pose = interpolate_pose(start, &stir_at(0.0, 0.06), m);
                    pose.translation.vector.z += 4.0 * CUT_LIFT * m * (1.0 - m);
                    pose
                } else if s < 0.35 {
                    interpolate_pose(&stir_at(0.0, 0.06), &stir_at(0.0, 0.0), phase(lower, 0.35))
                } else {
                    stir_at(TAU * turns * phase(0.35, 1.0), 0.0)
                }
            }
        }
    }
}

/// What the hand may hold for a skill.
fn held_kinds(skill: ObjectSkill) -> &'static [ObjectKind] {
    match skill {
        ObjectSkill::Pouring => &[ObjectKind::Cup, ObjectKind::Bowl, ObjectKind::Can],
        ObjectSkill::Picking | ObjectSkill::Placing => &[
            ObjectKind::Bowl,
            ObjectKind::Cup,
            ObjectKind::Can,
            ObjectKind::Banana,
            ObjectKind::Marker,
            ObjectKind::Spoon,
            ObjectKind::Bag,
        ],
        ObjectSkill::Cutting => &[ObjectKind::Knife],
        ObjectSkill::Stirring => &[ObjectKind::Ladle, ObjectKind::Spoon],
    }
}

/// The widest handle of the usual stirring tools (the ladle's), metres.
const STIRRING_HANDLE: f64 = 0.016;

/// What stands beside the held object, if anything.
fn companion_kinds(skill: ObjectSkill) -> &'static [ObjectKind] {
    match skill {
        ObjectSkill::Pouring => &[ObjectKind::Bowl, ObjectKind::Pot, ObjectKind::Pan],
        ObjectSkill::Cutting => &[ObjectKind::Tofu, ObjectKind::Banana, ObjectKind::Cake],
        ObjectSkill::Stirring => &[ObjectKind::Pot, ObjectKind::Pan],
        ObjectSkill::Picking | ObjectSkill::Placing => &[],
    }
}

impl ObjectStage {
    /// A random staging of `skill` on `area`. The objects face the person (at +y); the
    /// companion stands 20–35 cm to the left or right of the held object.
    pub fn random<R: Rng + ?Sized>(rng: &mut R, skill: ObjectSkill, area: &StageArea) -> Self {
        Self::random_for_jaws(rng, skill, area, 0.0)
    }

    /// [`ObjectStage::random`] for a gripper whose jaws close no narrower than `narrowest`
    /// (metres): where the skill's usual objects are all too thin for such jaws and a real one
    /// of the same use is wide enough, that one is held instead. So a stirring robot with
    /// jaws that stop at 30 mm (WidowX) takes a wooden spatula with a 34–38 mm handle, not a
    /// spoon (12 mm) or a ladle (16 mm). Other skills keep their objects; those too thin for
    /// the jaws are left to the caller's fit check.
    pub fn random_for_jaws<R: Rng + ?Sized>(
        rng: &mut R,
        skill: ObjectSkill,
        area: &StageArea,
        narrowest: f64,
    ) -> Self {
        let kinds = match skill {
            ObjectSkill::Stirring if narrowest > STIRRING_HANDLE => &[ObjectKind::Spatula],
            _ => held_kinds(skill),
        };
        let held_kind = *kinds.choose(rng).unwrap_or(&ObjectKind::Cup);
        let held = FreeObject::random(rng, held_kind);
        let companion = companion_kinds(skill)
            .choose(rng)
            .map(|&kind| FreeObject::random(rng, kind));
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let gap = rng.random_range(0.2..0.35);
        let span = gap + companion.as_ref().map_or(0.0, |c| c.footprint());
        let margin = held.footprint() + 0.02;
        let x_lo = area.x[0] + margin + if side < 0.0 { span } else { 0.0 };
        let x_hi = area.x[1] - margin - if side > 0.0 { span } else { 0.0 };
        let x = if x_lo < x_hi {
            rng.random_range(x_lo..x_hi)
        } else {
            (area.x[0] + area.x[1]) / 2.0
        };
        let y = rng.random_range(area.y[0]..area.y[1]);
        let yaw = |rng: &mut R, spread: f64| {
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-spread..spread))
        };
        let held_pose = Pose::from_parts(Translation3::new(x, y, area.z), yaw(rng, 0.35));
        let companion = companion.map(|object| {
            let at = Translation3::new(x + side * gap, y + rng.random_range(-0.04..0.04), area.z);
            let turn = if object.kind == ObjectKind::Pan {
                0.5
            } else {
                PI
            };
            Placed {
                object,
                pose: Pose::from_parts(at, yaw(rng, turn)),
            }
        });
        let held = Placed {
            object: held,
            pose: held_pose,
        };
        let motion = match skill {
            ObjectSkill::Picking => pick_motion(rng, &held),
            ObjectSkill::Placing => place_motion(rng, &held, area),
            ObjectSkill::Pouring => pour_motion(rng, &held, companion.as_ref(), side),
            ObjectSkill::Cutting => cut_motion(rng, &held, companion.as_ref()),
            ObjectSkill::Stirring => stir_motion(rng, &held, companion.as_ref()),
        };
        ObjectStage {
            skill,
            held,
            companion,
            motion,
        }
    }

    /// The held object's world pose at `s` of the manipulation.
    pub fn held_pose_at(&self, s: f64) -> Pose {
        self.motion.pose_at(&self.held.pose, s)
    }
}

fn pick_motion<R: Rng + ?Sized>(rng: &mut R, held: &Placed) -> ObjectMotion {
    let lift = Vector3::new(
        rng.random_range(-0.03..0.03),
        rng.random_range(0.0..0.04),
        rng.random_range(0.1..0.25),
    );
    let turn = UnitQuaternion::from_euler_angles(
        rng.random_range(-0.1..0.1),
        rng.random_range(-0.1..0.1),
        rng.random_range(-0.2..0.2),
    );
    let end = Pose::from_parts(
        Translation3::from(held.pose.translation.vector + lift),
        turn * held.pose.rotation,
    );
    ObjectMotion::Carry { end, arc: 0.0 }
}

fn place_motion<R: Rng + ?Sized>(rng: &mut R, held: &Placed, area: &StageArea) -> ObjectMotion {
    let start = held.pose.translation.vector;
    let margin = held.object.footprint();
    let mut goal = start;
    for _ in 0..16 {
        let direction = rng.random_range(0.0..TAU);
        let distance = rng.random_range(0.15..0.35);
        let candidate = start + Vector3::new(direction.cos(), direction.sin(), 0.0) * distance;
        if (area.x[0] + margin..area.x[1] - margin).contains(&candidate.x)
            && (area.y[0] - 0.1..area.y[1]).contains(&candidate.y)
        {
            goal = candidate;
            break;
        }
    }
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-0.5..0.5));
    let end = Pose::from_parts(Translation3::from(goal), turn * held.pose.rotation);
    ObjectMotion::Carry {
        end,
        arc: rng.random_range(0.05..0.1),
    }
}

fn pour_motion<R: Rng + ?Sized>(
    rng: &mut R,
    held: &Placed,
    target: Option<&Placed>,
    side: f64,
) -> ObjectMotion {
    let (Some(target), Some(mouth)) = (target, held.object.opening()) else {
        return pick_motion(rng, held);
    };
    let target_mouth = target
        .object
        .opening()
        .map_or(target.object.height, |o| o.centre.z);
    let towards = Vector3::x() * side;
    // Held upright above the target, its opening's leading rim just past the target's centre.
    let hover = rng.random_range(0.05..0.1);
    let over_at = target.pose.translation.vector
        - towards * (mouth.radius + rng.random_range(0.0..0.3) * target.object.radius)
        + Vector3::z() * (target_mouth + hover - mouth.centre.z);
    // A container taller than the target's rim and the hover is held clear of the counter.
    let lowest = held.pose.translation.z + 0.01;
    let over = Pose::from_parts(
        Translation3::new(over_at.x, over_at.y, over_at.z.max(lowest)),
        held.pose.rotation,
    );
    let pivot = over
        * Point3::from(mouth.centre.coords + held.pose.rotation.inverse() * towards * mouth.radius);
    let axis = Unit::new_normalize(Vector3::z().cross(&towards));
    ObjectMotion::Pour {
        over,
        pivot,
        axis,
        angle: rng.random_range(60f64..120.0).to_radians(),
    }
}

fn cut_motion<R: Rng + ?Sized>(rng: &mut R, held: &Placed, food: Option<&Placed>) -> ObjectMotion {
    let (Some(food), Some(edge)) = (food, held.object.tip()) else {
        return pick_motion(rng, held);
    };
    let food_yaw = food.pose.rotation.euler_angles().2;
    // Across a long food, any direction through a round one.
    let across = if food.object.kind == ObjectKind::Cake {
        rng.random_range(-PI..PI)
    } else {
        food_yaw + FRAC_PI_2 + rng.random_range(-0.35..0.35)
    };
    let lean = rng.random_range(-0.26..0.26);
    // Blade vertical (edge down: knife y → world z), along `across`, leaning about its length.
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), across)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2 + lean);
    let along = rng.random_range(-0.25..0.25) * food.object.length.min(2.0 * food.object.radius);
    let long_axis = food.pose.rotation * Vector3::x();
    let top = food.pose.translation.vector
        + long_axis * along
        + Vector3::z() * (food.object.height + rng.random_range(0.02..0.04));
    let above = Pose::from_parts(Translation3::from(top - rotation * edge.coords), rotation);
    let depth = top.z - (food.pose.translation.vector.z + 0.003);
    ObjectMotion::Cut { above, depth }
}

fn stir_motion<R: Rng + ?Sized>(
    rng: &mut R,
    held: &Placed,
    container: Option<&Placed>,
) -> ObjectMotion {
    let (Some(container), Some(tip)) = (container, held.object.tip()) else {
        return pick_motion(rng, held);
    };
    let bottom = if container.object.kind == ObjectKind::Pan {
        0.012
    } else {
        0.03
    };
    let lean = rng.random_range(0.25..0.5);
    // The handle leans back towards the person (+y).
    let heading = -FRAC_PI_2 + rng.random_range(-0.3..0.3);
    // The tool's bowl reaches below its tip when it leans: the tip circles that much higher, so
    // the tool grazes the container's bottom rather than passing through it.
    let rest = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2 - lean);
    let below_tip = held
        .object
        .mesh
        .positions
        .iter()
        .map(|p| -(rest * (p - tip)).z)
        .fold(0.0, f64::max);
    let centre = Point3::from(
        container.pose.translation.vector + Vector3::z() * (bottom + below_tip + 0.004),
    );
    ObjectMotion::Stir {
        centre,
        radius: rng.random_range(0.3..0.6) * container.object.radius,
        turns: rng.random_range(1.5..2.0),
        lean,
        heading,
        tip,
        reach: (tip - Point3::from(held.object.grasp_bar().t_object_bar.translation.vector)).norm(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn narrow_jaws_stir_with_a_wide_handled_spatula_and_wide_jaws_keep_the_usual_tools() {
        let area = StageArea {
            x: [0.1, 1.9],
            y: [-0.3, -0.12],
            z: 0.9,
        };
        for seed in 0..20 {
            let draw = |narrowest: f64| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                ObjectStage::random_for_jaws(&mut rng, ObjectSkill::Stirring, &area, narrowest)
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let usual = ObjectStage::random(&mut rng, ObjectSkill::Stirring, &area);
            assert_eq!(draw(0.0), usual, "jaws that close fully change nothing");
            assert!(matches!(
                usual.held.object.kind,
                ObjectKind::Spoon | ObjectKind::Ladle
            ));
            let narrow = draw(0.03);
            assert_eq!(narrow.held.object.kind, ObjectKind::Spatula);
            // The handle, across the jaws (object y), is wider than the 30 mm jaws.
            let object = &narrow.held.object;
            let width = object
                .mesh
                .positions
                .iter()
                .filter(|p| object.graspable(p))
                .map(|p| p.y)
                .fold([f64::MAX, f64::MIN], |[lo, hi], y| [lo.min(y), hi.max(y)]);
            assert!(width[1] - width[0] >= 0.034, "{width:?}");
            assert!(matches!(narrow.motion, ObjectMotion::Stir { .. }));
        }
    }

    #[test]
    fn no_staged_path_takes_the_held_object_through_the_counter() {
        let area = StageArea {
            x: [0.1, 1.9],
            y: [-0.3, -0.12],
            z: 0.9,
        };
        for skill in ObjectSkill::ALL {
            for seed in 0..40 {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let stage = ObjectStage::random(&mut rng, skill, &area);
                let lowest = (0..=100)
                    .map(|k| {
                        let pose = stage.held_pose_at(k as f64 / 100.0);
                        stage
                            .held
                            .object
                            .mesh
                            .positions
                            .iter()
                            .map(|p| (pose * p).z)
                            .fold(f64::MAX, f64::min)
                    })
                    .fold(f64::MAX, f64::min);
                assert!(
                    lowest >= area.z - 0.002,
                    "{skill:?} seed {seed} ({:?}): {:.1} mm below the counter",
                    stage.held.object.kind,
                    1e3 * (area.z - lowest)
                );
            }
        }
    }
}
