//! `results.json`, `results.md` and the README's "Results" section.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::cells::{EvalCell, Group, RowPolicy};
use super::data::VideoSpec;
use super::train::TrainedCell;
use super::{AblateError, AblateOptions, chart};

/// One evaluated row of one skill.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellResult {
    pub skill: String,
    pub group: Group,
    pub row: String,
    pub successes: usize,
    pub trials: usize,
    /// 95 % Wilson interval of the success rate.
    pub ci95: [f64; 2],
    pub failures_by_stage: BTreeMap<String, usize>,
    /// Held-out L1 of the row's policy on the synthetic human video (m + rad).
    pub val_l1: Option<f64>,
    /// Seconds its trials took (rows run in parallel).
    pub eval_s: f64,
    /// The command that re-runs this row's evaluation.
    pub command: String,
}

/// The whole table.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    pub options: AblateOptions,
    pub rows: Vec<CellResult>,
    pub policies: Vec<TrainedCell>,
    pub wall_s: f64,
    /// Peak resident memory of the process, bytes (Linux).
    pub peak_rss_bytes: Option<u64>,
    /// How the data of each skill is made by hand.
    pub data_commands: BTreeMap<String, Vec<String>>,
}

impl Results {
    pub fn new(
        options: &AblateOptions,
        rows: Vec<CellResult>,
        policies: Vec<TrainedCell>,
        wall_s: f64,
    ) -> Self {
        let data_commands = options
            .skills
            .iter()
            .map(|&skill| {
                let spec = VideoSpec {
                    skill,
                    clips: options.clips,
                    seed: options.seed,
                    image_size: options.image_size,
                };
                let commands = super::cells::DATA_VARIANTS
                    .iter()
                    .flat_map(|v| spec.commands(&options.out, v))
                    .fold(Vec::new(), |mut all, c| {
                        if !all.contains(&c) {
                            all.push(c);
                        }
                        all
                    });
                (skill.name().to_string(), commands)
            })
            .collect();
        Self {
            options: options.clone(),
            rows,
            policies,
            wall_s,
            peak_rss_bytes: peak_rss_bytes(),
            data_commands,
        }
    }
}

/// The `zm-robot eval` command of a row.
pub fn eval_command(
    cell: &EvalCell,
    spec: &VideoSpec,
    options: &AblateOptions,
    checkpoint: Option<&str>,
) -> String {
    let mut c = format!(
        "zm-robot eval --skill {} --trials {} --seed {}",
        spec.skill.name(),
        options.trials,
        options.seed
    );
    if options.camera != zm_robot::eval::PAPER_CAMERA {
        let [w, h] = options.camera;
        c.push_str(&format!(" --image-size {w}x{h}"));
    }
    match (cell.policy, checkpoint) {
        (RowPolicy::Trained(_), Some(dir)) => c.push_str(&format!(" --checkpoint {dir}")),
        (RowPolicy::VrbLike(_), Some(dir)) => {
            c.push_str(&format!(" --checkpoint {dir} --policy vrb-like"))
        }
        (RowPolicy::Zero, _) => c.push_str(" --policy zero"),
        (RowPolicy::Scripted, _) => c.push_str(" --policy scripted"),
        _ => {}
    }
    if cell.tracking != zm_robot::tracking::Tracking::Compliant {
        c.push_str(&format!(" --tracking {}", cell.tracking.name()));
    }
    if let Some(k) = cell.steps_per_query {
        let queries = super::MAX_QUERIES * zm_core::action::DEFAULT_CHUNK / k.max(1);
        c.push_str(&format!(" --steps-per-query {k} --max-queries {queries}"));
    }
    if cell.scripted_grasp {
        c.push_str(" --scripted-grasp");
    } else {
        c.push_str(&format!(" --selection {}", selection_arg(cell)));
    }
    c
}

fn selection_arg(cell: &EvalCell) -> &'static str {
    match cell.selection {
        zm_robot::grasp::SelectionMode::AffordanceAndGrasp { .. } => "paper",
        zm_robot::grasp::SelectionMode::ScoreOnly => "score-only",
        zm_robot::grasp::SelectionMode::AffordancePointOnly => "point-only",
    }
}

fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn pct(x: f64) -> String {
    format!("{:.0} %", 100.0 * x)
}

/// The Markdown table (also the README's Results section).
pub fn markdown(results: &Results) -> String {
    let o = &results.options;
    let skills: Vec<&str> = o.skills.iter().map(|s| s.name()).collect();
    let mut md = String::new();
    md.push_str(&format!(
        "Sim ablations{}: {} trials per cell, seed {}, sim camera {}×{}, {} synthetic clips per \
         skill at {}×{}, policies trained {} epoch(s) with the small preset. Compute on this machine: {:.1} min of \
         training (policies one after another) and {:.1} min of trials (summed over rows, which \
         run in parallel). Wall time and memory of a run from scratch: `docs/ABLATIONS.md`.\n\n",
        if o.quick {
            " (--quick smoke run: the numbers mean nothing)"
        } else {
            ""
        },
        o.trials,
        o.seed,
        o.camera[0],
        o.camera[1],
        o.clips,
        o.image_size.0,
        o.image_size.1,
        o.budget.epochs,
        results
            .policies
            .iter()
            .filter_map(|p| p.train_s)
            .sum::<f64>()
            / 60.0,
        results.rows.iter().map(|r| r.eval_s).sum::<f64>() / 60.0,
    ));
    let mut groups: Vec<Group> = results.rows.iter().map(|r| r.group).collect();
    groups.dedup();
    groups.sort();
    groups.dedup();
    for group in groups {
        md.push_str(&format!("**{}**\n\n| row |", group.title()));
        for s in &skills {
            md.push_str(&format!(" {s} |"));
        }
        md.push_str(" val L1 |\n|---|");
        for _ in &skills {
            md.push_str("---|");
        }
        md.push_str("---|\n");
        let mut names: Vec<&str> = Vec::new();
        for r in results.rows.iter().filter(|r| r.group == group) {
            if !names.contains(&r.row.as_str()) {
                names.push(&r.row);
            }
        }
        for name in names {
            md.push_str(&format!("| {name} |"));
            let mut l1s = Vec::new();
            for s in &skills {
                match results
                    .rows
                    .iter()
                    .find(|r| r.group == group && r.row == name && r.skill == *s)
                {
                    Some(r) => {
                        md.push_str(&format!(
                            " {}/{} ({}–{}) |",
                            r.successes,
                            r.trials,
                            pct(r.ci95[0]),
                            pct(r.ci95[1])
                        ));
                        if let Some(l) = r.val_l1 {
                            l1s.push(format!("{l:.4}"));
                        }
                    }
                    None => md.push_str(" – |"),
                }
            }
            md.push_str(&format!(
                " {} |\n",
                if l1s.is_empty() {
                    "–".into()
                } else {
                    l1s.join(" / ")
                }
            ));
        }
        md.push('\n');
    }
    md.push_str("**Failures by stage (whole system)**\n\n| skill | row | affordance | grasp | approach | post-grasp | safety |\n|---|---|---|---|---|---|---|\n");
    for r in results
        .rows
        .iter()
        .filter(|r| r.group == Group::WholeSystem)
    {
        let f = |k: &str| r.failures_by_stage.get(k).copied().unwrap_or(0);
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            r.skill,
            r.row,
            f("affordance"),
            f("grasp"),
            f("approach"),
            f("post_grasp"),
            f("safety")
        ));
    }
    md
}

/// Writes `results.json`, `results.md` and `results.png` under `root`.
pub fn write_all(root: &Path, results: &Results) -> Result<(), AblateError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e| AblateError::Io { path: p, source: e }
    };
    let json =
        serde_json::to_vec_pretty(results).map_err(|e| AblateError::Report(e.to_string()))?;
    let file = root.join("results.json");
    zm_core::atomic::write_bytes(&file, &json).map_err(io(&file))?;
    let mut md = String::from("# Ablation results\n\n");
    md.push_str(&markdown(results));
    md.push_str("\n![success rates](results.png)\n\n## Re-running a cell\n\n");
    for (skill, commands) in &results.data_commands {
        md.push_str(&format!(
            "Data of {skill}:\n\n```\n{}\n```\n\n",
            commands.join("\n")
        ));
    }
    md.push_str("Policies:\n\n```\n");
    for p in &results.policies {
        md.push_str(&format!("{}\n", p.command));
    }
    md.push_str("```\n\nRows:\n\n```\n");
    for r in &results.rows {
        md.push_str(&format!("{}\n", r.command));
    }
    md.push_str("```\n");
    let file = root.join("results.md");
    zm_core::atomic::write_bytes(&file, md.as_bytes()).map_err(io(&file))?;
    chart::write_chart(&root.join("results.png"), results)
}

/// The line of the Results section that names the commit the table was made from; CI checks
/// that this commit is an ancestor of the checked-out one.
pub const MADE_FROM: &str = "Made from commit";

/// Replaces the README's "Results" section (from `## Results` to the next `## `) with the
/// table of `results`, keeping the rest of the file. `commit` is the source the table was made
/// from (see [`source_commit`]).
pub fn update_readme(
    readme: &Path,
    results: &Results,
    regenerate: &str,
    commit: &str,
) -> Result<(), AblateError> {
    let text = std::fs::read_to_string(readme).map_err(|e| AblateError::Io {
        path: readme.into(),
        source: e,
    })?;
    // The chart travels with the README so the section renders without the run folder.
    let docs = readme.parent().unwrap_or(Path::new(".")).join("docs");
    std::fs::create_dir_all(&docs).map_err(|e| AblateError::Io {
        path: docs.clone(),
        source: e,
    })?;
    let chart = docs.join("ablation.png");
    std::fs::copy(results.options.out.join("results.png"), &chart).map_err(|e| {
        AblateError::Io {
            path: chart.clone(),
            source: e,
        }
    })?;
    let table = docs.join("ablation.md");
    let source = results.options.out.join("results.md");
    let md = std::fs::read_to_string(&source).map_err(|e| AblateError::Io {
        path: source.clone(),
        source: e,
    })?;
    zm_core::atomic::write_bytes(
        &table,
        md.replace("](results.png)", "](ablation.png)").as_bytes(),
    )
    .map_err(|e| AblateError::Io {
        path: table.clone(),
        source: e,
    })?;
    let section = format!(
        "## Results\n\n<!-- generated by zm-ablate; do not edit by hand -->\n\n\
         {MADE_FROM} {commit}. Regenerate this section with:\n\n```sh\n{regenerate}\n```\n\n{}\n\
         ![success rate per cell](docs/ablation.png)\n\n\
         The commands and seeds that re-run every cell are in `docs/ablation.md`; what \
         agrees with the paper and what does not, and why, is in `docs/ABLATIONS.md`.\n",
        markdown(results)
    );
    let updated = match text.find("## Results\n") {
        Some(start) => {
            let rest = &text[start + 3..];
            let end = rest
                .find("\n## ")
                .map(|i| start + 3 + i + 1)
                .unwrap_or(text.len());
            format!("{}{}{}", &text[..start], section, &text[end..])
        }
        None => format!("{}\n\n{section}", text.trim_end()),
    };
    zm_core::atomic::write_bytes(readme, updated.as_bytes()).map_err(|e| AblateError::Io {
        path: readme.into(),
        source: e,
    })
}

/// The commit of the source tree around `dir`, from `git`: its full hash in backticks, followed
/// by "plus uncommitted changes to …" when tracked files differ from it (the README and
/// `docs/`, which the run itself rewrites, aside); outside a repository, "none" with git's
/// reason. Without a `git` program at all it is an error.
pub fn source_commit(dir: &Path) -> Result<String, AblateError> {
    let git = |args: &[&str]| -> Result<String, AblateError> {
        let out = std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .map_err(|e| AblateError::Io {
                path: dir.into(),
                source: e,
            })?;
        if !out.status.success() {
            return Err(AblateError::Git(format!(
                "git {} in {}: {}",
                args.join(" "),
                dir.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        // Only the end is trimmed: a porcelain status line starts with a column of its own.
        Ok(String::from_utf8_lossy(&out.stdout).trim_end().to_string())
    };
    // A README outside a repository (a copy, a test's folder) is stamped as such, and CI's
    // check, which wants a commit, refuses it.
    let head = match git(&["rev-parse", "HEAD"]) {
        Ok(head) => head,
        Err(AblateError::Git(reason)) => return Ok(format!("none: {reason}")),
        Err(e) => return Err(e),
    };
    let changed = git(&[
        "status",
        "--porcelain",
        "--untracked-files=no",
        "--",
        ".",
        ":!README.md",
        ":!docs",
    ])?;
    Ok(if changed.is_empty() {
        format!("`{head}`")
    } else {
        let files: Vec<&str> = changed.lines().map(|l| l.get(3..).unwrap_or(l)).collect();
        format!("`{head}` plus uncommitted changes to {}", files.join(", "))
    })
}
