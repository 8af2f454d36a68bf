//! The sample files shipped next to the arm descriptions parse, so they stay valid templates.

use std::path::Path;

use zm_robot::frames::Calibration;
use zm_robot::grasp::VrbJsonAffordance;
use zm_robot::kinematics::ArmModel;

fn sample(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples")
        .join(name)
}

#[test]
fn the_sample_calibration_and_affordance_parse() {
    let calibration = Calibration::from_file(&sample("calibration.json")).unwrap();
    assert_eq!(calibration.intrinsics.width, 640);
    let vrb = VrbJsonAffordance::from_file(&sample("vrb_affordance.json")).unwrap();
    // The mean contact (≈ 0.498, 0.514 of the crop) in pixels.
    assert!(
        (vrb.contact.x - (250.0 + 0.498 * 160.0)).abs() < 0.01,
        "{}",
        vrb.contact
    );
    assert!(
        (vrb.contact.y - (180.0 + 0.514 * 120.0)).abs() < 0.01,
        "{}",
        vrb.contact
    );
}

#[test]
fn the_arm_files_load_from_disk_like_a_third_arm_would() {
    let arms = Path::new(env!("CARGO_MANIFEST_DIR")).join("arms");
    for (file, dof) in [("franka_panda.json", 7), ("widowx_250s.json", 6)] {
        let path = arms.join(file);
        let arm = ArmModel::by_name_or_file(path.to_str().unwrap()).unwrap();
        assert_eq!(arm.dof(), dof);
    }
    assert!(ArmModel::by_name_or_file("ur5").is_err());
}
