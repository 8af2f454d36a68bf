//! Structure-aware fuzzing of the curated dataset's readers (`zm_test_support::fuzz`): damaged
//! copies of files written by the crate's own writers — the manifest, `samples.parquet` and the
//! taxonomy TOML — each fed to the real reader. A reader must refuse with an error that names
//! the file (and the field where it knows one), or return a value that passes the same checks as
//! a clean file: no NaN pose, consistent counts and sizes. Never a panic, a hang or a blow-up of
//! memory, because these files come from disk and disks hold damaged files.

use std::path::Path;

use image::{Rgb, RgbImage};
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_datasets::format::{
    ClipInfo, DatasetReader, DatasetSpec, DatasetWriter, MANIFEST_FILE, Manifest, SAMPLES_FILE,
    SampleRow,
};
use zm_datasets::taxonomy::{DEFAULT_TAXONOMY, Skill, Taxonomy};
use zm_test_support::fuzz;

const SIZE: (u32, u32) = (8, 8);

/// A tiny dataset (`clips` clips × `frames` frames, chunk 2, 8×8 images) at `dir`.
fn write_tiny(dir: &Path, clips: usize, frames: usize) {
    let chunk = 2;
    let spec = DatasetSpec {
        skill: Skill::SlideOpening,
        action_repr: ActionRepr::RelTRelO,
        chunk,
        stride: 1,
        sfm: true,
        image_size: SIZE,
        provenance: serde_json::json!({"tool": "fuzz_formats"}),
    };
    let mut writer = DatasetWriter::create(dir, spec, true).unwrap();
    let root = writer.root().to_path_buf();
    for clip in 0..clips {
        let mut rows = Vec::new();
        for t in 0..frames {
            let image = format!("frames/{clip:03}/frame_{t:010}.jpg");
            let img = RgbImage::from_pixel(SIZE.0, SIZE.1, Rgb([(t * 30) as u8, 90, 200]));
            DatasetWriter::write_image(&root, &image, &img, SIZE).unwrap();
            let v = (clip * frames + t) as f32 * 0.01;
            rows.push(SampleRow {
                clip: 0,
                frame: t as u64,
                state: [v, 0.1, 0.6, 0.0, 0.2, -v],
                action: (0..chunk * 6).map(|i| v + i as f32 * 0.001).collect(),
                action_is_pad: (0..chunk).map(|s| t + s + 1 >= frames).collect(),
                image,
            });
        }
        let goal = format!("goals/{clip:03}.jpg");
        std::fs::create_dir_all(root.join("goals")).unwrap();
        std::fs::copy(root.join(&rows[frames - 1].image), root.join(&goal)).unwrap();
        let info = ClipInfo {
            clip_index: 0,
            narration_id: format!("P01_{clip:03}_0"),
            video_id: format!("P01_{clip:03}"),
            narration: "open drawer".into(),
            goal_image: goal,
            samples: 0,
            scale: 1.5,
            intrinsics: Intrinsics::pinhole(SIZE.0, SIZE.1, 7.0, 7.0, 4.0, 4.0),
        };
        writer.add_clip(info, rows).unwrap();
    }
    writer.finish().unwrap();
}

/// The invariants of a manifest that a clean dataset has (the reader checks them too; they are
/// spelled out again here so a reader that stops checking is caught).
fn manifest_ok(m: &Manifest) -> Result<(), String> {
    if m.chunk == 0 || m.stride == 0 || m.image_width == 0 || m.image_height == 0 {
        return Err("a zero size".into());
    }
    let per_clip: u64 = m.clips.iter().map(|c| c.samples).sum();
    if per_clip != m.samples {
        return Err(format!(
            "clips hold {per_clip} samples, manifest says {}",
            m.samples
        ));
    }
    for (i, c) in m.clips.iter().enumerate() {
        let k = &c.intrinsics;
        let finite = [c.scale, k.fx, k.fy, k.cx, k.cy]
            .iter()
            .all(|v| v.is_finite());
        if !finite || c.scale <= 0.0 || k.fx <= 0.0 || k.fy <= 0.0 || k.width == 0 || k.height == 0
        {
            return Err(format!("clip {i}: bad scale or camera"));
        }
        if c.clip_index as usize != i {
            return Err(format!("clip {i} has index {}", c.clip_index));
        }
    }
    for (name, s, dim) in [
        ("state", &m.stats.state, 6),
        ("action", &m.stats.action, m.chunk.saturating_mul(6)),
    ] {
        if [&s.mean, &s.std, &s.min, &s.max]
            .iter()
            .any(|v| v.len() != dim)
        {
            return Err(format!("stats.{name}: not {dim} components"));
        }
        if s.std.iter().any(|v| *v < 0.0) {
            return Err(format!("stats.{name}: negative std"));
        }
    }
    Ok(())
}

#[test]
fn fuzz_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let mut seeds = Vec::new();
    for (name, clips) in [("a", 2), ("b", 1), ("c", 0)] {
        let dir = tmp.path().join(name);
        write_tiny(&dir, clips, 4);
        let seed = std::fs::read(dir.join(MANIFEST_FILE)).unwrap();
        assert_eq!(manifest_ok(&Manifest::read(&dir).unwrap()), Ok(()));
        seeds.push(seed);
    }
    let case = tmp.path().join("case");
    std::fs::create_dir_all(&case).unwrap();
    let path = case.join(MANIFEST_FILE);
    let name = path.display().to_string();
    fuzz::run("fuzz_manifest", &seeds, |bytes| {
        std::fs::write(&path, bytes).unwrap();
        fuzz::verdict(Manifest::read(&case), &[&name], manifest_ok)
    });
}

/// Reads every sample of an opened dataset; each must be consistent with the manifest.
fn samples_ok(reader: &DatasetReader) -> Result<(), String> {
    let m = reader.manifest();
    manifest_ok(m)?;
    let mut n = 0u64;
    for row in reader.iter() {
        let row = row.map_err(|e| format!("iter: {e}"))?;
        if row.action.len() != m.chunk * 6 || row.action_is_pad.len() != m.chunk {
            return Err(format!("row {n}: action width"));
        }
        if !row.state.iter().chain(&row.action).all(|v| v.is_finite()) {
            return Err(format!("row {n}: a non-finite pose"));
        }
        if row.clip as usize >= m.clips.len() {
            return Err(format!("row {n}: clip {} not in the manifest", row.clip));
        }
        n += 1;
    }
    if n != reader.len() {
        return Err(format!("{n} rows read, {} announced", reader.len()));
    }
    Ok(())
}

#[test]
fn fuzz_samples_parquet() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("data");
    write_tiny(&dir, 2, 4);
    let samples = dir.join(SAMPLES_FILE);
    let seeds = vec![std::fs::read(&samples).unwrap()];
    samples_ok(&DatasetReader::open(&dir).unwrap()).unwrap();
    let name = samples.display().to_string();
    fuzz::run("fuzz_samples_parquet", &seeds, |bytes| {
        std::fs::write(&samples, bytes).unwrap();
        let read = DatasetReader::open(&dir).and_then(|reader| {
            // Errors of the row groups are the reader's errors too: collect them first.
            for row in reader.iter() {
                row?;
            }
            Ok(reader)
        });
        fuzz::verdict(read, &[&name], samples_ok)
    });
}

fn taxonomy_ok(t: &Taxonomy) -> Result<(), String> {
    match t.skills.iter().find(|(_, r)| r.verbs.is_empty()) {
        Some((skill, _)) => Err(format!("{skill:?}: no verbs")),
        None => Ok(()),
    }
}

#[test]
fn fuzz_taxonomy_toml() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("taxonomy.toml");
    let name = path.display().to_string();
    assert_eq!(taxonomy_ok(&Taxonomy::default_mapping()), Ok(()));
    let seeds = vec![DEFAULT_TAXONOMY.as_bytes().to_vec()];
    fuzz::run("fuzz_taxonomy_toml", &seeds, |bytes| {
        std::fs::write(&path, bytes).unwrap();
        fuzz::verdict(Taxonomy::read(&path), &[&name], taxonomy_ok)
    });
}
