//! Structure-aware fuzzing of the LeRobot v3.0 reader (`zm_test_support::fuzz`): damaged copies
//! of an export's `meta/info.json`, episodes table and data file, each imported with
//! `lerobot::import`. The import must refuse with an error that names the damaged file (or its
//! directory), or produce a curated dataset that reopens with every sample consistent. Never a
//! panic, a hang or a blow-up of memory.

use std::path::Path;

use image::{Rgb, RgbImage};
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_datasets::format::{
    ClipInfo, DatasetReader, DatasetSpec, DatasetWriter, Manifest, SampleRow,
};
use zm_datasets::lerobot::{self, INFO_FILE, VideoMode};
use zm_datasets::taxonomy::Skill;
use zm_test_support::fuzz;

const SIZE: (u32, u32) = (8, 8);
const CHUNK: usize = 2;

/// A tiny export: `clips` clips × 3 frames, chunk 2, 8×8 images.
fn export_tiny(tmp: &Path, clips: usize) -> std::path::PathBuf {
    let spec = DatasetSpec {
        skill: Skill::Stirring,
        action_repr: ActionRepr::RelTRelO,
        chunk: CHUNK,
        stride: 1,
        sfm: true,
        image_size: SIZE,
        provenance: serde_json::json!({"tool": "fuzz_lerobot"}),
    };
    let curated = tmp.join("curated");
    let mut writer = DatasetWriter::create(&curated, spec, true).unwrap();
    let root = writer.root().to_path_buf();
    for clip in 0..clips {
        let id = format!("P02_{clip:03}_0");
        let goal = format!("goals/{id}.jpg");
        DatasetWriter::write_image(
            &root,
            &goal,
            &RgbImage::from_pixel(8, 8, Rgb([9, 9, 9])),
            SIZE,
        )
        .unwrap();
        let rows = (0..3)
            .map(|t| {
                let image = format!("frames/{id}/frame_{:010}.jpg", t + 1);
                let img = RgbImage::from_pixel(8, 8, Rgb([(t * 60) as u8, 90, 200]));
                DatasetWriter::write_image(&root, &image, &img, SIZE).unwrap();
                let v = (clip * 3 + t) as f32 * 0.01;
                SampleRow {
                    clip: 0,
                    frame: t as u64 + 1,
                    state: [v, 0.1, 0.6, 0.0, 0.2, -v],
                    action: (0..CHUNK * 6).map(|i| v + i as f32 * 0.001).collect(),
                    action_is_pad: (0..CHUNK).map(|s| t + s + 1 >= 3).collect(),
                    image,
                }
            })
            .collect();
        let info = ClipInfo {
            clip_index: 0,
            narration_id: id,
            video_id: format!("P02_{clip:03}"),
            narration: "stir the soup".into(),
            goal_image: goal,
            samples: 0,
            scale: 1.0,
            intrinsics: Intrinsics::pinhole(8, 8, 6.0, 6.0, 4.0, 4.0),
        };
        writer.add_clip(info, rows).unwrap();
    }
    writer.finish().unwrap();
    let out = tmp.join("lerobot");
    lerobot::export(&curated, &out, VideoMode::None, true, &|_, _| {}).unwrap();
    out
}

/// An accepted import must reopen, and its samples must agree with its manifest.
fn imported_ok(m: &Manifest, out: &Path) -> Result<(), String> {
    let reader = DatasetReader::open(out).map_err(|e| format!("reopen: {e}"))?;
    if reader.manifest() != m {
        return Err("the manifest on disk differs from the one returned".into());
    }
    let mut n = 0u64;
    for row in reader.iter() {
        let row = row.map_err(|e| format!("iter: {e}"))?;
        if row.action.len() != m.chunk * 6
            || !row.state.iter().chain(&row.action).all(|v| v.is_finite())
        {
            return Err(format!("row {n}: bad action or pose"));
        }
        n += 1;
    }
    if n != m.samples {
        return Err(format!("{n} rows, {} announced", m.samples));
    }
    Ok(())
}

/// Fuzzes the file `relative` of a tiny export; errors must name `needle` (relative to the export).
fn fuzz_file(target: &str, relative: &str, needle: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let mut seeds = Vec::new();
    let mut dirs = Vec::new();
    for clips in [2, 1] {
        let dir = export_tiny(&tmp.path().join(format!("seed{clips}")), clips);
        seeds.push(std::fs::read(dir.join(relative)).unwrap());
        dirs.push(dir);
    }
    let src = &dirs[0];
    let out = tmp.path().join("imported");
    let m = lerobot::import(src, &out, true, &|_, _| {}).unwrap();
    imported_ok(&m, &out).unwrap();
    let path = src.join(relative);
    let name = src.join(needle).display().to_string();
    fuzz::run(target, &seeds, |bytes| {
        std::fs::write(&path, bytes).unwrap();
        let result = lerobot::import(src, &out, true, &|_, _| {});
        fuzz::verdict(result, &[&name], |m| imported_ok(m, &out))
    });
}

#[test]
fn fuzz_lerobot_info() {
    fuzz_file("fuzz_lerobot_info", INFO_FILE, INFO_FILE);
}

#[test]
fn fuzz_lerobot_episodes() {
    fuzz_file(
        "fuzz_lerobot_episodes",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/episodes",
    );
}

#[test]
fn fuzz_lerobot_data() {
    fuzz_file(
        "fuzz_lerobot_data",
        "data/chunk-000/file-000.parquet",
        "data",
    );
}
