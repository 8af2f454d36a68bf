//! `--data` naming a LeRobot v3.0 dataset: it is imported into the run folder, trains, and a
//! resumed run reuses the import; one whose current image is H.264 video trains on the decoded
//! frames; a v2.1 dataset stops the run with LeRobot's conversion command.

use zm_datasets::lerobot::{self, VideoMode};

use super::common::*;
use super::{dataset, fails_with, train_args};

#[test]
fn a_lerobot_export_trains_and_resumes_from_its_import() {
    let root = tempfile::tempdir().unwrap();
    let curated = dataset(root.path(), &TinySpec::default());
    let exported = root.path().join("lerobot");
    lerobot::export(
        curated.as_ref(),
        &exported,
        VideoMode::None,
        false,
        &|_, _| {},
    )
    .unwrap();
    let config = write_tiny_config(root.path(), "");
    let out = root.path().join("out");
    let data = exported.to_str().unwrap();
    let mut args = train_args(data, out.to_str().unwrap(), config.to_str().unwrap(), "act");
    args.extend(["--max-steps", "1"]);
    let first = run(&args);
    assert!(first.status.success(), "{}", stderr(&first));
    assert!(
        stderr(&first).contains("a LeRobot dataset; importing it"),
        "{}",
        stderr(&first)
    );
    let imported = out.join("lerobot-import/dataset");
    let a = zm_datasets::format::DatasetReader::open(curated.as_ref()).unwrap();
    let b = zm_datasets::format::DatasetReader::open(&imported).unwrap();
    // The import names frame folders by narration id, as curation does; the images are the same bytes.
    let images = |r: &zm_datasets::format::DatasetReader| {
        let mut v: Vec<String> = r
            .manifest()
            .files
            .iter()
            .filter(|(k, _)| k.ends_with(".jpg"))
            .map(|(_, s)| s.clone())
            .collect();
        v.sort();
        v
    };
    assert_eq!(
        images(&a),
        images(&b),
        "the import holds the curated images"
    );
    assert_eq!(a.len(), b.len());

    let mut again = train_args(data, out.to_str().unwrap(), config.to_str().unwrap(), "act");
    again.extend(["--max-steps", "2", "--resume"]);
    let second = run(&again);
    assert!(second.status.success(), "{}", stderr(&second));
    assert!(
        !stderr(&second).contains("importing it"),
        "a resumed run reuses the import"
    );
}

#[test]
fn a_v21_lerobot_dataset_is_refused_with_the_conversion_command() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("old");
    std::fs::create_dir_all(dir.join("meta")).unwrap();
    std::fs::write(
        dir.join("meta/info.json"),
        r#"{"codebase_version": "v2.1"}"#,
    )
    .unwrap();
    let config = write_tiny_config(root.path(), "");
    let out = root.path().join("out");
    let args = train_args(
        dir.to_str().unwrap(),
        out.to_str().unwrap(),
        config.to_str().unwrap(),
        "act",
    );
    fails_with(&args, "convert_dataset_v21_to_v30");
}

#[test]
fn an_h264_lerobot_export_trains_on_its_decoded_frames() {
    let root = tempfile::tempdir().unwrap();
    let curated = dataset(root.path(), &TinySpec::default());
    let exported = root.path().join("lerobot-h264");
    lerobot::export(
        curated.as_ref(),
        &exported,
        VideoMode::H264,
        false,
        &|_, _| {},
    )
    .unwrap();
    let config = write_tiny_config(root.path(), "");
    let out = root.path().join("out");
    let mut args = train_args(
        exported.to_str().unwrap(),
        out.to_str().unwrap(),
        config.to_str().unwrap(),
        "act",
    );
    args.extend(["--max-steps", "1"]);
    let run = run(&args);
    assert!(run.status.success(), "{}", stderr(&run));
    let a = zm_datasets::format::DatasetReader::open(curated.as_ref()).unwrap();
    let b = zm_datasets::format::DatasetReader::open(&out.join("lerobot-import/dataset")).unwrap();
    assert_eq!(a.len(), b.len(), "every sample imported from the video");
    b.verify().unwrap();
}
