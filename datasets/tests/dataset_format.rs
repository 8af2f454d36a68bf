//! The curated dataset format: write, reopen lazily, verify checksums, refuse damage.

use image::RgbImage;
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_datasets::format::{
    ClipInfo, DatasetReader, DatasetSpec, DatasetWriter, ROW_GROUP_ROWS, SampleRow,
};
use zm_datasets::taxonomy::Skill;

const CHUNK: usize = 4;

fn spec() -> DatasetSpec {
    DatasetSpec {
        skill: Skill::SlideOpening,
        action_repr: ActionRepr::RelTRelO,
        chunk: CHUNK,
        stride: 2,
        sfm: true,
        image_size: (32, 16),
        provenance: serde_json::json!({"test": true}),
    }
}

fn row(i: usize) -> SampleRow {
    SampleRow {
        clip: 0,
        frame: i as u64 + 1,
        state: [i as f32, 1.0, 2.0, 3.0, 4.0, 5.0],
        action: (0..CHUNK * 6).map(|k| (i * 100 + k) as f32).collect(),
        action_is_pad: (0..CHUNK)
            .map(|k| k == CHUNK - 1 && i.is_multiple_of(2))
            .collect(),
        image: format!("frames/0/frame_{:010}.jpg", i + 1),
    }
}

fn write(dir: &std::path::Path, clips: usize, per_clip: usize) {
    let mut w = DatasetWriter::create(dir, spec(), false).unwrap();
    let root = w.root().to_path_buf();
    let img = RgbImage::from_pixel(64, 32, image::Rgb([10, 200, 30]));
    for c in 0..clips {
        let goal = format!("goals/{c}.jpg");
        DatasetWriter::write_image(&root, &goal, &img, (32, 16)).unwrap();
        let rows: Vec<SampleRow> = (0..per_clip)
            .map(|i| {
                let r = row(c * per_clip + i);
                DatasetWriter::write_image(&root, &r.image, &img, (32, 16)).unwrap();
                r
            })
            .collect();
        let clip = ClipInfo {
            clip_index: 0,
            narration_id: format!("N{c}"),
            video_id: "V".into(),
            narration: "open drawer".into(),
            goal_image: goal,
            samples: 0,
            scale: 1.0,
            intrinsics: Intrinsics::pinhole(32, 16, 20.0, 20.0, 16.0, 8.0),
        };
        w.add_clip(clip, rows).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn round_trip_across_row_groups() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let per_clip = ROW_GROUP_ROWS / 2 + 7;
    write(&dir, 3, per_clip);
    let reader = DatasetReader::open(&dir).unwrap();
    let n = 3 * per_clip;
    assert_eq!(reader.len(), n as u64);
    assert_eq!(reader.manifest().clips.len(), 3);
    reader.verify().unwrap();
    // Random access across group boundaries, in a jumping order.
    for i in [0, n - 1, ROW_GROUP_ROWS - 1, ROW_GROUP_ROWS, 5, n / 2] {
        let s = reader.get(i as u64).unwrap();
        let mut expected = row(i);
        expected.clip = (i / per_clip) as u32;
        assert_eq!(s.row, expected, "sample {i}");
        assert!(s.goal_path.ends_with(format!("goals/{}.jpg", i / per_clip)));
        let img = DatasetReader::load_image(&s.image_path).unwrap();
        assert_eq!(img.dimensions(), (32, 16));
    }
    assert_eq!(reader.iter().count(), n);
    assert!(reader.get(n as u64).is_err());
    // Statistics skip padded chunks: only odd rows have no padding.
    let stats = &reader.manifest().stats;
    assert_eq!(stats.state.count, n as u64);
    assert_eq!(
        stats.action.count,
        (0..n).filter(|i| !i.is_multiple_of(2)).count() as u64
    );
}

#[test]
fn no_partial_dataset_is_left_and_existing_is_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write(&dir, 1, 3);
    // A second writer to the same place refuses without overwrite.
    assert!(DatasetWriter::create(&dir, spec(), false).is_err());
    // A writer dropped before finish leaves the old dataset intact.
    {
        let w = DatasetWriter::create(&dir, spec(), true).unwrap();
        drop(w);
    }
    assert_eq!(DatasetReader::open(&dir).unwrap().len(), 3);
}

#[test]
fn damage_is_detected() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write(&dir, 1, 3);
    let frame = dir.join("frames/0/frame_0000000002.jpg");
    std::fs::write(&frame, b"not a jpeg").unwrap();
    let err = DatasetReader::open(&dir).unwrap().verify().unwrap_err();
    assert!(err.to_string().contains("checksum"), "{err}");

    let samples = dir.join("samples.parquet");
    let bytes = std::fs::read(&samples).unwrap();
    std::fs::write(&samples, &bytes[..bytes.len() / 2]).unwrap();
    let err = DatasetReader::open(&dir)
        .err()
        .expect("truncated parquet must not open");
    assert!(err.to_string().contains("samples.parquet"), "{err}");

    std::fs::write(dir.join("manifest.json"), b"{\"format_version\": 1").unwrap();
    let err = DatasetReader::open(&dir)
        .err()
        .expect("truncated manifest must not open");
    assert!(err.to_string().contains("manifest.json"), "{err}");
}

#[test]
fn a_directory_without_manifest_is_not_a_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let err = DatasetReader::open(tmp.path()).err().unwrap();
    assert!(err.to_string().contains("zm-data curate"), "{err}");
}
