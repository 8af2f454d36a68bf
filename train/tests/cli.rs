//! End-to-end runs of the `zm-train` binary on tiny datasets: outputs, determinism, resume
//! after a real SIGKILL, and the bad inputs that must fail with one clear line.

#[path = "cli/backbone.rs"]
mod backbone;
mod common;
#[path = "cli/fuzz_config.rs"]
mod fuzz_config;
#[path = "cli/kills.rs"]
mod kills;
#[path = "cli/lerobot_data.rs"]
mod lerobot_data;
#[path = "cli/slurm.rs"]
mod slurm;

use std::path::Path;

use common::*;
use zm_core::action::ActionRepr;

fn dataset(root: &Path, spec: &TinySpec) -> String {
    let dir = root.join("data");
    write_dataset(&dir, spec);
    dir.display().to_string()
}

fn train_args<'a>(data: &'a str, out: &'a str, config: &'a str, arch: &'a str) -> Vec<&'a str> {
    vec![
        "--arch", arch, "--data", data, "--out", out, "--config", config,
    ]
}

#[test]
fn act_trains_and_writes_every_output() {
    let root = tempfile::tempdir().unwrap();
    let data = dataset(root.path(), &TinySpec::default());
    let config = write_tiny_config(root.path(), "");
    let config = config.to_str().unwrap();
    let out_a = root.path().join("a");
    let a = run(&train_args(&data, out_a.to_str().unwrap(), config, "act"));
    assert!(a.status.success(), "{}", stderr(&a));
    let summary = stdout(&a);
    assert!(
        summary.contains("zero-motion") && summary.contains("policy / baseline"),
        "{summary}"
    );
    for file in [
        "metrics.csv",
        "loss.png",
        "config.json",
        "summary.json",
        "checkpoints/last/model.bpk",
        "checkpoints/best/config.json",
        "checkpoints/epoch-0002/model.bpk",
    ] {
        assert!(out_a.join(file).is_file(), "missing {file}");
    }
    assert_eq!(train_losses(&out_a).len(), 2);
    // Every checkpoint loads with the model crate's own loader, statistics included.
    for name in ["last", "best", "epoch-0002"] {
        let ckpt = zm_model::checkpoint::load(
            &out_a.join("checkpoints").join(name),
            &burn::tensor::Device::flex(),
        )
        .unwrap();
        let stats = ckpt.meta.normalization.action.unwrap();
        assert_eq!(stats.shape(), &[4, 6], "ACT statistics are per chunk step");
    }
    let state = last_state(&out_a).unwrap();
    assert_eq!(state["epoch"], 2);
    assert_eq!(state["history"].as_array().unwrap().len(), 2);
}

#[test]
fn diffusion_trains_and_resumes_with_its_ema() {
    let root = tempfile::tempdir().unwrap();
    let data = dataset(root.path(), &TinySpec::default());
    let config = write_tiny_config(root.path(), "");
    let config = config.to_str().unwrap();
    let full = root.path().join("full");
    let f = run(&train_args(
        &data,
        full.to_str().unwrap(),
        config,
        "diffusion",
    ));
    assert!(f.status.success(), "{}", stderr(&f));
    let ckpt = zm_model::checkpoint::load(
        &full.join("checkpoints/last"),
        &burn::tensor::Device::flex(),
    )
    .unwrap();
    assert_eq!(ckpt.meta.network.arch(), "diffusion");
    assert!(matches!(
        ckpt.meta.normalization.action,
        Some(zm_model::checkpoint::FeatureStats::MinMax { .. })
    ));
    // Stop after 5 steps (mid-epoch), then resume to the end: same result as straight through.
    let split = root.path().join("split");
    let mut args = train_args(&data, split.to_str().unwrap(), config, "diffusion");
    let mut first = args.clone();
    first.extend(["--max-steps", "5"]);
    let s = run(&first);
    assert!(s.status.success(), "{}", stderr(&s));
    assert_eq!(last_state(&split).unwrap()["step"], 5);
    assert!(last_state(&split).unwrap()["ema_step"].as_u64() == Some(5));
    args.push("--resume");
    let r = run(&args);
    assert!(r.status.success(), "{}", stderr(&r));
    assert_eq!(train_losses(&split), train_losses(&full));
}

fn fails_with(args: &[&str], needle: &str) {
    let out = run(args);
    assert!(!out.status.success(), "expected a failure for {args:?}");
    let err = stderr(&out);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "one error line: {err}");
    assert!(lines[0].contains(needle), "'{needle}' not in: {err}");
}

#[test]
fn bad_inputs_fail_fast_with_one_line() {
    let root = tempfile::tempdir().unwrap();
    let config = write_tiny_config(root.path(), "");
    let config = config.to_str().unwrap();
    let out = root.path().join("out");
    let out = out.to_str().unwrap();
    let missing = root.path().join("nowhere");
    fails_with(
        &train_args(missing.to_str().unwrap(), out, config, "act"),
        "no dataset there",
    );

    let empty = root.path().join("empty");
    write_dataset(
        &empty,
        &TinySpec {
            clips: 0,
            ..TinySpec::default()
        },
    );
    fails_with(
        &train_args(empty.to_str().unwrap(), out, config, "act"),
        "no samples",
    );

    let absolute = root.path().join("absolute");
    write_dataset(
        &absolute,
        &TinySpec {
            repr: ActionRepr::AbsTAbsO,
            ..TinySpec::default()
        },
    );
    fails_with(
        &train_args(absolute.to_str().unwrap(), out, config, "act"),
        "actions are absT+absO",
    );

    let chunk3 = root.path().join("chunk3");
    write_dataset(
        &chunk3,
        &TinySpec {
            chunk: 3,
            ..TinySpec::default()
        },
    );
    fails_with(
        &train_args(chunk3.to_str().unwrap(), out, config, "act"),
        "act.chunk_size is 4",
    );

    let good = root.path().join("good");
    write_dataset(&good, &TinySpec::default());
    let text = std::fs::read_to_string(config)
        .unwrap()
        .replace("lr = 0.001", "lr = 1e30")
        .replace("warmup_steps = 2", "warmup_steps = 0");
    let nan_path = root.path().join("nan.toml");
    std::fs::write(&nan_path, text).unwrap();
    let nan_out = root.path().join("nan-out");
    fails_with(
        &train_args(
            good.to_str().unwrap(),
            nan_out.to_str().unwrap(),
            nan_path.to_str().unwrap(),
            "act",
        ),
        "training stopped",
    );

    fails_with(
        &[
            "--data",
            good.to_str().unwrap(),
            "--out",
            out,
            "--device",
            "cuda",
        ],
        "cuda",
    );
}

#[test]
fn corrupt_frames_are_reported_and_skipped() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("data");
    write_dataset(&data, &TinySpec::default());
    std::fs::write(
        data.join("frames/001/frame_0000000003.jpg"),
        b"definitely not a jpeg",
    )
    .unwrap();
    std::fs::write(data.join("frames/002/frame_0000000005.jpg"), b"").unwrap();
    let config = write_tiny_config(root.path(), "");
    let out = root.path().join("out");
    let r = run(&train_args(
        data.to_str().unwrap(),
        out.to_str().unwrap(),
        config.to_str().unwrap(),
        "act",
    ));
    assert!(r.status.success(), "{}", stderr(&r));
    let log = stderr(&r);
    assert!(
        log.contains("2 unreadable frame(s) skipped (2 samples dropped)"),
        "{log}"
    );
    assert!(stdout(&r).contains("2 unreadable frames"), "{}", stdout(&r));
}

#[test]
fn an_existing_run_is_not_overwritten_by_accident() {
    let root = tempfile::tempdir().unwrap();
    let data = dataset(root.path(), &TinySpec::default());
    let config = write_tiny_config(root.path(), "");
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("epochs = 2", "epochs = 1");
    std::fs::write(&config, text).unwrap();
    let out = root.path().join("out");
    let args = train_args(
        &data,
        out.to_str().unwrap(),
        config.to_str().unwrap(),
        "act",
    );
    assert!(run(&args).status.success());
    fails_with(&args, "already holds a training run");
    let mut again = args.clone();
    again.push("--overwrite");
    assert!(run(&again).status.success());
}
