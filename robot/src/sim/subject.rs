//! What a simulated trial acts on: an articulated part (a drawer or a door, held by its handle)
//! or a free object (the object skills), and how each kind of trial is set up from the seed.

use rand::Rng;
use rand::seq::IndexedRandom;
use zm_world::object::{ObjectStage, StageArea};
use zm_world::render::Mesh;
use zm_world::scene::{Kitchen, KitchenState, PartKind};
use zm_world::skill::ObjectSkill;

use super::hold::Hold;
use super::object_placement::{fits, random_object_placement};
use super::object_scene::ObjectScene;
use super::object_task::{ObjectJudge, ObjectProgress};
use super::placement::{Placement, random_placement};
use super::sim_robot::{SimConfig, SimError};
use super::task::SimTask;
use crate::safety::SafetyLimits;

/// How many stagings are drawn for an object skill before giving up on finding an object the
/// arm's gripper can take.
const STAGE_TRIES: usize = 40;

/// The trial's subject and its state.
#[derive(Debug, Clone)]
pub enum Subject {
    Part {
        task: SimTask,
        hold: Option<Hold>,
    },
    Object {
        scene: Box<ObjectScene>,
        judge: ObjectJudge,
        progress: ObjectProgress,
    },
}

/// A part trial: a part of the skill's kind, its start and goal, a reachable placement.
pub fn part_trial<R: Rng + ?Sized>(
    rng: &mut R,
    kitchen: &Kitchen,
    kind: PartKind,
    config: &SimConfig,
) -> Result<(Subject, Placement, KitchenState, Mesh), SimError> {
    let part = *kitchen
        .parts_of_kind(kind)
        .choose(rng)
        .ok_or(SimError::NoPart(kind, config.skill))?;
    let the_part = &kitchen.parts[part];
    let task = SimTask::random(
        rng,
        config.skill,
        part,
        kind,
        &the_part.joint,
        config.success_fraction,
    );
    let limits = SafetyLimits::for_arm(&config.arm);
    let placement = random_placement(
        rng,
        the_part,
        &task,
        &config.arm,
        &limits,
        config.placement_tries,
    )
    .ok_or(SimError::NoPlacement(config.placement_tries))?;
    let mut state = kitchen.rest_state();
    state.set(part, task.q_start);
    let mut goal_state = state.clone();
    goal_state.set(part, task.q_goal);
    let goal_scene = kitchen.mesh(&goal_state);
    Ok((
        Subject::Part { task, hold: None },
        placement,
        state,
        goal_scene,
    ))
}

/// An object trial: the skill staged on the counter strip in front of the robot with an object
/// the arm's gripper can take, and a reachable placement. The goal scene shows the objects
/// where the staged path ends.
pub fn object_trial<R: Rng + ?Sized>(
    rng: &mut R,
    kitchen: &Kitchen,
    skill: ObjectSkill,
    config: &SimConfig,
) -> Result<(Subject, Placement, KitchenState, Mesh), SimError> {
    let layout = &kitchen.layout;
    // The strip the generator's person works on.
    let area = StageArea {
        x: [0.1, layout.length - 0.1],
        y: [-0.3, -0.12],
        z: layout.counter_height,
    };
    let scene = (0..STAGE_TRIES)
        .map(|_| {
            let stage =
                ObjectStage::random_for_jaws(rng, skill, &area, config.arm.gripper_width[0]);
            ObjectScene::new(rng, stage, area.z)
        })
        .find(|scene| fits(scene, &config.gripper, &config.arm))
        .ok_or(SimError::NothingToGrasp(config.skill, STAGE_TRIES))?;
    let limits = SafetyLimits::for_arm(&config.arm);
    let placement = random_object_placement(
        rng,
        &scene,
        &config.gripper,
        &config.arm,
        &limits,
        config.placement_tries,
    )
    .ok_or(SimError::NoPlacement(config.placement_tries))?;
    let state = kitchen.rest_state();
    let mut goal_scene = kitchen.mesh(&state);
    goal_scene.append(&scene.mesh_with_held_at(&scene.stage.held_pose_at(1.0)));
    let mut judge = ObjectJudge::new();
    let progress = judge.observe(&scene);
    Ok((
        Subject::Object {
            scene: Box::new(scene),
            judge,
            progress,
        },
        placement,
        state,
        goal_scene,
    ))
}
