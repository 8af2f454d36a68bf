//! SIGKILLs at random moments of a training run, ACT and DP: every resume continues from the
//! last published checkpoint, no checkpoint is ever unreadable, and the final weights and
//! optimizer state equal an uninterrupted run's, bit for bit.
//!
//! `ZM_KILLS` sets the number of kills per architecture (3 when unset, as CI runs it);
//! `train/bench/kills.sh` runs 20 and prints the figures.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use super::common::*;
use super::{dataset, train_args};

fn kills() -> usize {
    std::env::var("ZM_KILLS")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(3)
}

/// Every file under `dir`, by relative path, except the training state (its wall-clock time
/// differs between runs; its steps and losses are compared on their own).
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n != "state.json") {
                let bytes = std::fs::read(&path).unwrap();
                out.insert(path.strip_prefix(dir).unwrap().to_path_buf(), bytes);
            }
        }
    }
    out
}

/// A checkpoint's content with the run-specific parameter ids taken out: every tensor of every
/// burnpack file by `FILE:module.path` (an optimizer's tensors are keyed by their parameter's
/// id, which is mapped back to that parameter's module path), and every other file's bytes.
/// Parameter ids are drawn at random when a network is built, so two runs that computed the
/// same numbers still write different bytes.
fn content(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let all = files(dir);
    let tensors = |path: &PathBuf| {
        burn_pack::Reader::from_file(dir.join(path))
            .and_then(|r| r.into_tensors())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    };
    let mut id_to_path = BTreeMap::new();
    for path in all
        .keys()
        .filter(|p| p.extension().is_some_and(|e| e == "bpk"))
    {
        for t in tensors(path) {
            if let Some(id) = t.param_id.filter(|_| !t.name.starts_with(char::is_numeric)) {
                id_to_path.insert(id.to_string(), t.name.clone());
            }
        }
    }
    let mut out = BTreeMap::new();
    for (path, bytes) in &all {
        let file = path.display().to_string();
        if path.extension().is_none_or(|e| e != "bpk") {
            out.insert(file, bytes.clone());
            continue;
        }
        for t in tensors(path) {
            let (head, rest) = t.name.split_once('.').unwrap_or((&t.name, ""));
            let name = match id_to_path.get(head) {
                Some(module) => format!("{module}.{rest}"),
                None => t.name.clone(),
            };
            let data = t.into_bytes().unwrap().to_vec();
            out.insert(format!("{file}:{name}"), data);
        }
    }
    out
}

fn saved_step(out: &Path) -> u64 {
    last_state(out).map_or(0, |s| s["step"].as_u64().unwrap())
}

/// A kill moment drawn from the attempt's index: mostly some time after a new checkpoint was
/// published (so the run makes progress), now and then right after the start (before any).
fn moment(i: usize) -> (bool, Duration) {
    let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
    let early = h.is_multiple_of(5);
    (!early, Duration::from_millis(h % 450))
}

fn survive_kills(arch: &str) {
    let count = kills();
    let root = tempfile::tempdir().unwrap();
    if std::env::var_os("ZM_KILLS_KEEP").is_some() {
        println!("kills {arch}: keeping {}", root.path().display());
    }
    let data = dataset(root.path(), &TinySpec::default());
    // `last` refreshed mid-epoch too, so a kill can land anywhere in an epoch; enough epochs
    // that every kill lands before the end.
    let config = write_tiny_config(root.path(), "");
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("save_every_secs = 0.0", "save_every_secs = 0.5")
        // The trunk trains here, so its AdamW moments are part of what must survive the kill.
        .replace("backbone_lr = 0.0", "backbone_lr = 0.0005")
        .replace("epochs = 2", &format!("epochs = {}", 2 + count / 2));
    std::fs::write(&config, text).unwrap();
    let config = config.to_str().unwrap();
    let reference = root.path().join("reference");
    let started = Instant::now();
    let r = run(&train_args(
        &data,
        reference.to_str().unwrap(),
        config,
        arch,
    ));
    assert!(r.status.success(), "{}", stderr(&r));
    let uninterrupted = started.elapsed();
    if std::env::var_os("ZM_KILLS_KEEP").is_some() {
        let _ = root.keep();
        return;
    }
    let total = saved_step(&reference);

    let out = root.path().join("killed");
    let mut args = train_args(&data, out.to_str().unwrap(), config, arch);
    let (mut killed, mut unreadable, mut attempts) = (0, 0, 0);
    let mut resumed_from = Vec::new();
    while killed < count {
        attempts += 1;
        assert!(
            attempts < 4 * count + 4,
            "{arch}: the kills stopped making progress"
        );
        let before = saved_step(&out);
        if before >= total {
            break;
        }
        let mut child = binary()
            .arg("--no-progress")
            .args(&args)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (mut after_a_save, delay) = moment(attempts);
        // The first attempt publishes a checkpoint before it dies: a run with outputs and no
        // checkpoint is refused, rightly, as one that should not be overwritten.
        after_a_save |= before == 0;
        let start = Instant::now();
        while after_a_save
            && saved_step(&out) <= before
            && start.elapsed() < Duration::from_secs(120)
            && child.try_wait().unwrap().is_none()
        {
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(delay);
        let finished = child.try_wait().unwrap().is_some();
        if !finished {
            child.kill().unwrap(); // SIGKILL on Unix
            killed += 1;
        }
        let output = child.wait_with_output().unwrap();
        let log = String::from_utf8_lossy(&output.stderr).into_owned();
        // The resume started from the step that was published before this attempt.
        if before > 0 && log.contains("resuming from") {
            assert!(
                log.contains(&format!("step {before}\n"))
                    || log.contains(&format!("step {before} ")),
                "{arch}: attempt {attempts} should resume at the published step {before}: {log}"
            );
            resumed_from.push(before);
        }
        if out.join("checkpoints/last").exists()
            && zm_model::checkpoint::load(
                &out.join("checkpoints/last"),
                &burn::tensor::Device::flex(),
            )
            .is_err()
        {
            unreadable += 1;
        }
        if out.join("checkpoints/last").exists() && args.last() != Some(&"--resume") {
            args.push("--resume");
        }
        if finished {
            break;
        }
    }
    let done = run(&args);
    assert!(done.status.success(), "{}", stderr(&done));
    let same_losses = train_losses(&out) == train_losses(&reference);
    let (ours, theirs) = (
        content(&out.join("checkpoints/last")),
        content(&reference.join("checkpoints/last")),
    );
    let differing: Vec<_> = theirs
        .iter()
        .filter(|(name, bytes)| ours.get(*name) != Some(bytes))
        .map(|(name, _)| name.clone())
        .collect();
    println!(
        "kills {arch}: the uninterrupted run took {:.1} s; {killed} SIGKILLs in {attempts} attempts, resumed from steps {resumed_from:?} \
         of {total}, {unreadable} unreadable checkpoints, final step {}, {} of {} checkpoint \
         tensors and files differ from an uninterrupted run's, losses {}",
        uninterrupted.as_secs_f64(),
        saved_step(&out),
        differing.len(),
        theirs.len(),
        if same_losses { "equal" } else { "differ" }
    );
    assert!(
        killed >= count.min(1),
        "{arch}: the run finished before it could be killed"
    );
    assert_eq!(
        unreadable, 0,
        "{arch}: a checkpoint was unreadable after a kill"
    );
    assert_eq!(saved_step(&out), total);
    assert!(
        same_losses,
        "{arch}: a killed and resumed run's losses equal the uninterrupted one's"
    );
    assert!(
        differing.is_empty() && ours.len() == theirs.len(),
        "{arch}: the final checkpoint equals the uninterrupted one bit for bit; differing: {differing:?}"
    );
}

#[test]
fn act_survives_sigkills_at_random_moments_bit_for_bit() {
    survive_kills("act");
}

#[test]
fn diffusion_survives_sigkills_at_random_moments_bit_for_bit() {
    survive_kills("diffusion");
}
