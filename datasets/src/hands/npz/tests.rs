//! Round trips through [`write_hamer_npz`] and [`read_hamer_npz`], the best-per-side choice,
//! and the errors that name a missing key or a wrong shape.

use npyz::npz::NpzWriter;

use super::write::write_floats;
use super::*;
use crate::hands::JOINT_COUNT;

fn detection_keypoints(offset: f64) -> [[f64; 3]; JOINT_COUNT] {
    let mut keypoints = [[0.0; 3]; JOINT_COUNT];
    for (i, k) in keypoints.iter_mut().enumerate() {
        let t = offset + i as f64;
        *k = [0.01 * t + 0.003, -0.02 * t.sin(), 0.005 * t.cos()];
    }
    keypoints
}

fn sample() -> HamerDetections {
    HamerDetections {
        keypoints_3d: vec![
            detection_keypoints(0.0),
            detection_keypoints(1.0),
            detection_keypoints(2.0),
        ],
        cam_t_full: vec![[0.1, 0.2, 0.6], [-0.15, 0.1, 0.5], [-0.2, 0.05, 0.7]],
        global_orient: vec![
            *nalgebra::Rotation3::from_euler_angles(0.1, 0.2, 0.3).matrix(),
            *nalgebra::Rotation3::from_euler_angles(-1.0, 0.5, 2.0).matrix(),
            *nalgebra::Rotation3::from_euler_angles(0.7, -0.4, -2.5).matrix(),
        ],
        is_right: vec![true, false, false],
        confidence: Some(vec![0.9, 0.4, 0.8]),
        contact: Some(vec![3, -1, 4]),
    }
}

#[test]
fn f64_write_read_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.npz");
    write_hamer_npz(&path, &sample(), NpzFloat::F64).unwrap();
    assert_eq!(read_hamer_npz(&path).unwrap(), sample());
}

#[test]
fn f32_files_read_to_the_f32_values() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.npz");
    write_hamer_npz(&path, &sample(), NpzFloat::F32).unwrap();
    let back = read_hamer_npz(&path).unwrap();
    let expected = sample();
    for (a, b) in back.keypoints_3d.iter().zip(&expected.keypoints_3d) {
        for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
            assert_eq!(*x, *y as f32 as f64);
        }
    }
    assert_eq!(back.is_right, expected.is_right);
    assert_eq!(back.contact, expected.contact);
}

#[test]
fn joints_are_keypoints_plus_cam_t_with_left_x_mirrored() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.npz");
    let detections = sample();
    write_hamer_npz(&path, &detections, NpzFloat::F64).unwrap();
    let frame = read_hands_npz(&path).unwrap();

    let right = frame.right.as_ref().unwrap();
    let (k, t) = (detections.keypoints_3d[0][5], detections.cam_t_full[0]);
    assert_eq!(right.joints[5], [k[0] + t[0], k[1] + t[1], k[2] + t[2]]);
    assert_eq!(frame.contact_right, Some(3));

    // Detection 2 beats detection 1 on confidence; its keypoint x is mirrored.
    let left = frame.left.as_ref().unwrap();
    let (k, t) = (detections.keypoints_3d[2][7], detections.cam_t_full[2]);
    assert_eq!(left.joints[7], [-k[0] + t[0], k[1] + t[1], k[2] + t[2]]);
    assert_eq!(left.global_orient, detections.global_orient[2]);
    assert_eq!(left.confidence, 0.8);
    assert_eq!(frame.contact_left, Some(4));
}

#[test]
fn without_confidence_the_first_detection_per_side_wins() {
    let mut detections = sample();
    detections.confidence = None;
    detections.contact = None;
    let frame = detections.to_frame_hands();
    let left = frame.left.unwrap();
    assert_eq!(Some(left.joints), detections.camera_joints(1));
    assert_eq!(left.confidence, DEFAULT_CONFIDENCE);
    assert_eq!(frame.contact_left, None);
}

#[test]
fn missing_keys_and_wrong_shapes_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.npz");
    let mut npz = NpzWriter::create(&path).unwrap();
    write_floats(&mut npz, KEY_IS_RIGHT, &[2], &[1.0, 0.0], NpzFloat::F32).unwrap();
    write_floats(
        &mut npz,
        KEY_KEYPOINTS,
        &[2, 20, 3],
        &[0.0; 120],
        NpzFloat::F32,
    )
    .unwrap();
    npz.zip_writer().finish().unwrap();
    drop(npz);
    let message = read_hamer_npz(&path).unwrap_err().to_string();
    assert!(
        message.contains("f.npz") && message.contains(KEY_KEYPOINTS),
        "{message}"
    );
    assert!(message.contains("(N, 21, 3)"), "{message}");

    let mut npz = NpzWriter::create(&path).unwrap();
    write_floats(&mut npz, KEY_IS_RIGHT, &[1], &[1.0], NpzFloat::F32).unwrap();
    npz.zip_writer().finish().unwrap();
    drop(npz);
    let message = read_hamer_npz(&path).unwrap_err().to_string();
    assert!(
        message.contains(KEY_KEYPOINTS) && message.contains("missing"),
        "{message}"
    );
}
