//! LeRobot v3.0 export and import: the round trip gives the same samples and byte-identical
//! images; LeRobot itself (the peer venv, offline) loads the export and trains ACT on it; bad
//! datasets are refused by field.

use std::path::{Path, PathBuf};

use image::RgbImage;
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_datasets::format::{ClipInfo, DatasetReader, DatasetSpec, DatasetWriter, SampleRow};
use zm_datasets::lerobot::{self, INFO_FILE, VideoMode};
use zm_datasets::taxonomy::Skill;

pub(crate) const CHUNK: usize = 5;
pub(crate) const SIZE: (u32, u32) = (48, 32);

/// A curated dataset's image `seed`: `seed` selects the picture.
pub(crate) type Picture = fn(u32) -> RgbImage;

/// Pictures that vary pixel to pixel: every byte of the round trip shows.
pub(crate) fn noise(seed: u32) -> RgbImage {
    RgbImage::from_fn(SIZE.0, SIZE.1, |x, y| {
        let v = x
            .wrapping_mul(31)
            .wrapping_add(y * 17)
            .wrapping_add(seed * 101);
        image::Rgb([(v % 251) as u8, (v * 7 % 253) as u8, (x * 5 + seed) as u8])
    })
}

/// A curated dataset of `clips` clips with `noise` images, laid out as `zm-data curate` does.
fn curated(dir: &Path, clips: usize) {
    curated_with(dir, clips, noise)
}

/// A curated dataset of `clips` clips whose images come from `picture`.
pub(crate) fn curated_with(dir: &Path, clips: usize, picture: Picture) {
    let spec = DatasetSpec {
        skill: Skill::Pouring,
        action_repr: ActionRepr::RelTRelO,
        chunk: CHUNK,
        stride: 3,
        sfm: true,
        image_size: SIZE,
        provenance: serde_json::json!({"test": "lerobot_format"}),
    };
    let mut w = DatasetWriter::create(dir, spec, false).unwrap();
    let root = w.root().to_path_buf();
    for c in 0..clips {
        let id = format!("P01_{c:03}_{c}");
        let goal = format!("goals/{id}.jpg");
        DatasetWriter::write_image(&root, &goal, &picture(1000 + c as u32), SIZE).unwrap();
        let rows: Vec<SampleRow> = (0..3 + c)
            .map(|i| {
                let frame = 10 + 2 * i as u64;
                let image = format!("frames/{id}/frame_{frame:010}.jpg");
                DatasetWriter::write_image(&root, &image, &picture((c * 50 + i) as u32), SIZE)
                    .unwrap();
                SampleRow {
                    clip: 0,
                    frame,
                    state: [c as f32, i as f32, 0.5, -0.25, 1e-3, 3.0],
                    action: (0..CHUNK * 6)
                        .map(|k| (c * 1000 + i * 10 + k) as f32 * 1e-3)
                        .collect(),
                    action_is_pad: (0..CHUNK).map(|k| k + i > CHUNK).collect(),
                    image,
                }
            })
            .collect();
        let info = ClipInfo {
            clip_index: 0,
            narration_id: id,
            video_id: format!("P01_{c:03}"),
            narration: if c % 2 == 0 {
                "pour water".into()
            } else {
                "pour milk into cup".into()
            },
            goal_image: goal,
            samples: 0,
            scale: 1.0 + c as f64,
            intrinsics: Intrinsics::pinhole(SIZE.0, SIZE.1, 30.0, 30.0, 24.0, 16.0),
        };
        w.add_clip(info, rows).unwrap();
    }
    w.finish().unwrap();
}

pub(crate) fn exported(tmp: &Path, clips: usize) -> (PathBuf, PathBuf) {
    let (src, out) = (tmp.join("curated"), tmp.join("lerobot"));
    curated(&src, clips);
    lerobot::export(&src, &out, VideoMode::None, false, &|_, _| {}).unwrap();
    (src, out)
}

#[test]
fn export_then_import_gives_the_same_samples_and_images() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, out) = exported(tmp.path(), 4);
    for file in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let back = tmp.path().join("back");
    let manifest = lerobot::import(&out, &back, false, &|_, _| {}).unwrap();

    let (a, b) = (
        DatasetReader::open(&src).unwrap(),
        DatasetReader::open(&back).unwrap(),
    );
    assert_eq!(b.len(), 3 + 4 + 5 + 6);
    let rows_a: Vec<SampleRow> = a.iter().map(Result::unwrap).collect();
    let rows_b: Vec<SampleRow> = b.iter().map(Result::unwrap).collect();
    assert_eq!(rows_a, rows_b, "samples differ after the round trip");
    assert_eq!(a.manifest().clips, manifest.clips);
    assert_eq!(a.manifest().stats, manifest.stats);
    {
        let (m, n) = (a.manifest(), b.manifest());
        assert_eq!(
            (m.skill, m.action_repr, m.chunk, m.stride, m.sfm),
            (n.skill, n.action_repr, n.chunk, n.stride, n.sfm)
        );
        assert_eq!(
            m.files, n.files,
            "every file (images, samples.parquet) byte-identical"
        );
    }
    b.verify().unwrap();

    let ds = lerobot::LerobotDataset::open(&out).unwrap();
    assert_eq!(ds.tasks, ["pour water", "pour milk into cup"]);
    assert_eq!(ds.info.total_frames, 18);
    assert_eq!(ds.info.splits["train"], "0:4");
}

#[test]
fn lerobot_loads_the_export_and_trains_act_on_it() {
    let test = "lerobot_loads_the_export_and_trains_act_on_it";
    let tmp = tempfile::tempdir().unwrap();
    let (src, out) = exported(tmp.path(), 3);
    // Two JPEG decoders (PIL's libjpeg and the image crate's) may round a pixel differently.
    let tolerance = (1.0 / 255.0, 8.0 / 255.0);
    if let Some(v) = lerobot_check(test, "", &src, &out, tolerance) {
        assert_eq!(v["length"], 3 + 4 + 5);
    }
}

/// Runs `check_export.py` (LeRobot's loader and an ACT step) on the export `out` of `src` in the
/// peer venv, with `tolerance` (mean, 99th percentile) on a few frames' pixel errors in [0, 1];
/// `None` when the venv is absent (the skip is recorded). `modules` names imports it needs
/// beyond LeRobot's.
pub(crate) fn lerobot_check(
    test: &str,
    modules: &str,
    src: &Path,
    out: &Path,
    tolerance: (f64, f64),
) -> Option<serde_json::Value> {
    let needs =
        format!("lerobot.datasets.lerobot_dataset, lerobot.policies.act.modeling_act{modules}");
    let python = zm_test_support::ref_venv::python_or_skip(test, &needs)?;
    let reader = DatasetReader::open(src).unwrap();
    let first = reader.get(0).unwrap();
    // The first frame, the last episode's first and the very last: each episode's place in
    // the data (and in a video file) shows.
    let last_clip = reader.manifest().clips.last().unwrap().samples;
    let images: Vec<serde_json::Value> = [0, reader.len() - last_clip, reader.len() - 1]
        .into_iter()
        .map(|i| {
            let path = reader.get(i).unwrap().image_path;
            let pixels = image::open(&path).unwrap().to_rgb8().into_raw();
            serde_json::json!({"index": i, "pixels": pixels})
        })
        .collect();
    let expected = serde_json::json!({
        "frames": reader.len(), "episodes": reader.manifest().clips.len(), "chunk": CHUNK,
        "state": first.row.state, "action": first.row.action, "action_is_pad": first.row.action_is_pad,
        "images": images, "image_tolerance": [tolerance.0, tolerance.1],
    });
    let dir = out.parent().unwrap();
    let expected_path = dir.join("expected.json");
    std::fs::write(&expected_path, expected.to_string()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/lerobot/check_export.py");
    let run = std::process::Command::new(python)
        .arg(&script)
        .arg(out)
        .arg(&expected_path)
        .env("HF_DATASETS_CACHE", dir.join("hf-cache"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let report = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or("");
    // The figure line CI repeats: length, keys, the ACT step's loss.
    zm_test_support::figure(&format!("{test}: {report}"));
    assert!(
        run.status.success(),
        "LeRobot's check failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(report).unwrap();
    assert_eq!(v["length"], reader.len());
    assert!(v["act_train_step_loss"].as_f64().unwrap().is_finite());
    Some(v)
}

pub(crate) fn edit_info(out: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = out.join(INFO_FILE);
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, v.to_string()).unwrap();
}

pub(crate) fn import_error(out: &Path, tmp: &Path) -> String {
    let err = lerobot::import(out, &tmp.join("refused"), false, &|_, _| {}).unwrap_err();
    let left: Vec<_> = std::fs::read_dir(tmp)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("refused"))
        .collect();
    assert!(left.is_empty(), "a refused import left {left:?}");
    err.to_string()
}

#[test]
fn a_v21_dataset_is_refused_with_lerobots_conversion_command() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, out) = exported(tmp.path(), 1);
    edit_info(&out, |v| v["codebase_version"] = "v2.1".into());
    let e = import_error(&out, tmp.path());
    assert!(
        e.contains("info.json") && e.contains("codebase_version"),
        "{e}"
    );
    assert!(
        e.contains("lerobot.datasets.v30.convert_dataset_v21_to_v30"),
        "{e}"
    );
}

#[test]
fn missing_block_features_and_clock_are_refused_by_field() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, out) = exported(tmp.path(), 2);
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit)> = vec![
        (
            "zeromimic",
            Box::new(|v| {
                v.as_object_mut().unwrap().remove("zeromimic");
            }),
        ),
        (
            "features.action",
            Box::new(|v| v["features"]["action"]["shape"] = serde_json::json!([CHUNK + 1, 6])),
        ),
        (
            "features.observation.images.goal",
            Box::new(|v| v["features"]["observation.images.goal"]["dtype"] = "video".into()),
        ),
        ("timestamp", Box::new(|v| v["fps"] = 7.into())),
        // Every image must have the declared size (it is not resized).
        (
            "the feature says 24×16",
            Box::new(|v| {
                for key in ["observation.images.current", "observation.images.goal"] {
                    v["features"][key]["shape"] = serde_json::json!([16, 24, 3]);
                }
            }),
        ),
        (
            "features.observation.images.current",
            Box::new(|v| {
                v["features"]["observation.images.current"]["shape"] =
                    serde_json::json!([1 << 20, 1 << 20, 3]);
            }),
        ),
    ];
    for (field, edit) in cases {
        let copy = tmp.path().join(format!("case-{}", field.replace('.', "-")));
        copy_dir(&out, &copy);
        edit_info(&copy, edit);
        let e = import_error(&copy, tmp.path());
        assert!(e.contains(field), "{field}: {e}");
    }
}

#[test]
fn export_refuses_to_replace_without_force() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, out) = exported(tmp.path(), 1);
    let e = lerobot::export(&src, &out, VideoMode::None, false, &|_, _| {}).unwrap_err();
    assert!(e.to_string().contains("--force"), "{e}");
    lerobot::export(&src, &out, VideoMode::None, true, &|_, _| {}).unwrap();
}

pub(crate) fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let p = entry.unwrap().path();
        let target = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &target);
        } else {
            std::fs::copy(&p, &target).unwrap();
        }
    }
}
