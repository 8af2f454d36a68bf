//! Reading the EPIC-Fields fixtures and synthetic files, the write/read round trip, the
//! errors that name their field, and the geometry and summary of a known reconstruction.

use std::path::PathBuf;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};

use super::*;
use zm_core::pose::{pose_from_colmap, pose_to_colmap};

/// `../shared/fixtures/zeromimic_examples` next to the workspace, if it is there.
fn fixtures() -> Option<PathBuf> {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).parent()?;
    let dir = workspace.join("../shared/fixtures/zeromimic_examples");
    if dir.is_dir() {
        Some(dir)
    } else {
        println!(
            "skipped: ../shared not found (looked for {})",
            dir.display()
        );
        None
    }
}

fn epic_camera() -> Intrinsics {
    Intrinsics {
        width: 456,
        height: 256,
        fx: 250.0,
        fy: 249.0,
        cx: 228.0,
        cy: 128.0,
        distortion: [-0.02, 0.0035, 0.001, 0.0008],
    }
}

/// A camera at `center` looking along world +z (identity rotation).
fn camera_at(center: [f64; 3]) -> Pose {
    let t_wc = Isometry3::from_parts(
        Translation3::from(Vector3::from(center)),
        UnitQuaternion::identity(),
    );
    t_wc.inverse()
}

/// Frames 1..=5 and 9 registered, cameras moving 0.5 along x each frame, points straight
/// ahead at known depths.
fn synthetic() -> EpicFields {
    let mut images = BTreeMap::new();
    for frame in [1u64, 2, 3, 4, 5, 9] {
        images.insert(frame, camera_at([0.5 * (frame - 1) as f64, 0.0, 0.0]));
    }
    let points = vec![
        SparsePoint {
            xyz: [0.0, 0.0, 2.0],
            rgb: [255, 0, 0],
        },
        SparsePoint {
            xyz: [0.1, -0.1, 3.0],
            rgb: [0, 255, 0],
        },
        SparsePoint {
            xyz: [0.0, 0.0, -1.0],
            rgb: [0, 0, 255],
        },
        SparsePoint {
            xyz: [50.0, 0.0, 1.0],
            rgb: [9, 9, 9],
        },
    ];
    EpicFields {
        camera_id: 1,
        camera: epic_camera(),
        images,
        points,
    }
}

#[test]
fn reads_the_open_drawer_fixture() {
    let Some(dir) = fixtures() else { return };
    let fields = read_epic_fields(dir.join("open_drawer/1/camera.json")).unwrap();
    assert_eq!(fields.images.len(), 2877);
    assert_eq!(fields.points.len(), 9750);
    assert!(
        (fields.camera.fx - 250.36).abs() < 0.01,
        "{}",
        fields.camera.fx
    );
    assert!(
        (fields.camera.fy - 249.30).abs() < 0.01,
        "{}",
        fields.camera.fy
    );
    assert_eq!((fields.camera.cx, fields.camera.cy), (228.0, 128.0));
    assert_eq!((fields.camera.width, fields.camera.height), (456, 256));
    assert_eq!(fields.camera.distortion[0], -0.019311977343737352);
    assert_eq!(
        fields.points[0].xyz,
        [4.401127756967968, -1.997777928610314, 1.8253046487925921]
    );
    assert_eq!(fields.points[0].rgb, [131, 142, 157]);
    let expected = pose_from_colmap(
        [
            0.9869963248279318,
            -0.1204981051984862,
            -0.07128878202700877,
            0.07897069695042756,
        ],
        [0.5124681328085394, -0.23932025692236122, 1.1663973640268137],
    );
    assert!((fields.images[&1].to_homogeneous() - expected.to_homogeneous()).norm() < 1e-12);

    let summary = fields.summary();
    assert_eq!(
        (summary.first_frame, summary.last_frame),
        (Some(1), Some(3753))
    );
    assert_eq!(summary.frames_missing, 3753 - 2877);
    let depth = summary.median_depth.unwrap();
    assert!(depth > 0.1 && depth < 100.0, "{depth}");
    assert!(summary.camera_path_length > 0.0);
}

#[test]
fn reads_the_open_hinge_fixture() {
    let Some(dir) = fixtures() else { return };
    let fields = read_epic_fields(dir.join("open_vertical_hinge/2/camera.json")).unwrap();
    assert_eq!(fields.images.len(), 2819);
    assert_eq!(fields.points.len(), 9425);
    assert!((fields.camera.fx - 211.948).abs() < 0.001);
}

#[test]
fn fixture_frames_see_the_points_they_reconstructed() {
    let Some(dir) = fixtures() else { return };
    let fields = read_epic_fields(dir.join("open_drawer/1/camera.json")).unwrap();
    let seen = fields.points_seen_from(1).unwrap();
    assert!(seen.len() > 100, "frame 1 sees {} points", seen.len());
    let t_cw = fields.t_cw(1).unwrap();
    for p in &seen {
        assert!(fields.camera.contains(&p.pixel));
        let p_cam = t_cw * Point3::from(fields.points[p.index].xyz);
        assert!((p_cam.z - p.depth).abs() < 1e-12 && p.depth > 0.0);
    }
    let center = fields.camera_center(1).unwrap();
    assert!(
        (t_cw * center).coords.norm() < 1e-9,
        "the centre maps to the camera origin"
    );
}

#[test]
fn geometry_of_a_known_reconstruction() {
    let fields = synthetic();
    let center = fields.camera_center(3).unwrap();
    assert!((center - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    assert_eq!(fields.camera_center(6), None);
    assert_eq!(fields.points_seen_from(7), None);
    // Frame 1: the point behind is dropped, the one at x = 50 is far outside the view.
    let seen = fields.points_seen_from(1).unwrap();
    let indices: Vec<usize> = seen.iter().map(|p| p.index).collect();
    assert_eq!(indices, vec![0, 1]);
    assert!((seen[0].pixel - Point2::new(228.0, 128.0)).norm() < 1e-9);
    assert_eq!(fields.depths_seen_from(1).unwrap(), vec![2.0, 3.0]);
}

#[test]
fn summary_of_a_known_reconstruction() {
    let summary = synthetic().summary();
    assert_eq!(summary.frames_registered, 6);
    assert_eq!(
        (summary.first_frame, summary.last_frame),
        (Some(1), Some(9))
    );
    assert_eq!(summary.frames_missing, 3);
    assert_eq!(summary.longest_gap, 3);
    assert_eq!(summary.points, 4);
    assert!((summary.camera_path_length - 4.0).abs() < 1e-12);
    let bbox = summary.points_bbox.unwrap();
    assert_eq!(bbox.min, [0.0, -0.1, -1.0]);
    assert_eq!(bbox.max, [50.0, 0.0, 3.0]);
    assert_eq!(summary.depth_frames_sampled, 6);
    assert!(summary.median_depth.unwrap() > 0.0);
    let json = serde_json::to_value(&summary).unwrap();
    assert_eq!(json["frames_missing"], 3);
}

#[test]
fn write_then_read_gives_the_same_reconstruction() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("P01_01.json");
    let fields = synthetic();
    write_epic_fields(&path, &fields).unwrap();
    let back = read_epic_fields(&path).unwrap();
    assert_eq!(back.camera, fields.camera);
    assert_eq!(back.points, fields.points);
    assert_eq!(
        back.images.keys().collect::<Vec<_>>(),
        fields.images.keys().collect::<Vec<_>>()
    );
    for (frame, t_cw) in &fields.images {
        let a = pose_to_colmap(t_cw);
        let b = pose_to_colmap(&back.images[frame]);
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-15),
            "{a:?} {b:?}"
        );
    }
}

#[test]
fn other_camera_models_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cam.json");
    let cases = [
        (
            "PINHOLE",
            "[200, 201, 100, 50]",
            (200.0, 201.0, 100.0, 50.0),
            [0.0; 4],
        ),
        (
            "SIMPLE_PINHOLE",
            "[200, 100, 50]",
            (200.0, 200.0, 100.0, 50.0),
            [0.0; 4],
        ),
        (
            "SIMPLE_RADIAL",
            "[200, 100, 50, 0.1]",
            (200.0, 200.0, 100.0, 50.0),
            [0.1, 0.0, 0.0, 0.0],
        ),
        (
            "RADIAL",
            "[200, 100, 50, 0.1, 0.2]",
            (200.0, 200.0, 100.0, 50.0),
            [0.1, 0.2, 0.0, 0.0],
        ),
    ];
    for (model, params, (fx, fy, cx, cy), distortion) in cases {
        let json = format!(
            r#"{{"camera": {{"params": {params}, "model": "{model}", "id": 7, "width": 200, "height": 100}},
               "images": {{}}, "points": [], "extra": {{"ignored": [1, 2]}}}}"#
        );
        std::fs::write(&path, json).unwrap();
        let fields = read_epic_fields(&path).unwrap();
        assert_eq!(
            fields.camera,
            Intrinsics {
                width: 200,
                height: 100,
                fx,
                fy,
                cx,
                cy,
                distortion
            }
        );
        assert_eq!(fields.camera_id, 7);
        assert!(fields.images.is_empty() && fields.points.is_empty());
    }
}

/// The field the reader blames for `json`.
fn blamed_field(json: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("P01_01.json");
    std::fs::write(&path, json).unwrap();
    match read_epic_fields(&path) {
        Err(ReadError::Field { field, path: p, .. }) => {
            assert_eq!(p, path);
            field
        }
        other => panic!("expected a field error, got {other:?}"),
    }
}

const CAMERA: &str = r#""camera": {"id": 1, "model": "OPENCV", "width": 456, "height": 256,
    "params": [250, 249, 228, 128, 0, 0, 0, 0]}"#;

#[test]
fn errors_name_the_field() {
    let image = r#""frame_0000000001.jpg": [1, 0, 0, 0, 0, 0, 0]"#;
    let doc = |camera: &str, images: &str, points: &str| {
        format!(r#"{{{camera}, "images": {{{images}}}, "points": [{points}]}}"#)
    };
    let cases = [
        (
            doc(
                CAMERA,
                r#""frame_0000000001.jpg": [2, 0, 0, 0, 0, 0, 0]"#,
                "",
            ),
            "images.frame_0000000001.jpg",
        ),
        (
            doc(
                CAMERA,
                r#""frame_0000000001.jpg": [1, 0, "x", 0, 0, 0, 0]"#,
                "",
            ),
            "images.frame_0000000001.jpg[2]",
        ),
        (
            doc(CAMERA, r#""frame_0000000001.jpg": [1, 0, 0, 0, 0, 0]"#, ""),
            "images.frame_0000000001.jpg",
        ),
        (
            doc(
                CAMERA,
                r#""frame_0000000001.jpg": [1, 0, 0, 0, 0, 0, 0, 0]"#,
                "",
            ),
            "images.frame_0000000001.jpg",
        ),
        (
            doc(CAMERA, r#""img_1.jpg": [1, 0, 0, 0, 0, 0, 0]"#, ""),
            "images.img_1.jpg",
        ),
        (
            doc(
                CAMERA,
                &format!("{image}, \"frame_1.jpg\": [1, 0, 0, 0, 0, 0, 0]"),
                "",
            ),
            "images.frame_1.jpg",
        ),
        (
            doc(CAMERA, image, "[0, 0, 1, 1, 2, 3], [0, 0, 1, 1, 2, 300]"),
            "points[1][5]",
        ),
        (
            doc(CAMERA, image, "[0, 0, 1, 1, 2, 3], [0, 0, true, 1, 2, 3]"),
            "points[1][2]",
        ),
        (
            doc(&CAMERA.replace("OPENCV", "FISHEYE"), image, ""),
            "camera.model",
        ),
        (
            doc(&CAMERA.replace("0, 0, 0, 0]", "0]"), image, ""),
            "camera.params",
        ),
        (
            doc(&CAMERA.replace("[250", "[-250"), image, ""),
            "camera.params",
        ),
        (
            doc(&CAMERA.replace("456", "-456"), image, ""),
            "camera.width",
        ),
        (
            doc(&CAMERA.replace(r#""id": 1,"#, ""), image, ""),
            "camera.id",
        ),
        (format!(r#"{{{CAMERA}, "points": []}}"#), "images"),
        (
            format!(r#"{{{CAMERA}, "images": {{}}, "points": [], "points": []}}"#),
            "points",
        ),
        (
            format!(r#"{{{CAMERA}, "images": {{}}, "points": []}} x"#),
            "(after the document)",
        ),
        ("[]".to_owned(), "(top level)"),
    ];
    for (json, field) in cases {
        assert_eq!(blamed_field(&json), field, "{json}");
    }
}

#[test]
fn the_error_message_says_what_and_where() {
    let json = format!(
        r#"{{{CAMERA}, "images": {{"frame_0000000042.jpg": [0, 0, 0, 0, 1, 2, 3]}}, "points": []}}"#
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("P01_01.json");
    std::fs::write(&path, json).unwrap();
    let message = read_epic_fields(&path).unwrap_err().to_string();
    assert!(message.contains("P01_01.json"), "{message}");
    assert!(message.contains("images.frame_0000000042.jpg"), "{message}");
    assert!(message.contains("unit quaternion"), "{message}");
    assert!(message.contains("line 2"), "{message}");
}

#[test]
fn a_missing_file_is_an_io_error_naming_it() {
    let err = read_epic_fields("/nonexistent/P99_99.json").unwrap_err();
    assert!(matches!(err, ReadError::Io { .. }));
    assert!(err.to_string().contains("P99_99.json"));
}

#[test]
fn non_finite_values_are_not_written() {
    let dir = tempfile::tempdir().unwrap();
    let mut fields = synthetic();
    fields.points[1].xyz[2] = f64::NAN;
    let err = write_epic_fields(dir.path().join("x.json"), &fields).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
}
