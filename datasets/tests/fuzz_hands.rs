//! Broken hand files give an error that names the file, never a panic: truncated and garbled
//! `hands.json`, truncated and garbled `.npz` archives, and valid archives whose NPY members are
//! garbled (which exercises the NPY header parsing behind the zip CRC check).

use std::io::{Read, Write};
use std::path::Path;

use nalgebra::{Matrix3, Rotation3};
use npyz::npz::{NpzArchive, NpzWriter};
use proptest::prelude::*;
use zm_datasets::hands::{
    FrameHands, HamerDetections, Hand, JOINT_COUNT, NpzFloat, Side, read_hands, write_hamer_npz,
    write_hands_json,
};

fn joints(seed: f64) -> [[f64; 3]; JOINT_COUNT] {
    let mut joints = [[0.0; 3]; JOINT_COUNT];
    for (i, joint) in joints.iter_mut().enumerate() {
        let t = seed + i as f64;
        *joint = [0.02 * t.sin(), 0.01 * t.cos(), 0.6 + 0.003 * t];
    }
    joints
}

fn orient(seed: f64) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(seed, -0.5 * seed, 1.0 - seed).matrix()
}

fn sample_json_bytes(dir: &Path) -> Vec<u8> {
    let hands = FrameHands {
        left: Some(Hand {
            side: Side::Left,
            joints: joints(0.3),
            global_orient: orient(0.3),
            confidence: 4.0,
        }),
        right: Some(Hand {
            side: Side::Right,
            joints: joints(1.7),
            global_orient: orient(1.7),
            confidence: 21.0,
        }),
        contact_left: Some(3),
        contact_right: Some(-1),
    };
    let path = dir.join("sample.json");
    write_hands_json(&path, &hands).unwrap();
    std::fs::read(&path).unwrap()
}

fn sample_npz_bytes(dir: &Path) -> Vec<u8> {
    let detections = HamerDetections {
        keypoints_3d: vec![joints(0.0), joints(1.0)],
        cam_t_full: vec![[0.1, 0.2, 0.6], [-0.1, 0.1, 0.5]],
        global_orient: vec![orient(0.2), orient(-0.9)],
        is_right: vec![true, false],
        confidence: Some(vec![0.9, 0.7]),
        contact: Some(vec![3, 0]),
    };
    let path = dir.join("sample.npz");
    write_hamer_npz(&path, &detections, NpzFloat::F32).unwrap();
    std::fs::read(&path).unwrap()
}

/// The raw NPY bytes of every member, in archive order.
fn npz_members(npz: &[u8]) -> Vec<(String, Vec<u8>)> {
    let mut archive = NpzArchive::new(std::io::Cursor::new(npz.to_vec())).unwrap();
    let names: Vec<String> = archive
        .zip_archive()
        .file_names()
        .map(str::to_owned)
        .collect();
    names
        .into_iter()
        .map(|name| {
            let mut bytes = Vec::new();
            let mut entry = archive.zip_archive().by_name(&name).unwrap();
            entry.read_to_end(&mut bytes).unwrap();
            (name, bytes)
        })
        .collect()
}

/// A valid zip holding the given (possibly broken) NPY members.
fn zip_members(members: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut npz = NpzWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, bytes) in members {
        let zip = npz.zip_writer();
        zip.start_file(name.as_str(), Default::default()).unwrap();
        zip.write_all(bytes).unwrap();
    }
    npz.zip_writer().finish().unwrap().into_inner()
}

fn garble(bytes: &mut [u8], edits: &[(f64, u8)]) {
    if bytes.is_empty() {
        return;
    }
    for &(at, value) in edits {
        let i = ((at * bytes.len() as f64) as usize).min(bytes.len() - 1);
        bytes[i] = value;
    }
}

/// Reads `bytes` as a hands file named `name`; an error must name the file.
fn read_back(dir: &Path, name: &str, bytes: &[u8]) -> Result<FrameHands, String> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    read_hands(&path).map_err(|e| {
        let message = e.to_string();
        assert!(
            message.contains(&path.display().to_string()),
            "the error does not name the file: {message}"
        );
        message
    })
}

fn edits() -> impl Strategy<Value = Vec<(f64, u8)>> {
    prop::collection::vec((0.0..1.0f64, any::<u8>()), 1..8)
}

/// Bytes that make garbled text likely to stay JSON-ish, so the field checks run too.
fn json_edits() -> impl Strategy<Value = Vec<(f64, u8)>> {
    let byte = prop::sample::select(b"0123456789-.,:[]{}\"e ntl".to_vec());
    prop::collection::vec((0.0..1.0f64, prop_oneof![byte, any::<u8>()]), 1..6)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn truncated_json_is_an_error_naming_the_file(cut in 0.0..1.0f64) {
        let dir = tempfile::tempdir().unwrap();
        let bytes = sample_json_bytes(dir.path());
        let keep = (cut * bytes.len() as f64) as usize;
        prop_assert!(read_back(dir.path(), "frame.json", &bytes[..keep]).is_err());
    }

    #[test]
    fn garbled_json_never_panics(edits in json_edits()) {
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = sample_json_bytes(dir.path());
        garble(&mut bytes, &edits);
        let _ = read_back(dir.path(), "frame.json", &bytes);
    }

    #[test]
    fn truncated_npz_is_an_error_naming_the_file(cut in 0.0..1.0f64) {
        let dir = tempfile::tempdir().unwrap();
        let bytes = sample_npz_bytes(dir.path());
        let keep = (cut * bytes.len() as f64) as usize;
        prop_assert!(read_back(dir.path(), "frame.npz", &bytes[..keep]).is_err());
    }

    #[test]
    fn garbled_npz_never_panics(edits in edits()) {
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = sample_npz_bytes(dir.path());
        garble(&mut bytes, &edits);
        let _ = read_back(dir.path(), "frame.npz", &bytes);
    }

    #[test]
    fn garbled_npy_members_never_panic(
        member in any::<prop::sample::Index>(),
        edits in edits(),
        cut in prop::option::of(0.0..1.0f64),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let mut members = npz_members(&sample_npz_bytes(dir.path()));
        let chosen = member.index(members.len());
        let bytes = &mut members[chosen].1;
        // Most edits land in the small header (the first ~128 bytes), where parsing is.
        let header_edits: Vec<(f64, u8)> = edits
            .iter()
            .map(|&(at, v)| (at * (128.0 / bytes.len() as f64).min(1.0), v))
            .collect();
        garble(bytes, &header_edits);
        if let Some(cut) = cut {
            bytes.truncate((cut * bytes.len() as f64) as usize);
        }
        let _ = read_back(dir.path(), "frame.npz", &zip_members(&members));
    }
}

#[test]
fn an_unknown_extension_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let message = read_back(dir.path(), "frame.pkl", b"\x80\x04").unwrap_err();
    assert!(message.contains(".json or .npz"), "{message}");
}

#[test]
fn a_missing_file_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame_0000000001.json");
    let message = read_hands(&path).unwrap_err().to_string();
    assert!(message.contains(&path.display().to_string()), "{message}");
}

#[test]
fn the_unbroken_samples_read() {
    let dir = tempfile::tempdir().unwrap();
    let json = read_back(dir.path(), "ok.json", &sample_json_bytes(dir.path())).unwrap();
    assert!(json.left.is_some() && json.right.is_some());
    let npz = read_back(dir.path(), "ok.npz", &sample_npz_bytes(dir.path())).unwrap();
    assert_eq!((npz.contact_left, npz.contact_right), (Some(0), Some(3)));
    // Re-zipping the raw members gives the same archive contents back.
    let rezipped = zip_members(&npz_members(&sample_npz_bytes(dir.path())));
    assert_eq!(read_back(dir.path(), "re.npz", &rezipped).unwrap(), npz);
}
