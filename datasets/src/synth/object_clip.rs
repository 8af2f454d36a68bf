//! Planning a clip of an object skill: a free object (and what stands beside it) staged on the
//! counter ([`zm_world::object`]), a hand that reaches it from above and in front, grasps it
//! where a person would, and moves it along the skill's path. Placing ends with the hand letting
//! go; the other skills end holding the object. The frames, camera, detector and narration are
//! laid out as for the articulated skills ([`super::clip::assemble`]).

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::clip::{
    ClipPlan, ClipScene, HandKeyframe, Subject, Timeline, assemble, random_camera, random_grip,
};
use super::hand_model::{GRASP_POINT, HandModel};
use super::{SynthConfig, SynthError, SynthSkill};
use crate::hands::{CONTACT_NONE, CONTACT_PORTABLE};
use zm_core::pose::Pose;
use zm_world::camera_motion::{HeadMotion, egocentric_eye, gaussian_vector};
use zm_world::motion::{interpolate_pose, min_jerk};
use zm_world::object::{ObjectStage, StageArea};
use zm_world::scene::Kitchen;
use zm_world::skill::ObjectSkill;

/// Plans clip `index` of an object skill, continuing `rng` after the kitchen.
pub(super) fn plan(
    config: &SynthConfig,
    index: usize,
    mut rng: ChaCha8Rng,
    kitchen: Kitchen,
    skill: SynthSkill,
    object_skill: ObjectSkill,
) -> Result<ClipPlan, SynthError> {
    let layout = &kitchen.layout;
    // The strip of counter a person standing in front works on.
    let area = StageArea {
        x: [0.1, layout.length - 0.1],
        y: [-0.3, -0.12],
        z: layout.counter_height,
    };
    let stage = ObjectStage::random(&mut rng, object_skill, &area);
    let hand = HandModel::random(&mut rng);
    let bar = stage.held.object.grasp_bar();
    let t_object_wrist = bar.t_object_bar * random_grip(&mut rng, bar.length);
    let timeline = Timeline::random(&mut rng, config);
    let keyframes = keyframes(&mut rng, &stage, &t_object_wrist, &timeline);
    let camera = random_camera(&mut rng, config.image_size);
    let head = random_head(&mut rng, &stage, &keyframes, timeline.total());
    let look_start = stage.held.pose.translation.vector;
    let clip = ClipScene {
        kitchen,
        subject: Subject::Object(Box::new(stage)),
        hand,
        camera,
        head,
        look_start,
    };
    Ok(assemble(
        config, index, &mut rng, skill, clip, &keyframes, &timeline,
    ))
}

fn keyframes<R: Rng + ?Sized>(
    rng: &mut R,
    stage: &ObjectStage,
    t_object_wrist: &Pose,
    timeline: &Timeline,
) -> Vec<HandKeyframe> {
    let start = stage.held.pose;
    let wrist_at = |object: &Pose| object * t_object_wrist;
    let grasp_start = wrist_at(&start);
    let end = stage.held_pose_at(1.0);
    let grasp_end = wrist_at(&end);
    // The hand comes from above and in front, turned a little away from its grasp.
    let reach_offset = Vector3::new(
        rng.random_range(-0.06..0.06),
        rng.random_range(0.12..0.22),
        rng.random_range(0.05..0.12),
    );
    let reach_turn = UnitQuaternion::from_scaled_axis(gaussian_vector(rng, 0.25));
    let reach_start = Pose::from_parts(
        Translation3::from(grasp_start.translation.vector + reach_offset),
        reach_turn * grasp_start.rotation,
    );
    let releases = stage.skill == ObjectSkill::Placing;
    let release_end = Pose::from_parts(
        Translation3::from(
            grasp_end.translation.vector
                + Vector3::new(
                    0.0,
                    rng.random_range(0.06..0.12),
                    rng.random_range(0.05..0.1),
                ),
        ),
        grasp_end.rotation,
    );
    let open_grip = rng.random_range(0.1..0.3);
    let key = |wrist: Pose, held: Pose, grip: f64, contact: i32| HandKeyframe {
        q: 0.0,
        t_world_wrist: wrist,
        held: Some(held),
        grip,
        contact,
    };
    let mut keys = Vec::with_capacity(timeline.total());
    for _ in 0..timeline.pre {
        keys.push(key(reach_start, start, open_grip, CONTACT_NONE));
    }
    for a in 0..timeline.approach {
        let s = min_jerk((a + 1) as f64 / timeline.approach as f64);
        let grip = open_grip + (1.0 - open_grip) * min_jerk((s - 0.5) * 2.0);
        keys.push(key(
            interpolate_pose(&reach_start, &grasp_start, s),
            start,
            grip,
            CONTACT_NONE,
        ));
    }
    let steps = timeline.manipulation.max(2);
    for m in 0..timeline.manipulation {
        let held = stage.held_pose_at(m as f64 / (steps - 1) as f64);
        keys.push(key(wrist_at(&held), held, 1.0, CONTACT_PORTABLE));
    }
    for _ in 0..timeline.hold {
        keys.push(key(grasp_end, end, 1.0, CONTACT_PORTABLE));
    }
    for p in 0..timeline.post {
        let s = min_jerk((p + 1) as f64 / timeline.post as f64);
        if releases {
            keys.push(key(
                interpolate_pose(&grasp_end, &release_end, s),
                end,
                1.0 + (open_grip - 1.0) * s,
                CONTACT_NONE,
            ));
        } else {
            keys.push(key(grasp_end, end, 1.0, CONTACT_PORTABLE));
        }
    }
    keys
}

/// A head placed as an egocentric camera sees a hand at work on the counter: 0.5–0.8 m from
/// the middle of the work, above it, clear of the hand's and the objects' whole sweep.
fn random_head<R: Rng + ?Sized>(
    rng: &mut R,
    stage: &ObjectStage,
    keys: &[HandKeyframe],
    frames: usize,
) -> HeadMotion {
    let working: Vec<Point3<f64>> = keys
        .iter()
        .filter(|k| k.contact == CONTACT_PORTABLE)
        .map(|k| k.t_world_wrist * Point3::from(GRASP_POINT))
        .collect();
    let reference = working
        .get(working.len() / 2)
        .copied()
        .unwrap_or_else(|| Point3::from(stage.held.pose.translation.vector));
    let companion_front = stage
        .companion
        .as_ref()
        .map_or(f64::MIN, |c| c.pose.translation.y + c.object.footprint());
    let clearance = keys
        .iter()
        .map(|k| k.t_world_wrist.translation.y + 0.12)
        .fold(companion_front + 0.15, f64::max)
        .max(stage.held.pose.translation.y + stage.held.object.footprint() + 0.15);
    let base = egocentric_eye(rng, &reference, clearance);
    HeadMotion::random(rng, base, frames)
}
