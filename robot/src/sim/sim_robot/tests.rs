//! The simulated robot's own tests.
use super::*;
use nalgebra::Translation3;
use zm_world::skill::SynthSkill;

fn small(skill: SynthSkill) -> SimConfig {
    SimConfig {
        image_size: [96, 54],
        ..SimConfig::new(skill, ArmModel::franka_panda())
    }
}

#[test]
fn same_seed_same_trial_and_the_handle_is_in_view() {
    let a = SimRobot::new(small(SynthSkill::SlideOpening), 3).unwrap();
    let b = SimRobot::new(small(SynthSkill::SlideOpening), 3).unwrap();
    assert_eq!(a.placement(), b.placement());
    let h = a.target_in_camera(false);
    let px = a.calibration().intrinsics.project(&h).expect("in front");
    assert!(a.calibration().intrinsics.contains(&px), "{px}");
}

#[test]
fn a_closed_gripper_on_the_handle_drags_the_drawer_open() {
    let mut sim = SimRobot::new(small(SynthSkill::SlideOpening), 5).unwrap();
    let t_bw = sim.placement().t_wb.inverse();
    let rotation = super::super::placement::nominal_grasp_rotations()[0];
    let grasp = t_bw
        * sim.part().unwrap().handle_pose(sim.task().unwrap().q_start)
        * Pose::from_parts(Translation3::identity(), rotation);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let q_now = sim.state().unwrap().q;
    let q_grasp = sim
        .arm()
        .inverse(&grasp, &q_now, &IkOptions::global(), &mut rng)
        .expect("the placement made the grasp reachable")
        .q;
    sim.move_joints(&q_grasp, 1.0).unwrap();
    sim.gripper(GripperCommand::Close).unwrap();
    assert_eq!(sim.held_part(), Some(sim.task().unwrap().part));
    // Pull 25 cm out along the front normal (world +y) in 1 cm steps.
    let pull = t_bw.rotation * nalgebra::Vector3::y();
    let mut target = grasp;
    for _ in 0..25 {
        target = Pose::from_parts(
            Translation3::from(target.translation.vector + pull * 0.01),
            target.rotation,
        );
        sim.move_tcp(&target, 0.1).unwrap();
    }
    let progress = sim.task_progress().unwrap();
    assert!(
        progress.measure > sim.task().unwrap().q_start + 0.2,
        "{progress:?}"
    );
    assert!(progress.holding_target);
    assert_eq!(progress.resisted_steps, 0);
}
