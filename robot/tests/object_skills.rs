//! The five object skills in the simulator: staged, graspable, judged, and done by the oracle.

use zm_robot::eval::{PolicyChoice, SimEpisode, evaluate};
use zm_world::skill::SynthSkill;

const OBJECT_SKILLS: [SynthSkill; 5] = SynthSkill::OBJECT;

fn episode(skill: SynthSkill, policy: PolicyChoice, scripted_grasp: bool) -> SimEpisode {
    SimEpisode {
        // The grasp phase needs enough pixels on a small object; the post-grasp oracle none.
        image_size: if scripted_grasp { [96, 54] } else { [228, 128] },
        scripted_grasp,
        ..SimEpisode::new(skill, policy)
    }
}

#[test]
fn after_a_scripted_grasp_the_oracle_does_each_object_skill_and_holding_still_does_not() {
    for skill in OBJECT_SKILLS {
        let oracle = evaluate(&episode(skill, PolicyChoice::Scripted, true), 4, 0, None).unwrap();
        assert!(
            oracle.successes >= 3,
            "{skill}: the oracle did {}/4: {:?}",
            oracle.successes,
            oracle.results
        );
        let zero = evaluate(&episode(skill, PolicyChoice::Zero, true), 4, 0, None).unwrap();
        assert_eq!(zero.successes, 0, "{skill}: holding still succeeded");
    }
}

#[test]
fn the_whole_system_grasps_free_objects_and_failed_grasps_are_logged_by_stage() {
    let mut grasped = 0;
    for skill in OBJECT_SKILLS {
        let report = evaluate(&episode(skill, PolicyChoice::Scripted, false), 4, 0, None).unwrap();
        let failed: usize = report.failures_by_stage.values().sum();
        assert_eq!(report.successes + failed, report.trials, "{report:?}");
        grasped += report.successes;
        for result in &report.results {
            if let zm_robot::executor::Outcome::Failure { reason, .. } = &result.outcome {
                assert!(!reason.is_empty());
            }
        }
    }
    // Affordance, sampler, selection and approach take some of the objects.
    assert!(
        grasped >= 4,
        "{grasped} of 20 whole-system trials succeeded"
    );
}

#[test]
fn a_skill_the_arm_cannot_be_staged_for_fails_by_name_after_recording_the_unstaged_trials() {
    // Jaws that close no narrower than 20 cm take none of the picking objects.
    let mut arm = zm_robot::kinematics::ArmModel::franka_panda();
    arm.gripper_width = [0.20, 0.30];
    let episode = SimEpisode {
        arm,
        ..episode(SynthSkill::Picking, PolicyChoice::Scripted, true)
    };
    let error = evaluate(&episode, 2, 0, None).unwrap_err();
    let message = format!("{error}: {}", std::error::Error::source(&error).unwrap());
    assert!(message.contains("trial 2"), "{message}");
    assert!(message.contains("picking"), "{message}");
}
