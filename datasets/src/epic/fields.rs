//! EPIC-Fields: the per-video COLMAP reconstruction (one camera, the registered frames'
//! world-to-camera poses, and a sparse coloured point cloud), in SfM units of arbitrary scale.
//!
//! Not every frame is registered: [`EpicFields::images`] simply lacks the others.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

use super::fields_json;
use crate::error::{ReadError, read_file};
use zm_core::atomic::write_atomically;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;

/// One EPIC-Fields file.
#[derive(Debug, Clone, PartialEq)]
pub struct EpicFields {
    /// COLMAP's camera id (1 in every released file).
    pub camera_id: i64,
    pub camera: Intrinsics,
    /// Frame number (1-based, as in `frame_0000000001.jpg`) → `T_cw`.
    pub images: BTreeMap<u64, Pose>,
    /// The sparse reconstruction, in the world frame.
    pub points: Vec<SparsePoint>,
}

/// A point of the sparse reconstruction, world frame, SfM units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SparsePoint {
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
}

/// A sparse point as one registered frame sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeenPoint {
    /// Index into [`EpicFields::points`].
    pub index: usize,
    /// Where it lands in the image, distortion included.
    pub pixel: Point2<f64>,
    /// Its camera-frame z, in SfM units.
    pub depth: f64,
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoundingBox {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// What `zm-data cameras FILE` prints about one EPIC-Fields file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldsSummary {
    pub camera_id: i64,
    pub intrinsics: Intrinsics,
    pub frames_registered: usize,
    pub first_frame: Option<u64>,
    pub last_frame: Option<u64>,
    /// Frames between the first and last registered ones that are not registered.
    pub frames_missing: u64,
    /// The longest run of consecutive unregistered frames inside that range.
    pub longest_gap: u64,
    pub points: usize,
    /// The distance travelled by the camera centre through the registered frames, in frame
    /// order, in SfM units.
    pub camera_path_length: f64,
    /// The median camera-frame depth of the sparse points seen from the sampled frames, in SfM
    /// units; `None` when no frame sees any point.
    pub median_depth: Option<f64>,
    /// How many registered frames (evenly spaced) the median depth was taken over.
    pub depth_frames_sampled: usize,
    pub points_bbox: Option<BoundingBox>,
}

/// The median depth looks at this many registered frames at most, which bounds the work on
/// large reconstructions and is plenty for a typical-scale figure.
const DEPTH_SAMPLE_FRAMES: usize = 64;

/// How far beyond the image edge (as a fraction of the half-size) a point may project, before
/// distortion, and still be considered. The distortion polynomial folds far-away rays back into
/// the image, so points well outside the view must be dropped before it is applied.
const VIEW_MARGIN: f64 = 1.25;

/// Reads an EPIC-Fields JSON file. Errors name the file and the field (e.g.
/// `images.frame_0000000042.jpg[0]`).
pub fn read_epic_fields(path: impl AsRef<Path>) -> Result<EpicFields, ReadError> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    fields_json::parse(&bytes).map_err(|(field, e)| ReadError::field(path, field, e))
}

/// Writes an EPIC-Fields JSON file atomically (temporary file in the same folder, then rename).
/// The camera is written as `OPENCV`; non-finite numbers fail with `InvalidInput`.
pub fn write_epic_fields(path: impl AsRef<Path>, fields: &EpicFields) -> io::Result<()> {
    write_atomically(path.as_ref(), |file| fields_json::write(file, fields))
}

impl EpicFields {
    /// `T_cw` of a registered frame.
    pub fn t_cw(&self, frame: u64) -> Option<&Pose> {
        self.images.get(&frame)
    }

    /// The camera centre of a registered frame in the world frame (`-Rᵀt`).
    pub fn camera_center(&self, frame: u64) -> Option<Point3<f64>> {
        self.t_cw(frame)
            .map(|t_cw| t_cw.inverse() * Point3::origin())
    }

    /// The sparse points in front of a registered frame's camera that project inside its image.
    pub fn points_seen_from(&self, frame: u64) -> Option<Vec<SeenPoint>> {
        let t_cw = self.t_cw(frame)?;
        let view = ViewLimits::of(&self.camera);
        let seen = self.points.iter().enumerate().filter_map(|(index, point)| {
            let p_cam = t_cw * Point3::from(point.xyz);
            if !view.may_contain(&p_cam) {
                return None;
            }
            let pixel = self.camera.project(&p_cam)?;
            self.camera.contains(&pixel).then_some(SeenPoint {
                index,
                pixel,
                depth: p_cam.z,
            })
        });
        Some(seen.collect())
    }

    /// The camera-frame depths of the sparse points a registered frame sees (see
    /// [`Self::points_seen_from`]), in SfM units.
    pub fn depths_seen_from(&self, frame: u64) -> Option<Vec<f64>> {
        self.points_seen_from(frame)
            .map(|seen| seen.iter().map(|p| p.depth).collect())
    }

    /// Registration coverage, scale figures and extent of the reconstruction.
    pub fn summary(&self) -> FieldsSummary {
        let first_frame = self.images.keys().next().copied();
        let last_frame = self.images.keys().next_back().copied();
        let span = match (first_frame, last_frame) {
            (Some(first), Some(last)) => last - first + 1,
            _ => 0,
        };
        let sampled = self.depth_sample_frames();
        let mut depths: Vec<f64> = sampled
            .iter()
            .filter_map(|&frame| self.depths_seen_from(frame))
            .flatten()
            .collect();
        FieldsSummary {
            camera_id: self.camera_id,
            intrinsics: self.camera,
            frames_registered: self.images.len(),
            first_frame,
            last_frame,
            frames_missing: span - self.images.len() as u64,
            longest_gap: self.longest_gap(),
            points: self.points.len(),
            camera_path_length: self.camera_path_length(),
            median_depth: median(&mut depths),
            depth_frames_sampled: sampled.len(),
            points_bbox: self.points_bbox(),
        }
    }

    fn longest_gap(&self) -> u64 {
        let frames: Vec<u64> = self.images.keys().copied().collect();
        frames
            .windows(2)
            .map(|w| w[1] - w[0] - 1)
            .max()
            .unwrap_or(0)
    }

    fn camera_path_length(&self) -> f64 {
        let centers: Vec<Point3<f64>> = self
            .images
            .values()
            .map(|t_cw| t_cw.inverse() * Point3::origin())
            .collect();
        centers.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    /// Up to [`DEPTH_SAMPLE_FRAMES`] registered frames, evenly spaced, first and last included.
    fn depth_sample_frames(&self) -> Vec<u64> {
        let frames: Vec<u64> = self.images.keys().copied().collect();
        if frames.len() <= DEPTH_SAMPLE_FRAMES {
            return frames;
        }
        let last = frames.len() - 1;
        (0..DEPTH_SAMPLE_FRAMES)
            .map(|i| frames[i * last / (DEPTH_SAMPLE_FRAMES - 1)])
            .collect()
    }

    fn points_bbox(&self) -> Option<BoundingBox> {
        let first = self.points.first()?.xyz;
        let mut bbox = BoundingBox {
            min: first,
            max: first,
        };
        for point in &self.points {
            for axis in 0..3 {
                bbox.min[axis] = bbox.min[axis].min(point.xyz[axis]);
                bbox.max[axis] = bbox.max[axis].max(point.xyz[axis]);
            }
        }
        Some(bbox)
    }
}

/// The undistorted tangent range a camera can see, widened by [`VIEW_MARGIN`].
struct ViewLimits {
    max_x: f64,
    max_y: f64,
}

impl ViewLimits {
    fn of(camera: &Intrinsics) -> Self {
        let half_w = camera.cx.max(f64::from(camera.width) - camera.cx);
        let half_h = camera.cy.max(f64::from(camera.height) - camera.cy);
        Self {
            max_x: VIEW_MARGIN * half_w / camera.fx,
            max_y: VIEW_MARGIN * half_h / camera.fy,
        }
    }

    fn may_contain(&self, p_cam: &Point3<f64>) -> bool {
        p_cam.z > 0.0
            && (p_cam.x / p_cam.z).abs() <= self.max_x
            && (p_cam.y / p_cam.z).abs() <= self.max_y
    }
}

/// The median (mean of the two middle values for an even count); reorders `values`.
fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let count = values.len();
    let (lower, &mut upper, _) = values.select_nth_unstable_by(count / 2, f64::total_cmp);
    if !count.is_multiple_of(2) {
        return Some(upper);
    }
    let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((below + upper) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use std::path::PathBuf;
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
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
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
}
