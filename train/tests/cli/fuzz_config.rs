//! Structure-aware fuzzing of the training config reader (`TrainConfig::with_file`, then
//! `TrainConfig::validate`, as the binary does), with `zm_test_support::fuzz`: damaged copies of
//! the tests' tiny config and of the shipped presets. A damaged file must be refused with an
//! error that names the file (parse errors) or a field (validation errors), or read into a config
//! that is really valid: positive counts, finite learning rates and times, network sizes bounded
//! so that nothing absurd is allocated later. Never a panic or a hang.

use zm_test_support::fuzz::{self, Verdict};
use zm_train::config::{ConfigError, MAX_NETWORK_SIZE};
use zm_train::{Arch, TrainConfig};

use crate::common::write_tiny_config;

/// Every key name of the config, for "the error names a field".
fn key_names() -> Vec<String> {
    fn walk(v: &serde_json::Value, out: &mut Vec<String>) {
        if let serde_json::Value::Object(map) = v {
            for (k, inner) in map {
                out.push(k.clone());
                walk(inner, out);
            }
        }
    }
    let mut out = Vec::new();
    for arch in [Arch::Act, Arch::Diffusion] {
        walk(
            &serde_json::to_value(TrainConfig::paper(arch)).unwrap(),
            &mut out,
        );
    }
    out.sort();
    out.dedup();
    out
}

/// What a config that passed validation must hold, checked independently of `validate`.
fn resolved_ok(c: &TrainConfig) -> Result<(), String> {
    let o = &c.optim;
    if c.epochs == 0 || c.batch_size == 0 || c.loader.prefetch == 0 {
        return Err("a zero count".into());
    }
    if [Some(o.lr), o.backbone_lr, o.grad_clip_norm]
        .iter()
        .flatten()
        .any(|v| !v.is_finite() || *v < 0.0)
    {
        return Err("a learning rate or clip that is not finite and >= 0".into());
    }
    if !(c.checkpoint.save_every_secs.is_finite() && c.checkpoint.save_every_secs >= 0.0) {
        return Err("checkpoint.save_every_secs".into());
    }
    let a = &c.augment;
    if [a.brightness, a.contrast, a.saturation, a.hue, a.max_shift]
        .iter()
        .any(|v| !v.is_finite() || *v < 0.0)
    {
        return Err("augment".into());
    }
    if c.image_size.is_some_and(|[w, h]| w < 32 || h < 32) {
        return Err("image_size".into());
    }
    if c.arch == Arch::Act
        && [
            c.act.dim_model,
            c.act.dim_feedforward,
            c.act.latent_dim,
            c.act.chunk_size,
        ]
        .iter()
        .any(|v| *v == 0 || *v > MAX_NETWORK_SIZE)
    {
        return Err("an ACT size of 0 or over the bound".into());
    }
    Ok(())
}

/// The verdict on one file: `with_file` errors must name the file, `validate` errors a field.
fn check(path: &std::path::Path, keys: &[String]) -> Verdict {
    let name = path.display().to_string();
    match TrainConfig::small(Arch::Act).with_file(path) {
        Err(e) => fuzz::verdict(Err::<(), _>(e), &[&name], |_| Ok(())),
        Ok(config) => match config.validate() {
            Ok(()) => fuzz::verdict(Ok::<_, ConfigError>(config), &[], resolved_ok),
            Err(e) => {
                let message = e.to_string();
                if keys.iter().any(|k| message.contains(k.as_str())) {
                    Verdict::Refused
                } else {
                    Verdict::Breach(format!("the error names no field: {message}"))
                }
            }
        },
    }
}

#[test]
fn fuzz_train_config() {
    let root = tempfile::tempdir().unwrap();
    let tiny = std::fs::read(write_tiny_config(root.path(), "")).unwrap();
    let mut seeds = vec![tiny.clone()];
    for arch in [Arch::Act, Arch::Diffusion] {
        seeds.push(
            toml::to_string(&TrainConfig::small(arch))
                .unwrap()
                .into_bytes(),
        );
    }
    let keys = key_names();
    let path = root.path().join("case.toml");
    // The seeds read and validate; the named bad values are refused by name.
    for seed in &seeds {
        std::fs::write(&path, seed).unwrap();
        assert_eq!(check(&path, &keys), Verdict::Accepted);
    }
    let tiny = String::from_utf8(tiny).unwrap();
    for (from, to, field) in [
        ("epochs = 2", "epochs = 18446744073709551616", "epochs"),
        ("epochs = 2", "epochs = -1", "epochs"),
        ("batch_size = 4", "batch_size = 0", "batch_size"),
        ("lr = 0.001", "lr = nan", "lr"),
        ("lr = 0.001", "lr = inf", "lr"),
        ("image_size = [32, 32]", "image_size = [0, 0]", "image_size"),
        ("dim_model = 16", "dim_model = 4294967296", "dim_model"),
        (
            "save_every_secs = 0.0",
            "save_every_secs = -1.0",
            "save_every_secs",
        ),
    ] {
        std::fs::write(&path, tiny.replace(from, to)).unwrap();
        let refused = TrainConfig::small(Arch::Act)
            .with_file(&path)
            .and_then(|c| c.validate());
        let message = refused.expect_err(to).to_string();
        assert!(message.contains(field), "{to}: {message}");
    }
    fuzz::run("fuzz_train_config", &seeds, |bytes| {
        std::fs::write(&path, bytes).unwrap();
        check(&path, &keys)
    });
}
