//! When an object skill counts as done, decided from the simulator's true state after every
//! step. The thresholds were set from the skills' definitions before any policy was evaluated
//! (`docs/OBJECT_SKILLS.md` states them), and they are not tuned to a policy's answer:
//!
//! - **picking**: the object is held at least [`PICK_LIFT`] above its start;
//! - **placing**: the object was let go and stands upright on the counter within
//!   [`PLACE_RADIUS`] of the goal spot;
//! - **pouring**: the held container is tilted at least [`POUR_TILT`] and its lip (the lowest
//!   point of its opening's rim, where the liquid leaves) lies above the target's opening;
//! - **cutting**: the held knife's edge has gone through at least [`CUT_DEPTH`] of the food's
//!   height, inside the food's outline, with the blade within [`CUT_PLANE`] of the cut plane
//!   the goal image shows;
//! - **stirring**: the held tool's tip has swept at least [`STIR_SWEEP`] around the container's
//!   centre without leaving the container.

use core::f64::consts::PI;

use nalgebra::{Point3, Vector3};
use zm_core::pose::Pose;
use zm_world::object::{FreeObject, ObjectKind, ObjectMotion, ObjectStage, Placed};
use zm_world::skill::ObjectSkill;

use super::object_scene::{ObjectScene, Release};

pub const PICK_LIFT: f64 = 0.10;
pub const PLACE_RADIUS: f64 = 0.05;
pub const POUR_TILT: f64 = PI / 4.0;
pub const CUT_DEPTH: f64 = 0.5;
pub const CUT_PLANE: f64 = PI / 9.0;
pub const STIR_SWEEP: f64 = 1.5 * PI;

/// Where an object skill stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectProgress {
    /// The skill's measure: lift (m), distance to the goal spot (m), tilt (rad), cut depth
    /// (fraction of the food's height), swept angle (rad).
    pub measure: f64,
    /// 0 at the start, 1 at the threshold.
    pub fraction: f64,
    pub success: bool,
}

/// The judge of one trial, carrying what the criteria accumulate (the deepest cut, the sweep).
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectJudge {
    deepest_cut: f64,
    sweep: f64,
    last_angle: Option<f64>,
    done: bool,
}

impl Default for ObjectJudge {
    fn default() -> Self {
        Self::new()
    }
}

impl ObjectJudge {
    pub fn new() -> Self {
        Self {
            deepest_cut: 0.0,
            sweep: 0.0,
            last_angle: None,
            done: false,
        }
    }

    /// Judges the scene after a step. Once succeeded, a trial stays succeeded.
    pub fn observe(&mut self, scene: &ObjectScene) -> ObjectProgress {
        let stage = &scene.stage;
        let held = scene.hold().is_some();
        let (measure, fraction, success) = match stage.skill {
            ObjectSkill::Picking => {
                let lift = scene.pose.translation.z - stage.held.pose.translation.z;
                (lift, lift / PICK_LIFT, held && lift >= PICK_LIFT)
            }
            ObjectSkill::Placing => {
                let goal = stage.held_pose_at(1.0).translation.vector;
                let start = stage.held.pose.translation.vector;
                let flat = |v: Vector3<f64>| v.xy().norm();
                let distance = flat(scene.pose.translation.vector - goal);
                let travel = flat(start - goal).max(PLACE_RADIUS);
                let standing = scene.released() == Some(Release::Resting);
                let fraction =
                    (1.0 - distance / travel).max(0.0) * if standing { 1.0 } else { 0.9 };
                (distance, fraction, standing && distance <= PLACE_RADIUS)
            }
            ObjectSkill::Pouring => {
                let tilt = (scene.pose.rotation * Vector3::z()).angle(&Vector3::z());
                let over = stage
                    .companion
                    .as_ref()
                    .is_some_and(|target| lip_over(&stage.held.object, &scene.pose, target));
                let fraction = (tilt / POUR_TILT).min(1.0) * if over { 1.0 } else { 0.5 };
                (tilt, fraction, held && over && tilt >= POUR_TILT)
            }
            ObjectSkill::Cutting => {
                if let (Some(food), ObjectMotion::Cut { above, .. }) =
                    (&stage.companion, &stage.motion)
                {
                    let normal = scene.pose.rotation * Vector3::z();
                    let goal_normal = above.rotation * Vector3::z();
                    let angle = normal.dot(&goal_normal).abs().min(1.0).acos();
                    if held && angle <= CUT_PLANE {
                        let depth = edge_depth(&stage.held.object, &scene.pose, food);
                        self.deepest_cut = self.deepest_cut.max(depth);
                    }
                }
                let cut = self.deepest_cut;
                (cut, cut / CUT_DEPTH, held && cut >= CUT_DEPTH)
            }
            ObjectSkill::Stirring => {
                self.stir(stage, &scene.pose, held);
                let swept = self.sweep.abs();
                (swept, swept / STIR_SWEEP, held && swept >= STIR_SWEEP)
            }
        };
        self.done |= success;
        ObjectProgress {
            measure,
            fraction: if self.done {
                1.0
            } else {
                fraction.clamp(0.0, 1.0)
            },
            success: self.done,
        }
    }

    /// Adds the tip's turn about the container's centre since the last step; leaving the
    /// container starts the sweep again.
    fn stir(&mut self, stage: &ObjectStage, pose: &Pose, held: bool) {
        let (Some(container), Some(tip)) = (&stage.companion, stage.held.object.tip()) else {
            return;
        };
        let tip = pose * tip;
        let centre = container.pose.translation.vector;
        let radius = container
            .object
            .opening()
            .map_or(container.object.radius, |o| o.radius);
        let offset = tip.coords - centre;
        let inside = held
            && offset.xy().norm() <= radius
            && (0.0..=container.object.height).contains(&offset.z);
        if !inside {
            self.sweep = 0.0;
            self.last_angle = None;
            return;
        }
        let angle = offset.y.atan2(offset.x);
        if let Some(last) = self.last_angle {
            let mut delta = angle - last;
            while delta > PI {
                delta -= 2.0 * PI;
            }
            while delta < -PI {
                delta += 2.0 * PI;
            }
            self.sweep += delta;
        }
        self.last_angle = Some(angle);
    }
}

/// Whether the held container's lip lies above the target's opening.
fn lip_over(held: &FreeObject, pose: &Pose, target: &Placed) -> bool {
    let (Some(mouth), Some(target_mouth)) = (held.opening(), target.object.opening()) else {
        return false;
    };
    let lip = (0..36)
        .map(|k| {
            let a = 2.0 * PI * k as f64 / 36.0;
            pose * (mouth.centre + Vector3::new(a.cos(), a.sin(), 0.0) * mouth.radius)
        })
        .min_by(|a, b| a.z.total_cmp(&b.z))
        .unwrap_or(Point3::origin());
    let centre = target.pose * target_mouth.centre;
    (lip.coords - centre.coords).xy().norm() <= target_mouth.radius && lip.z > centre.z
}

/// How far the knife's edge reaches below the food's top, as a fraction of its height, at the
/// deepest edge point inside the food's outline.
fn edge_depth(knife: &FreeObject, pose: &Pose, food: &Placed) -> f64 {
    let Some(edge_middle) = knife.tip() else {
        return 0.0;
    };
    let blade = [-knife.length / 2.0 + 0.11, knife.length / 2.0];
    let top = food.pose.translation.z + food.object.height;
    let to_food = food.pose.inverse();
    (0..=12)
        .map(|k| {
            let x = blade[0] + (blade[1] - blade[0]) * k as f64 / 12.0;
            pose * Point3::new(x, edge_middle.y, edge_middle.z)
        })
        .filter(|p| inside_outline(&food.object, &(to_food * p)))
        .map(|p| (top - p.z) / food.object.height)
        .fold(0.0, f64::max)
}

fn inside_outline(food: &FreeObject, p: &Point3<f64>) -> bool {
    match food.kind {
        ObjectKind::Cake => p.coords.xy().norm() <= food.radius,
        _ => p.x.abs() <= food.length / 2.0 && p.y.abs() <= food.radius,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gripper::GripperGeometry;
    use crate::sim::object_placement::nominal_object_grasps;
    use crate::sim::object_scene::Closing;
    use rand::SeedableRng;
    use zm_world::object::StageArea;

    const SKILLS: [ObjectSkill; 5] = ObjectSkill::ALL;

    fn scene(skill: ObjectSkill, seed: u64) -> ObjectScene {
        let area = StageArea {
            x: [0.1, 1.9],
            y: [-0.3, -0.12],
            z: 0.9,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let stage = ObjectStage::random(&mut rng, skill, &area);
        ObjectScene::new(&mut rng, stage, area.z)
    }

    /// Takes the object with the nominal grasp and moves it along its staged path.
    fn follow_path(scene: &mut ObjectScene, judge: &mut ObjectJudge, to: f64) -> ObjectProgress {
        let grasp = nominal_object_grasps(scene, &GripperGeometry::default())[0];
        let t_world_tcp = scene.pose * grasp;
        scene.take(&t_world_tcp);
        let mut last = judge.observe(scene);
        for k in 1..=200 {
            let pose = scene.stage.held_pose_at(to * k as f64 / 200.0);
            let tcp = pose * grasp;
            let carried = scene
                .carried_to(&tcp)
                .expect("the path keeps off the counter");
            scene.move_to(carried);
            last = judge.observe(scene);
        }
        last
    }

    #[test]
    fn the_staged_human_path_meets_its_skills_criterion_and_standing_still_does_not() {
        for skill in SKILLS {
            for seed in 0..10 {
                let mut still = scene(skill, seed);
                let mut judge = ObjectJudge::new();
                still.take(&still.pose.clone());
                let held_still = judge.observe(&still);
                still.let_go();
                let let_go = judge.observe(&still);
                assert!(
                    !held_still.success && !let_go.success,
                    "{skill:?} seed {seed}: standing still succeeded"
                );
                let mut moved = scene(skill, seed);
                let mut judge = ObjectJudge::new();
                let halfway = follow_path(&mut moved, &mut judge, 0.3);
                assert!(
                    !halfway.success || skill == ObjectSkill::Picking,
                    "{skill:?} seed {seed}: done at 30 % of the path: {halfway:?}"
                );
                let mut moved = scene(skill, seed);
                let mut judge = ObjectJudge::new();
                let mut end = follow_path(&mut moved, &mut judge, 1.0);
                if skill == ObjectSkill::Placing {
                    assert!(!end.success, "placing succeeds only once let go");
                    moved.let_go();
                    end = judge.observe(&moved);
                }
                assert!(
                    end.success,
                    "{skill:?} seed {seed} ({:?}): {end:?}",
                    moved.stage.held.object.kind
                );
            }
        }
    }

    #[test]
    fn an_object_let_go_from_high_is_dropped_not_placed() {
        let mut placing = scene(ObjectSkill::Placing, 3);
        let mut judge = ObjectJudge::new();
        follow_path(&mut placing, &mut judge, 1.0);
        let raised = Pose::translation(0.0, 0.0, 0.1) * placing.pose;
        placing.move_to(raised);
        placing.let_go();
        assert!(matches!(placing.released(), Some(Release::Dropped { .. })));
        assert!(!judge.observe(&placing).success);
    }

    #[test]
    fn a_knife_taken_by_its_blade_slips_and_by_its_handle_holds() {
        let knife = scene(ObjectSkill::Cutting, 1);
        let gripper = GripperGeometry::default();
        let handle = knife.pose * nominal_object_grasps(&knife, &gripper)[0];
        assert!(matches!(
            knife.closing(&gripper, &handle, gripper.max_width),
            Closing::Held { .. }
        ));
        // The same grasp slid 12 cm along the knife, onto the blade.
        let along = knife.pose.rotation * Vector3::x() * 0.12;
        let blade = Pose::translation(along.x, along.y, along.z) * handle;
        assert!(
            matches!(
                knife.closing(&gripper, &blade, gripper.max_width),
                Closing::OffGraspable { .. }
            ),
            "{:?}",
            knife.closing(&gripper, &blade, gripper.max_width)
        );
        // Far from the knife, the jaws close on nothing.
        let away = Pose::translation(0.0, 0.0, 0.3) * handle;
        assert_eq!(
            knife.closing(&gripper, &away, gripper.max_width),
            Closing::Nothing
        );
    }

    #[test]
    fn the_stir_sweep_starts_again_when_the_tip_leaves_the_container() {
        let mut stir = scene(ObjectSkill::Stirring, 2);
        let mut judge = ObjectJudge::new();
        let partway = follow_path(&mut stir, &mut judge, 0.8);
        assert!(partway.measure > 0.5, "{partway:?}");
        let lifted = Pose::translation(0.0, 0.0, 0.3) * stir.pose;
        stir.move_to(lifted);
        assert_eq!(judge.observe(&stir).measure, 0.0);
    }
}
