//! `scripts/slurm/train_skills.sbatch`, the one-skill-per-array-task Slurm job: it parses
//! (`bash -n`), its dry run prints one `zm-train` command per curated skill (in the order of
//! `Skill::ALL`, which `SLURM_ARRAY_TASK_ID` indexes) and skips the missing ones, and one task run
//! for real trains with this crate's binary and resumes a preempted run. No Slurm needed; `bash`
//! is, and its absence fails these tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use zm_datasets::taxonomy::Skill;

use super::common::*;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/slurm/train_skills.sbatch")
}

/// `bash SCRIPT args` with none of the script's settings inherited from the caller's shell.
fn bash(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new("bash");
    cmd.arg(script()).args(args);
    for var in [
        "SLURM_ARRAY_TASK_ID",
        "ZM_TASK",
        "ZM_DRY_RUN",
        "ZM_DATA_ROOT",
        "ZM_OUT_ROOT",
        "ZM_ARCH",
        "ZM_DEVICE",
        "ZM_VARIANT",
        "ZM_CONFIG",
        "ZM_EPOCHS",
        "ZM_TRAIN_BIN",
        "ZM_ROBOT_BIN",
        "ZM_EVAL_TRIALS",
    ] {
        cmd.env_remove(var);
    }
    cmd.envs(env.iter().copied());
    cmd.output()
        .expect("bash must be installed to test scripts/slurm/train_skills.sbatch")
}

fn text(out: &Output) -> String {
    format!("{}{}", stdout(out), stderr(out))
}

/// The `task N: zm-train ...` lines of a dry run.
fn train_lines(out: &str) -> Vec<&str> {
    out.lines()
        .filter(|l| l.starts_with("task ") && l.contains(": zm-train "))
        .collect()
}

#[test]
fn slurm_script_parses_and_its_dry_run_prints_every_skill_task() {
    let check = Command::new("bash")
        .arg("-n")
        .arg(script())
        .output()
        .expect("bash must be installed to test scripts/slurm/train_skills.sbatch");
    assert!(check.status.success(), "bash -n: {}", text(&check));
    let source = std::fs::read_to_string(script()).unwrap();
    for header in [
        "#SBATCH --array=0-8",
        "#SBATCH --gres=gpu:1",
        "set -euo pipefail",
    ] {
        assert!(source.contains(header), "the script lacks '{header}'");
    }
    let help = bash(&["--help"], &[]);
    assert!(help.status.success() && stdout(&help).contains("Usage:"));

    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("datasets");
    let out = root.path().join("cluster");
    let present = [
        Skill::HingeOpening,
        Skill::SlideOpening,
        Skill::Pouring,
        Skill::Stirring,
    ];
    for skill in present {
        let dir = data.join(skill.name());
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("manifest.json"), "").unwrap();
    }
    // A folder without a manifest is no dataset.
    std::fs::create_dir_all(data.join(Skill::HingeClosing.name())).unwrap();
    // A preempted pouring run: its task continues it.
    let pouring = out.join("policies/pouring/act-ours");
    std::fs::create_dir_all(pouring.join("checkpoints/last/train")).unwrap();
    std::fs::write(pouring.join("checkpoints/last/train/state.json"), "{}").unwrap();
    // A finished stirring run: nothing to train, but there is a policy to evaluate.
    let stirring = out.join("policies/stirring/act-ours");
    std::fs::create_dir_all(&stirring).unwrap();
    std::fs::write(stirring.join("summary.json"), "{}").unwrap();
    let (data_s, out_s) = (data.to_str().unwrap(), out.to_str().unwrap());

    let dry = bash(&["--dry-run", data_s, out_s], &[]);
    assert!(dry.status.success(), "{}", text(&dry));
    let printed = stdout(&dry);
    let lines = train_lines(&printed);
    // Stirring is trained already: one command per other dataset.
    assert_eq!(
        lines.len(),
        present.len() - 1,
        "one command per dataset to train: {printed}"
    );
    for (task, skill) in Skill::ALL.iter().enumerate() {
        let name = skill.name();
        let run = out.join("policies").join(name).join("act-ours");
        let prefix = format!("task {task}: ");
        let eval = format!(
            "zm-robot eval --skill {name} --trials 50 --seed 0 --checkpoint {}",
            run.join("checkpoints/best").display()
        );
        let has_eval = printed.lines().any(|l| l == eval);
        let skipped = |why: &str| {
            let wanted = format!("{prefix}skip {name}: {why}");
            assert!(
                printed.lines().any(|l| l.starts_with(&wanted)),
                "'{wanted}' not in: {printed}"
            );
        };
        if *skill == Skill::Stirring {
            skipped("already trained");
            assert!(lines.iter().all(|l| !l.starts_with(&prefix)), "{printed}");
            assert!(has_eval, "no '{eval}': {printed}");
        } else if present.contains(skill) {
            let line = lines
                .iter()
                .find(|l| l.starts_with(&prefix))
                .unwrap_or_else(|| panic!("no command for task {task} ({name}): {printed}"));
            for wanted in [
                format!("--skill {name} "),
                format!("--data {} ", data.join(name).display()),
                format!("--out {} ", run.display()),
                "--arch act ".to_string(),
                "--device cuda ".to_string(),
            ] {
                assert!(line.contains(&wanted), "'{wanted}' not in: {line}");
            }
            assert_eq!(
                line.ends_with(" --resume"),
                *skill == Skill::Pouring,
                "{line}"
            );
            assert!(has_eval, "no '{eval}': {printed}");
        } else {
            skipped("no curated dataset");
            assert!(
                !printed.contains(&format!("eval --skill {name} ")),
                "{printed}"
            );
        }
    }

    // The same through the environment, one task selected, another device and architecture.
    let one = bash(
        &[],
        &[
            ("ZM_DRY_RUN", "1"),
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("ZM_DATA_ROOT", data_s),
            ("ZM_OUT_ROOT", out_s),
            ("ZM_DEVICE", "wgpu"),
            ("ZM_ARCH", "diffusion"),
        ],
    );
    assert!(one.status.success(), "{}", text(&one));
    let printed = stdout(&one);
    let lines = train_lines(&printed);
    assert_eq!(lines.len(), 1, "{printed}");
    assert!(
        lines[0].starts_with("task 2: zm-train --arch diffusion ")
            && lines[0].contains("--skill slide_opening ")
            && lines[0].contains("policies/slide_opening/diffusion-ours ")
            && lines[0].contains("--device wgpu"),
        "{printed}"
    );

    // Outside Slurm and not a dry run, or past the array: refused, nothing run.
    for env in [vec![], vec![("ZM_TASK", "9")]] {
        let refused = bash(&[data_s, out_s], &env);
        assert_eq!(refused.status.code(), Some(2), "{}", text(&refused));
        assert!(
            stderr(&refused).starts_with("error: "),
            "{}",
            text(&refused)
        );
    }
    assert!(!out.join("policies/hinge_opening").exists());
}

#[test]
fn slurm_task_trains_with_the_binary_resumes_and_then_skips() {
    let root = tempfile::tempdir().unwrap();
    let data = root.path().join("datasets");
    // The tiny datasets of these tests are slide_opening ones: array task 2.
    write_dataset(&data.join("slide_opening"), &TinySpec::default());
    let config = write_tiny_config(root.path(), "");
    let out = root.path().join("cluster");
    let run_dir = out.join("policies/slide_opening/act-ours");
    let (data_s, out_s) = (data.to_str().unwrap(), out.to_str().unwrap());
    // Preempted after one step.
    let first = run(&[
        "--arch",
        "act",
        "--data",
        data.join("slide_opening").to_str().unwrap(),
        "--skill",
        "slide_opening",
        "--out",
        run_dir.to_str().unwrap(),
        "--device",
        "cpu",
        "--config",
        config.to_str().unwrap(),
        "--max-steps",
        "1",
    ]);
    assert!(first.status.success(), "{}", stderr(&first));
    assert_eq!(last_state(&run_dir).unwrap()["step"], 1);
    std::fs::remove_file(run_dir.join("summary.json")).unwrap();

    let env = [
        ("ZM_TASK", "2"),
        ("ZM_DEVICE", "cpu"),
        ("ZM_CONFIG", config.to_str().unwrap()),
        ("ZM_TRAIN_BIN", env!("CARGO_BIN_EXE_zm-train")),
        ("RAYON_NUM_THREADS", "2"),
    ];
    let task = bash(&[data_s, out_s], &env);
    assert!(task.status.success(), "{}", text(&task));
    let log = text(&task);
    assert!(log.contains("--resume"), "{log}");
    assert!(log.contains("resume: "), "zm-train did not resume: {log}");
    assert_eq!(last_state(&run_dir).unwrap()["epoch"], 2);
    assert!(run_dir.join("summary.json").is_file());
    let eval = format!(
        "evaluate with: zm-robot eval --skill slide_opening --trials 50 --seed 0 --checkpoint {}",
        run_dir.join("checkpoints/best").display()
    );
    assert!(log.contains(&eval), "{log}");
    assert!(run_dir.join("checkpoints/best/model.bpk").is_file());

    let again = bash(&[data_s, out_s], &env);
    assert!(again.status.success(), "{}", text(&again));
    assert!(
        stdout(&again).contains("task 2: skip slide_opening: already trained"),
        "{}",
        text(&again)
    );
}
