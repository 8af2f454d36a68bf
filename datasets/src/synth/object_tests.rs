//! The object skills as the generator films them: the hand holds the object rigidly where its
//! grasp bar is, the skill's path does what the skill is (lift, place, tilt over the target,
//! stroke through the food, circle inside the container), the held object is in the image, and
//! the narration files the clip under its skill.

use nalgebra::{Point3, Vector3};

use super::hand_model::GRASP_POINT;
use super::*;
use crate::hands::CONTACT_PORTABLE;
use crate::taxonomy::{Skill, Taxonomy};
use zm_world::object::ObjectKind;
use zm_world::scene::labels::{self, LabelKind};

const OBJECT_SKILLS: [SynthSkill; 5] = SynthSkill::OBJECT;

fn plan_of(skill: SynthSkill, seed: u64) -> ClipPlan {
    let config = SynthConfig {
        skills: vec![skill],
        seed,
        frames_per_clip: [24, 30],
        padding_frames: [1, 2],
        ..SynthConfig::default()
    };
    plan_clip(&config, 0).expect("plan")
}

#[test]
fn the_hand_holds_the_object_rigidly_at_its_grasp_bar() {
    for (i, skill) in OBJECT_SKILLS.into_iter().enumerate() {
        let plan = plan_of(skill, 40 + i as u64);
        let stage = plan.object_stage().expect("an object clip");
        let bar = stage.held.object.grasp_bar();
        let held: Vec<_> = plan
            .frames
            .iter()
            .filter(|f| f.contact == CONTACT_PORTABLE)
            .collect();
        assert!(held.len() > 5, "{skill}: held in {} frames", held.len());
        let grip = |f: &FramePlan| f.held.expect("a held pose").inverse() * f.t_world_wrist;
        let first = grip(held[0]);
        for frame in &held {
            let now = grip(frame);
            let drift = (now.translation.vector - first.translation.vector).norm()
                + now.rotation.angle_to(&first.rotation);
            assert!(drift < 1e-9, "{skill}: the grip slid by {drift}");
        }
        // The grasp point sits on the bar.
        let on_bar = bar.t_object_bar.inverse() * (first * Point3::from(GRASP_POINT));
        assert!(
            on_bar.y.abs() < 1e-9 && on_bar.z.abs() < 1e-9 && on_bar.x.abs() <= bar.length,
            "{skill}: {on_bar}"
        );
    }
}

#[test]
fn each_skill_moves_its_object_as_the_skill_does() {
    for seed in 0..6 {
        for skill in OBJECT_SKILLS {
            let plan = plan_of(skill, 100 + seed);
            let stage = plan.object_stage().expect("an object clip");
            let start = stage.held.pose;
            let end = stage.held_pose_at(1.0);
            let rise = end.translation.z - start.translation.z;
            let up = |p: &zm_core::pose::Pose| (p.rotation * Vector3::z()).z;
            match skill {
                SynthSkill::Picking => assert!((0.1..=0.25).contains(&rise), "lift {rise}"),
                SynthSkill::Placing => {
                    let moved = (end.translation.vector - start.translation.vector)
                        .xy()
                        .norm();
                    assert!(
                        rise.abs() < 1e-9 && (0.149..=0.351).contains(&moved),
                        "{moved}"
                    );
                }
                SynthSkill::Pouring => {
                    let target = stage.companion.as_ref().expect("a target");
                    let opening = target.object.opening().expect("an open target");
                    let tilt = up(&end).acos().to_degrees();
                    assert!((59.0..=121.0).contains(&tilt), "tilt {tilt}°");
                    // The leading rim (the lowest point of the tilted opening) is over the target.
                    let mouth = stage.held.object.opening().expect("a container");
                    let lowest = (0..32)
                        .map(|k| {
                            let a = k as f64 / 32.0 * std::f64::consts::TAU;
                            end * Point3::new(
                                mouth.radius * a.cos(),
                                mouth.radius * a.sin(),
                                mouth.centre.z,
                            )
                        })
                        .min_by(|a, b| a.z.total_cmp(&b.z))
                        .expect("rim points");
                    let over = (lowest.coords - target.pose.translation.vector).xy().norm();
                    assert!(
                        over < opening.radius,
                        "rim {over} m off the target's centre"
                    );
                    assert!(lowest.z > target.pose.translation.z + opening.centre.z);
                }
                SynthSkill::Cutting => {
                    let food = stage.companion.as_ref().expect("food");
                    let edge = stage.held.object.tip().expect("a blade");
                    let edge_end = end * edge;
                    assert!(
                        edge_end.z < food.pose.translation.z + 0.005,
                        "the edge stops at {} above the counter",
                        edge_end.z - food.pose.translation.z
                    );
                    // Mid-stroke the blade stands in a vertical plane: its flat normal is level.
                    let normal = end.rotation * Vector3::z();
                    assert!(normal.z.abs() < 0.27, "blade leans {}", normal.z);
                }
                SynthSkill::Stirring => {
                    let pot = stage.companion.as_ref().expect("a container");
                    let tip = stage.held.object.tip().expect("a tool tip");
                    let centre = pot.pose.translation.vector;
                    let mut swept = 0.0;
                    let mut last: Option<f64> = None;
                    for k in 0..=200 {
                        let s = 0.35 + 0.65 * k as f64 / 200.0;
                        let at = stage.held_pose_at(s) * tip;
                        let radial = (at.coords - centre).xy();
                        assert!(radial.norm() < pot.object.radius, "the tip left the pot");
                        assert!(at.z < centre.z + pot.object.height, "the tip rose out");
                        let angle = radial.y.atan2(radial.x);
                        if let Some(prev) = last {
                            let mut d = angle - prev;
                            d -= std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
                            swept += d.abs();
                        }
                        last = Some(angle);
                    }
                    assert!(swept.to_degrees() >= 270.0, "swept {}°", swept.to_degrees());
                }
                _ => unreachable!(),
            }
        }
    }
}

#[test]
fn the_held_object_is_in_the_image_and_narrated_as_its_skill() {
    let taxonomy = Taxonomy::default_mapping();
    let verbs = skill::verb_classes();
    let nouns = skill::noun_classes();
    for (i, skill) in OBJECT_SKILLS.into_iter().enumerate() {
        let plan = plan_of(skill, 60 + i as u64);
        let k = plan.frames.len() / 2;
        let frame = frame_render::render_plan_frame(&plan, k).expect("frame");
        let held_pixels = frame
            .labels
            .as_slice()
            .iter()
            .filter(|&&l| labels::decode(l) == LabelKind::Held)
            .count();
        assert!(
            held_pixels > 20,
            "{skill}: {held_pixels} pixels of the held object"
        );
        let w = &plan.words;
        let key = |id: u32, table: &[crate::epic::ClassEntry]| {
            table.iter().find(|c| c.id == id).map(|c| c.key.clone())
        };
        let verb_key = key(w.verb_class, &verbs).expect("a verb class");
        let noun_key = key(w.noun_class, &nouns).expect("a noun class");
        assert_eq!(
            taxonomy.classify(&[w.verb, &verb_key], &[w.noun, &noun_key], &[]),
            Some(Skill::from(skill)),
            "{w:?}"
        );
    }
}

#[test]
fn object_kinds_follow_the_skill() {
    for seed in 0..8 {
        let cut = plan_of(SynthSkill::Cutting, 200 + seed);
        let stage = cut.object_stage().expect("an object clip");
        assert_eq!(stage.held.object.kind, ObjectKind::Knife);
        let food = stage.companion.as_ref().expect("food").object.kind;
        assert!(matches!(
            food,
            ObjectKind::Tofu | ObjectKind::Banana | ObjectKind::Cake
        ));
        let stir = plan_of(SynthSkill::Stirring, 300 + seed);
        let pot = stir
            .object_stage()
            .expect("an object clip")
            .companion
            .as_ref();
        assert!(matches!(
            pot.expect("a container").object.kind,
            ObjectKind::Pot | ObjectKind::Pan
        ));
    }
}
