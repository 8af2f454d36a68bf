//! Damaged inputs for every EPIC reader: files cut short at random points and files with random
//! bytes overwritten. A reader must answer with a `ReadError` that names the file and a field —
//! never panic, never blame the wrong file — and the writers' output must read back unchanged.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use zm_core::camera::Intrinsics;
use zm_datasets::epic::{
    ClassEntry, EpicFields, Narration, SparsePoint, frame_to_timestamp, read_annotations,
    read_classes, read_epic_fields, write_annotations, write_classes, write_epic_fields,
};
use zm_datasets::error::ReadError;

const FPS: f64 = 60.0;

fn narration(index: u64, nouns: &[(&str, u32)]) -> Narration {
    let start_frame = 1 + index * 137;
    let stop_frame = start_frame + 90 + index;
    Narration {
        narration_id: format!("P01_01_{index}"),
        participant_id: "P01".into(),
        video_id: "P01_01".into(),
        narration_timestamp: frame_to_timestamp(start_frame + 3, FPS),
        start_timestamp: frame_to_timestamp(start_frame, FPS),
        stop_timestamp: frame_to_timestamp(stop_frame, FPS),
        start_frame,
        stop_frame,
        narration: format!("open {}, then \"check\" it", nouns[0].0),
        verb: "open".into(),
        verb_class: 3,
        noun: nouns[0].0.into(),
        noun_class: nouns[0].1,
        all_nouns: nouns.iter().map(|(n, _)| n.to_string()).collect(),
        all_noun_classes: nouns.iter().map(|&(_, c)| c).collect(),
    }
}

fn sample_narrations() -> Vec<Narration> {
    vec![
        narration(0, &[("drawer", 8)]),
        narration(1, &[("chef's knife", 4), ("handle of drawer", 12)]),
        narration(2, &[("cupboard", 11), ("it's \"x\"", 299), ("tap", 0)]),
        narration(3, &[("door", 3)]),
    ]
}

fn sample_classes() -> Vec<ClassEntry> {
    vec![
        ClassEntry {
            id: 0,
            key: "take".into(),
            instances: vec!["take".into(), "grab".into(), "pick-up".into()],
            category: "retrieve".into(),
        },
        ClassEntry {
            id: 3,
            key: "open".into(),
            instances: vec!["open".into(), "open-up".into(), "it's open".into()],
            category: "access".into(),
        },
        ClassEntry {
            id: 4,
            key: "close".into(),
            instances: vec!["close".into()],
            category: "access".into(),
        },
    ]
}

fn sample_fields() -> EpicFields {
    let camera = Intrinsics {
        width: 456,
        height: 256,
        fx: 250.36462125008464,
        fy: 249.30219441451652,
        cx: 228.0,
        cy: 128.0,
        distortion: [-0.0193, 0.00355, 0.00103, 0.00079],
    };
    let mut images = BTreeMap::new();
    for frame in (1u64..=30).filter(|f| !f.is_multiple_of(7)) {
        let t = frame as f64 * 0.01;
        let rotation = UnitQuaternion::from_euler_angles(0.1 * t, -0.2 + t, 0.05);
        let t_wc = Isometry3::from_parts(Translation3::new(t, -0.5 * t, 0.1), rotation);
        images.insert(frame, t_wc.inverse());
    }
    let points = (0..25)
        .map(|i| {
            let i = f64::from(i);
            SparsePoint {
                xyz: [0.3 * i.sin(), 0.2 * i.cos(), 1.0 + 0.1 * i],
                rgb: [(i * 10.0) as u8, 255 - (i * 7.0) as u8, 17],
            }
        })
        .collect();
    EpicFields {
        camera_id: 1,
        camera,
        images,
        points,
    }
}

/// One valid file of each kind, written by the crate's writers.
struct Valid {
    _dir: tempfile::TempDir,
    annotations: Vec<u8>,
    classes: Vec<u8>,
    fields_compact: Vec<u8>,
    /// The same reconstruction laid out as the released files are (indented, one number a line).
    fields_pretty: Vec<u8>,
}

fn valid_files() -> Valid {
    let dir = tempfile::tempdir().unwrap();
    let annotations_path = dir.path().join("EPIC_100_train.csv");
    write_annotations(&annotations_path, &sample_narrations()).unwrap();
    let classes_path = dir.path().join("EPIC_100_verb_classes.csv");
    write_classes(&classes_path, &sample_classes()).unwrap();
    let fields_path = dir.path().join("P01_01.json");
    write_epic_fields(&fields_path, &sample_fields()).unwrap();
    let fields_compact = std::fs::read(&fields_path).unwrap();
    let value: serde_json::Value = serde_json::from_slice(&fields_compact).unwrap();
    Valid {
        annotations: std::fs::read(&annotations_path).unwrap(),
        classes: std::fs::read(&classes_path).unwrap(),
        fields_pretty: serde_json::to_vec_pretty(&value).unwrap(),
        fields_compact,
        _dir: dir,
    }
}

fn valid() -> &'static Valid {
    static VALID: std::sync::OnceLock<Valid> = std::sync::OnceLock::new();
    VALID.get_or_init(valid_files)
}

/// Writes `bytes` to a fresh file named `name` and gives back its path (and the folder guard).
fn damaged_file(name: &str, bytes: &[u8]) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    (dir, path)
}

fn flip(bytes: &[u8], flips: &[(usize, u8)]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for &(at, value) in flips {
        let index = at % out.len();
        out[index] = value;
    }
    out
}

/// The error must be a field error naming this file and a field.
fn check_error(err: &ReadError, path: &Path) -> Result<(), TestCaseError> {
    let ReadError::Field {
        path: blamed,
        field,
        ..
    } = err
    else {
        return Err(TestCaseError::fail(format!("not a field error: {err}")));
    };
    prop_assert_eq!(blamed, path);
    prop_assert!(!field.trim().is_empty(), "no field named: {}", err);
    prop_assert!(
        err.to_string().contains(&path.display().to_string()),
        "the message does not name the file: {}",
        err
    );
    Ok(())
}

fn flips_strategy() -> impl Strategy<Value = Vec<(usize, u8)>> {
    prop::collection::vec((any::<usize>(), any::<u8>()), 1..4)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn truncated_annotations_fail_cleanly_or_give_a_prefix(cut in any::<prop::sample::Index>()) {
        let bytes = &valid().annotations;
        let (_dir, path) = damaged_file("EPIC_100_train.csv", &bytes[..cut.index(bytes.len())]);
        match read_annotations(&path) {
            Ok(rows) => {
                let all = sample_narrations();
                prop_assert!(rows.len() <= all.len());
                prop_assert_eq!(&rows[..], &all[..rows.len()]);
            }
            Err(err) => check_error(&err, &path)?,
        }
    }

    #[test]
    fn garbled_annotations_fail_cleanly(flips in flips_strategy()) {
        let (_dir, path) = damaged_file("EPIC_100_train.csv", &flip(&valid().annotations, &flips));
        if let Err(err) = read_annotations(&path) {
            check_error(&err, &path)?;
        }
    }

    #[test]
    fn truncated_classes_fail_cleanly_or_give_a_prefix(cut in any::<prop::sample::Index>()) {
        let bytes = &valid().classes;
        let (_dir, path) = damaged_file("EPIC_100_verb_classes.csv", &bytes[..cut.index(bytes.len())]);
        match read_classes(&path) {
            // The last column is free text, so a cut inside it can leave a valid, shorter value:
            // only the rows before the last one must be intact.
            Ok(rows) => {
                let all = sample_classes();
                prop_assert!(rows.len() <= all.len());
                let complete = rows.len().saturating_sub(1);
                prop_assert_eq!(&rows[..complete], &all[..complete]);
            }
            Err(err) => check_error(&err, &path)?,
        }
    }

    #[test]
    fn garbled_classes_fail_cleanly(flips in flips_strategy()) {
        let (_dir, path) = damaged_file("EPIC_100_verb_classes.csv", &flip(&valid().classes, &flips));
        if let Err(err) = read_classes(&path) {
            check_error(&err, &path)?;
        }
    }

    #[test]
    fn truncated_fields_always_fail_cleanly(cut in any::<prop::sample::Index>(), pretty in any::<bool>()) {
        let bytes = if pretty { &valid().fields_pretty } else { &valid().fields_compact };
        // Every strict prefix of a JSON object is incomplete.
        let (_dir, path) = damaged_file("P01_01.json", &bytes[..cut.index(bytes.len())]);
        match read_epic_fields(&path) {
            Ok(_) => prop_assert!(false, "a truncated file was accepted"),
            Err(err) => check_error(&err, &path)?,
        }
    }

    #[test]
    fn garbled_fields_fail_cleanly(flips in flips_strategy(), pretty in any::<bool>()) {
        let bytes = if pretty { &valid().fields_pretty } else { &valid().fields_compact };
        let (_dir, path) = damaged_file("P01_01.json", &flip(bytes, &flips));
        if let Err(err) = read_epic_fields(&path) {
            check_error(&err, &path)?;
        }
    }
}

fn text() -> impl Strategy<Value = String> {
    prop_oneof![
        "[a-z ,'\"\\\\\n\t-]{0,12}",
        "\\PC{0,8}",
        Just(String::new()),
    ]
}

fn id() -> impl Strategy<Value = String> {
    "[A-Za-z0-9_]{1,10}"
}

/// Timestamps as EPIC writes them (two or three decimals) and finer ones the writer must keep.
fn timestamp() -> impl Strategy<Value = f64> {
    prop_oneof![
        (0u64..400_000_000).prop_map(|ms| ms as f64 / 1000.0),
        (0u64..4_000_000_000).prop_map(|us| us as f64 / 1e6),
    ]
}

fn any_narration() -> impl Strategy<Value = Narration> {
    let ids = (id(), id(), id());
    let times = (
        timestamp(),
        timestamp(),
        timestamp(),
        0u64..1_000_000,
        0u64..1000,
    );
    let words = (text(), text(), 0u32..400, text(), 0u32..400);
    let nouns = prop::collection::vec((text(), 0u32..400), 0..4);
    (ids, times, words, nouns).prop_map(|(ids, times, words, nouns)| {
        let (start, stop) = (times.1.min(times.2), times.1.max(times.2));
        Narration {
            narration_id: ids.0,
            participant_id: ids.1,
            video_id: ids.2,
            narration_timestamp: times.0,
            start_timestamp: start,
            stop_timestamp: stop,
            start_frame: times.3,
            stop_frame: times.3 + times.4,
            narration: words.0,
            verb: words.1,
            verb_class: words.2,
            noun: words.3,
            noun_class: words.4,
            all_nouns: nouns.iter().map(|(n, _)| n.clone()).collect(),
            all_noun_classes: nouns.iter().map(|&(_, c)| c).collect(),
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn any_annotations_round_trip_exactly(rows in prop::collection::vec(any_narration(), 0..6)) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("EPIC_100_train.csv");
        write_annotations(&path, &rows).unwrap();
        prop_assert_eq!(read_annotations(&path).unwrap(), rows);
    }

    #[test]
    fn any_classes_round_trip_exactly(
        entries in prop::collection::vec((id(), prop::collection::vec(text(), 0..4), text()), 0..6)
    ) {
        let classes: Vec<ClassEntry> = entries
            .into_iter()
            .enumerate()
            .map(|(i, (key, instances, category))| ClassEntry { id: i as u32 * 3, key, instances, category })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("EPIC_100_noun_classes.csv");
        write_classes(&path, &classes).unwrap();
        prop_assert_eq!(read_classes(&path).unwrap(), classes);
    }
}

/// The error for a specific, realistic corruption names exactly the damaged field.
fn blamed(err: ReadError) -> (String, String) {
    match err {
        ReadError::Field { field, message, .. } => (field, message),
        other => panic!("expected a field error, got {other}"),
    }
}

#[test]
fn a_non_numeric_stop_frame_is_named_with_its_line() {
    let text = String::from_utf8(valid().annotations.clone()).unwrap();
    let third_row = &sample_narrations()[2];
    let needle = format!(",{},{},", third_row.start_frame, third_row.stop_frame);
    assert!(text.contains(&needle));
    let damaged = text.replacen(&needle, &format!(",{},12O,", third_row.start_frame), 1);
    let (_dir, path) = damaged_file("EPIC_100_train.csv", damaged.as_bytes());
    let (field, message) = blamed(read_annotations(&path).unwrap_err());
    assert_eq!(field, "stop_frame");
    assert!(
        message.contains("line 4") && message.contains("12O"),
        "{message}"
    );
}

#[test]
fn a_bad_quaternion_is_named_with_its_frame() {
    let fields = sample_fields();
    let frame = *fields.images.keys().nth(3).unwrap();
    let mut value: serde_json::Value = serde_json::from_slice(&valid().fields_compact).unwrap();
    let key = zm_datasets::epic::frame_name(frame);
    value["images"][&key][0] = serde_json::json!(3.0);
    let (_dir, path) = damaged_file("P01_01.json", &serde_json::to_vec(&value).unwrap());
    let (field, message) = blamed(read_epic_fields(&path).unwrap_err());
    assert_eq!(field, format!("images.{key}"));
    assert!(message.contains("unit quaternion"), "{message}");

    value["images"][&key][0] = serde_json::json!("one");
    let (_dir, path) = damaged_file("P01_01.json", &serde_json::to_vec(&value).unwrap());
    let (field, _) = blamed(read_epic_fields(&path).unwrap_err());
    assert_eq!(field, format!("images.{key}[0]"));
}

#[test]
fn a_bad_colour_and_a_bad_instance_list_are_named() {
    let mut value: serde_json::Value = serde_json::from_slice(&valid().fields_compact).unwrap();
    value["points"][7][4] = serde_json::json!(-3);
    let (_dir, path) = damaged_file("P01_01.json", &serde_json::to_vec(&value).unwrap());
    assert_eq!(
        blamed(read_epic_fields(&path).unwrap_err()).0,
        "points[7][4]"
    );

    let text = String::from_utf8(valid().classes.clone()).unwrap();
    let damaged = text.replacen("'grab',", "'grab' ", 1);
    let (_dir, path) = damaged_file("EPIC_100_verb_classes.csv", damaged.as_bytes());
    let (field, message) = blamed(read_classes(&path).unwrap_err());
    assert_eq!(field, "instances");
    assert!(message.contains("line 2"), "{message}");
}

#[test]
fn valid_samples_read_back_as_written() {
    let (_d1, path) = damaged_file("a.csv", &valid().annotations);
    assert_eq!(read_annotations(&path).unwrap(), sample_narrations());
    let (_d2, path) = damaged_file("c.csv", &valid().classes);
    assert_eq!(read_classes(&path).unwrap(), sample_classes());
    let expected = sample_fields();
    for bytes in [&valid().fields_compact, &valid().fields_pretty] {
        let (_d3, path) = damaged_file("f.json", bytes);
        let fields = read_epic_fields(&path).unwrap();
        assert_eq!(fields.points, expected.points);
        assert_eq!(fields.camera, expected.camera);
        for (frame, t_cw) in &expected.images {
            let back = fields.images[frame];
            assert!((back.to_homogeneous() - t_cw.to_homogeneous()).norm() < 1e-12);
        }
    }
}
