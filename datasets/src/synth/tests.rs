//! Whole-generator tests: determinism, geometry of hand and handle, joint travel, depth
//! consistency, and an end-to-end run read back with the real readers.

use std::path::Path;

use nalgebra::{Point2, Point3, Vector3};

use super::hand_model::GRASP_POINT;
use super::*;
use crate::epic::{frame_path, read_annotations, read_classes, read_epic_fields};
use crate::hands::{CONTACT_FURNITURE, CONTACT_NONE, read_hands, wrist::hand_to_gripper_axes};
use zm_world::render::{self, Mesh};
use zm_world::scene::labels::{self, LabelKind};

fn small_config(seed: u64, clips: usize) -> SynthConfig {
    SynthConfig {
        clips,
        seed,
        frames_per_clip: [14, 18],
        padding_frames: [1, 2],
        points_per_video: 300,
        ..SynthConfig::default()
    }
}

fn quiet(_: SynthProgress) {}

fn generate_into(dir: &Path, config: &SynthConfig) -> SynthSummary {
    generate(dir, config, &quiet).expect("generation succeeds")
}

#[test]
fn the_same_seed_gives_byte_identical_output() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let config = small_config(11, 2);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    generate_into(&a, &config);
    generate_into(&b, &config);
    let plan = plan_clip(&config, 1).expect("plan");
    let frame = plan.start_frame + 2;
    let files = [
        Path::new("annotations/EPIC_100_train.csv").to_path_buf(),
        Path::new("synth_truth.json").to_path_buf(),
        writer::fields_path(Path::new(""), &plan.video_id),
        frame_path("", &plan.participant_id, &plan.video_id, frame),
    ];
    for file in &files {
        let (x, y) = (std::fs::read(a.join(file)), std::fs::read(b.join(file)));
        let (x, y) = (x.expect("file in a"), y.expect("file in b"));
        assert!(!x.is_empty());
        assert!(x == y, "{} differs between runs", file.display());
    }
    let other = tmp.path().join("c");
    generate_into(&other, &small_config(12, 2));
    let csv =
        |root: &Path| std::fs::read(root.join("annotations/EPIC_100_train.csv")).expect("csv");
    assert_ne!(
        csv(&a),
        csv(&other),
        "a different seed should change the data"
    );
}

#[test]
fn the_grasped_handle_is_where_the_hand_is_in_the_image() {
    let config = small_config(3, 4);
    let mut checked = 0;
    for index in 0..4 {
        let plan = plan_clip(&config, index).expect("plan");
        let part_index = plan.part().expect("an articulated clip");
        let handle_label = labels::handle(part_index);
        let Some(k) = plan
            .frames
            .iter()
            .position(|f| f.contact == CONTACT_FURNITURE)
        else {
            panic!("clip {index} never touches the handle");
        };
        let frame = &plan.frames[k];
        // The grasp point sits on the handle bar.
        let on_bar = frame.t_world_wrist * Point3::from(GRASP_POINT);
        let handle = plan.kitchen.parts[part_index].handle_pose(frame.state.position(part_index));
        let in_handle = handle.inverse() * on_bar;
        assert!(
            in_handle.y.abs() < 1e-9 && in_handle.z.abs() < 1e-9,
            "{in_handle}"
        );

        // Without the hand, the grasp point's pixel shows the handle.
        let mut parts = Mesh::new();
        for (i, part) in plan.kitchen.parts.iter().enumerate() {
            parts.append(&part.mesh_at(frame.state.position(i)));
        }
        let bare = render::render(
            &[&plan.kitchen.static_mesh, &parts],
            &plan.kitchen.lighting,
            &plan.camera,
            &frame.t_cw,
        );
        let pixel = plan
            .camera
            .project(&(frame.t_cw * on_bar))
            .expect("in front");
        assert!(
            plan.camera.contains(&pixel),
            "clip {index}: grasp point off screen at {pixel}"
        );
        assert!(
            window_labels(&bare.labels, &pixel, 2).contains(&handle_label),
            "clip {index}: no handle pixel at the grasp point {pixel}"
        );
        // With the hand, the wrist projects near the handle and hand pixels cover the grasp.
        let full = frame_render::render_plan_frame(&plan, k).expect("frame");
        let wrist_pixel = plan
            .camera
            .project(&(frame.t_cw * Point3::from(frame.t_world_wrist.translation.vector)))
            .expect("wrist in front");
        assert!(
            (wrist_pixel - pixel).norm() < 80.0,
            "clip {index}: wrist {wrist_pixel} far from handle {pixel}"
        );
        assert!(
            window_labels(&full.labels, &pixel, 3).contains(&labels::HAND),
            "clip {index}: no hand drawn at the grasp"
        );
        checked += 1;
    }
    assert_eq!(checked, 4);
}

fn window_labels(labels: &render::LabelMap, centre: &Point2<f64>, radius: i64) -> Vec<u16> {
    let (cx, cy) = (centre.x.floor() as i64, centre.y.floor() as i64);
    let mut out = Vec::new();
    for y in cy - radius..=cy + radius {
        for x in cx - radius..=cx + radius {
            if let (Ok(x), Ok(y)) = (u32::try_from(x), u32::try_from(y)) {
                out.extend(labels.get(x, y));
            }
        }
    }
    out
}

#[test]
fn skills_move_their_part_the_right_way() {
    for (i, skill) in SynthSkill::ARTICULATED.into_iter().enumerate() {
        let config = SynthConfig {
            skills: vec![skill],
            ..small_config(20 + i as u64, 1)
        };
        let plan = plan_clip(&config, 0).expect("plan");
        let part_index = plan.part().expect("an articulated clip");
        let part = &plan.kitchen.parts[part_index];
        assert_eq!(Some(part.kind), skill.part_kind());
        let q_at = |frame: u64| plan.frames[(frame - 1) as usize].state.position(part_index);
        let (start, stop) = (q_at(plan.start_frame), q_at(plan.stop_frame));
        let travel = if skill.opens() {
            stop - start
        } else {
            start - stop
        };
        let needed = match part.kind {
            zm_world::scene::PartKind::Drawer => 0.5 * part.joint.range(),
            zm_world::scene::PartKind::Door => 0.9,
        };
        assert!(travel > needed, "{skill}: joint moved {start} -> {stop}");
        // The handle (and the hand holding it) moved with the part.
        let handle_move = (part.handle_pose(stop).translation.vector
            - part.handle_pose(start).translation.vector)
            .norm();
        let first = &plan.frames[(plan.start_frame - 1) as usize];
        let last = &plan.frames[(plan.stop_frame - 1) as usize];
        assert!(
            handle_move > 0.2,
            "{skill}: handle moved only {handle_move} m"
        );
        assert_eq!(first.contact, CONTACT_NONE);
        assert_eq!(last.contact, CONTACT_FURNITURE);
        if part.kind == zm_world::scene::PartKind::Drawer {
            // A drawer slides along its axis without turning.
            let turn = first.state.position(part_index) - last.state.position(part_index);
            let moved =
                part.part_pose(stop).translation.vector - part.part_pose(start).translation.vector;
            assert!((moved - part.joint.axis.into_inner() * -turn).norm() < 1e-9);
        }
    }
}

#[test]
fn unprojected_depth_lands_on_the_scene_surface() {
    let plan = plan_clip(&small_config(5, 1), 0).expect("plan");
    let k = plan.frames.len() / 2;
    let frame = &plan.frames[k];
    let rendered = frame_render::render_plan_frame(&plan, k).expect("frame");
    let mut world = plan.kitchen.mesh(&frame.state);
    world.append(
        &plan
            .hand
            .mesh(&frame.t_world_wrist, frame.grip, &frame.elbow),
    );
    let t_wc = frame.t_cw.inverse();
    let mut checked = 0;
    for y in (3..plan.camera.height).step_by(37) {
        for x in (5..plan.camera.width).step_by(41) {
            let Some(p) = rendered.camera_point(x, y) else {
                continue;
            };
            let distance = nearest_surface_distance(&world, &(t_wc * p));
            assert!(
                distance < 2e-3,
                "pixel ({x}, {y}): {distance} m off any surface"
            );
            checked += 1;
        }
    }
    assert!(checked > 50, "only {checked} pixels saw a surface");
}

fn nearest_surface_distance(mesh: &Mesh, p: &Point3<f64>) -> f64 {
    mesh.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.indices.map(|i| mesh.positions[i as usize]);
            point_triangle_distance(p, &a, &b, &c)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Distance from `p` to triangle `abc`: to its plane when the projection falls inside, else to
/// the nearest edge.
fn point_triangle_distance(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> f64 {
    let n = (b - a).cross(&(c - a));
    if n.norm() < 1e-15 {
        return f64::INFINITY;
    }
    let n = n.normalize();
    let q = p - n * (p - a).dot(&n);
    let inside = [(a, b), (b, c), (c, a)]
        .iter()
        .all(|(u, v)| (*v - *u).cross(&(q - *u)).dot(&n) >= -1e-12);
    if inside {
        return (p - q).norm();
    }
    let segment = |u: &Point3<f64>, v: &Point3<f64>| {
        let d = v - u;
        let t = ((p - u).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        (p - (u + d * t)).norm()
    };
    segment(a, b).min(segment(b, c)).min(segment(c, a))
}

#[test]
fn end_to_end_layout_reads_back_with_the_real_readers() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let root = tmp.path().join("epic_root");
    let config = small_config(7, 2);
    let summary = generate_into(&root, &config);
    assert_eq!((summary.videos, summary.clips), (2, 2));
    assert!(summary.hand_files > 0 && summary.hand_files <= summary.frames);

    let rows = read_annotations(root.join("annotations/EPIC_100_train.csv")).expect("annotations");
    let verbs = read_classes(root.join("annotations/EPIC_100_verb_classes.csv")).expect("verbs");
    let nouns = read_classes(root.join("annotations/EPIC_100_noun_classes.csv")).expect("nouns");
    let truth = read_truth(&root.join("synth_truth.json")).expect("truth");
    assert_eq!(rows.len(), 2);
    assert_eq!((truth.seed, truth.fps), (7, 30.0));
    let mut position_errors = Vec::new();
    let mut angle_errors = Vec::new();
    for row in &rows {
        assert!(
            verbs
                .iter()
                .any(|v| v.id == row.verb_class && v.key == row.verb),
            "{row:?}"
        );
        assert!(nouns.iter().any(|n| n.id == row.noun_class), "{row:?}");
        let video = &truth.videos[&row.video_id];
        let clip = &video.clips[0];
        assert_eq!(
            (
                clip.narration_id.as_str(),
                clip.start_frame,
                clip.stop_frame
            ),
            (row.narration_id.as_str(), row.start_frame, row.stop_frame)
        );
        assert_eq!(
            clip.wrist_world_metric.len() as u64,
            row.stop_frame - row.start_frame + 1
        );

        let fields = read_epic_fields(root.join("fields").join(format!("{}.json", row.video_id)))
            .expect("fields");
        assert_eq!((fields.camera.width, fields.camera.height), (456, 256));
        assert!((fields.camera.fx - 250.0).abs() < 4.0 && fields.camera.cx == 228.0);
        assert!(!fields.points.is_empty() && fields.points.len() <= config.points_per_video);
        // Registered frames carry the true camera with translations in SfM units.
        for (frame, t_cw) in &fields.images {
            if let Some(metric) = clip.t_cw(*frame) {
                assert!(metric.rotation.angle_to(&t_cw.rotation) < 1e-9);
                let expected = metric.translation.vector * video.scale;
                assert!(
                    (t_cw.translation.vector - expected).norm() < 1e-9 * (1.0 + expected.norm())
                );
            }
        }
        let frames_dir = crate::epic::video_frames_dir(&root, &row.participant_id, &row.video_id);
        let video_frames = std::fs::read_dir(&frames_dir).expect("frames dir").count() as u64;
        assert!(video_frames >= row.stop_frame);
        for frame in 1..=video_frames {
            let jpeg = image::open(frame_path(&root, &row.participant_id, &row.video_id, frame))
                .expect("jpeg decodes");
            assert_eq!((jpeg.width(), jpeg.height()), (456, 256));
            let hands_file = writer::hands_path(&root, &row.video_id, frame);
            if !hands_file.exists() {
                continue;
            }
            let hands = read_hands(&hands_file).expect("hands file reads");
            let right = hands.right.as_ref().expect("a right hand");
            assert!(hands.left.is_none());
            let contact = hands.contact_right.expect("contact");
            assert!(contact == CONTACT_NONE || contact == CONTACT_FURNITURE);
            let (Some(wrist), Some(t_cw)) = (clip.wrist_pose(frame), clip.t_cw(frame)) else {
                continue;
            };
            let truth_in_camera = t_cw * wrist;
            position_errors
                .push((Vector3::from(right.joints[0]) - truth_in_camera.translation.vector).norm());
            let r = nalgebra::UnitQuaternion::from_matrix(
                &(right.global_orient * hand_to_gripper_axes()),
            );
            angle_errors.push(r.angle_to(&truth_in_camera.rotation).to_degrees());
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    assert!(
        position_errors.len() > 10,
        "too few detections: {}",
        position_errors.len()
    );
    let (p, a) = (median(&mut position_errors), median(&mut angle_errors));
    assert!(p > 0.002 && p < 0.025, "median wrist error {p} m");
    assert!(a > 0.5 && a < 6.0, "median orientation error {a}°");
}

#[test]
fn an_existing_output_is_kept_unless_overwrite() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let root = tmp.path().join("out");
    std::fs::create_dir(&root).expect("mkdir");
    std::fs::write(root.join("keep.txt"), b"x").expect("write");
    let config = SynthConfig {
        frames_per_clip: [8, 8],
        padding_frames: [0, 0],
        ..small_config(1, 1)
    };
    assert!(matches!(
        generate(&root, &config, &quiet),
        Err(SynthError::OutputExists(_))
    ));
    assert!(root.join("keep.txt").exists());
    let replace = SynthConfig {
        overwrite: true,
        ..config
    };
    generate(&root, &replace, &quiet).expect("overwrite");
    assert!(!root.join("keep.txt").exists() && root.join("synth_truth.json").exists());
    // Nothing is left behind next to the output.
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
        .expect("list")
        .filter_map(Result::ok)
        .filter(|e| e.file_name() != "out")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn invalid_configurations_are_refused() {
    let bad = [
        SynthConfig {
            skills: vec![],
            ..SynthConfig::default()
        },
        SynthConfig {
            clips: 0,
            ..SynthConfig::default()
        },
        SynthConfig {
            fps: 0.0,
            ..SynthConfig::default()
        },
        SynthConfig {
            frames_per_clip: [40, 20],
            ..SynthConfig::default()
        },
        SynthConfig {
            scale_range: [0.0, 1.0],
            ..SynthConfig::default()
        },
    ];
    for config in bad {
        assert!(
            matches!(config.validate(), Err(SynthError::InvalidConfig(_))),
            "{config:?}"
        );
    }
    assert!(SynthConfig::default().validate().is_ok());
}

#[test]
fn the_config_round_trips_through_toml() {
    let config = SynthConfig {
        skills: vec![SynthSkill::HingeClosing],
        clips: 3,
        ..SynthConfig::default()
    };
    let text = toml::to_string(&config).expect("serialize");
    assert!(text.contains("hinge_closing"));
    let back: SynthConfig = toml::from_str(&text).expect("parse");
    assert_eq!(back, config);
    let partial: SynthConfig = toml::from_str("clips = 2\nseed = 9").expect("defaults fill in");
    assert_eq!((partial.clips, partial.seed, partial.fps), (2, 9, 30.0));
}

/// Not a test: writes a small root to `$ZM_SYNTH_PREVIEW` for looking at, and times rendering.
#[test]
#[ignore]
fn preview() {
    let Ok(dir) = std::env::var("ZM_SYNTH_PREVIEW") else {
        eprintln!("set ZM_SYNTH_PREVIEW to a folder");
        return;
    };
    let config = SynthConfig {
        clips: 4,
        overwrite: true,
        ..SynthConfig::default()
    };
    let plan = plan_clip(&config, 0).expect("plan");
    let start = std::time::Instant::now();
    let n = plan.frames.len();
    for k in 0..n {
        let _ = frame_render::render_plan_frame(&plan, k);
    }
    eprintln!(
        "render only: {:.2} ms/frame over {n} frames",
        start.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let start = std::time::Instant::now();
    for k in 0..n {
        let _ = frame_render::render_frame(&plan, k, 30, 90);
    }
    eprintln!(
        "render + effects + jpeg: {:.2} ms/frame",
        start.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    let start = std::time::Instant::now();
    let summary = generate(Path::new(&dir), &config, &quiet).expect("generate");
    eprintln!("{summary:?} in {:.2} s", start.elapsed().as_secs_f64());
    // A contact sheet: one row per clip, columns at the clip's start, middle, stop and after.
    let (w, h) = (config.image_size[0], config.image_size[1]);
    let mut sheet = image::RgbImage::new(w * 4, h * config.clips as u32);
    for c in 0..config.clips {
        let plan = plan_clip(&config, c).expect("plan");
        let mid = (plan.start_frame + plan.stop_frame) / 2;
        let picks = [
            plan.start_frame,
            mid,
            plan.stop_frame,
            plan.frames.len() as u64,
        ];
        for (col, frame) in picks.iter().enumerate() {
            let path = frame_path(
                Path::new(&dir),
                &plan.participant_id,
                &plan.video_id,
                *frame,
            );
            let img = image::open(&path).expect("frame").to_rgb8();
            image::imageops::replace(
                &mut sheet,
                &img,
                i64::from(w) * col as i64,
                i64::from(h) * c as i64,
            );
        }
    }
    sheet
        .save(Path::new(&dir).join("sheet.png"))
        .expect("save sheet");
    let _ = LabelKind::Hand;
}

/// Not a test: where a frame's render time goes.
#[test]
#[ignore]
fn render_breakdown() {
    let config = SynthConfig::default();
    let plan = plan_clip(&config, 0).expect("plan");
    let n = plan.frames.len();
    let time = |label: &str, f: &dyn Fn(usize)| {
        let start = std::time::Instant::now();
        for k in 0..n {
            f(k);
        }
        eprintln!(
            "{label}: {:.3} ms/frame",
            start.elapsed().as_secs_f64() * 1e3 / n as f64
        );
    };
    let scene = |k: usize, plain: bool| {
        let frame = &plan.frames[k];
        let mut world = plan.kitchen.mesh(&frame.state);
        world.append(
            &plan
                .hand
                .mesh(&frame.t_world_wrist, frame.grip, &frame.elbow),
        );
        if plain {
            world
                .triangles
                .iter_mut()
                .for_each(|t| t.material.texture = render::Texture::Plain);
        }
        world
    };
    eprintln!("triangles: {}", scene(0, false).triangle_count());
    time("build meshes", &|k| {
        std::hint::black_box(scene(k, false));
    });
    time("build + render plain", &|k| {
        let world = scene(k, true);
        std::hint::black_box(render::render(
            &[&world],
            &plan.kitchen.lighting,
            &plan.camera,
            &plan.frames[k].t_cw,
        ));
    });
    time("build + render textured", &|k| {
        let world = scene(k, false);
        std::hint::black_box(render::render(
            &[&world],
            &plan.kitchen.lighting,
            &plan.camera,
            &plan.frames[k].t_cw,
        ));
    });
}
