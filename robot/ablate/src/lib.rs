//! zm-ablate: the paper's ablations as one seeded command. Each policy trains on
//! synthetic human video from the dataset generator (shaky moving camera and all) and is
//! deployed zero-shot in the sim kitchen through the executor; the table, a bar chart and the
//! commands that re-run any cell are written to the output folder.
//!
//! A rerun in the same folder reuses every dataset, trained policy and evaluated row already
//! there (a killed run resumes; a half-trained policy continues from its last checkpoint).

pub mod cells;
pub mod chart;
pub mod data;
pub mod report;
pub mod train;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use zm_core::action::DEFAULT_CHUNK;
use zm_world::skill::SynthSkill;

use cells::{EvalCell, RowPolicy, TrainCell, eval_cells, train_cells};
use data::{VideoSpec, ensure_datasets};
use report::{CellResult, Results};
use train::{TrainBudget, TrainedCell, ensure_trained};
use zm_robot::eval::{
    EvalReport, PAPER_CAMERA, PolicyChoice, SimEpisode, TEST_CAMERA, evaluate, wilson_interval,
};
use zm_robot::trained_policy::TrainedPolicy;

/// Policy queries per episode when whole chunks execute (120 steps); a row that executes fewer
/// steps per query gets as many steps in all.
pub const MAX_QUERIES: usize = 12;

#[derive(Debug, thiserror::Error)]
pub enum AblateError {
    #[error("making the data: {0}")]
    Data(String),
    #[error("training {cell}: {reason}")]
    Train { cell: String, reason: String },
    #[error("evaluating {cell}: {reason}")]
    Eval { cell: String, reason: String },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing the report: {0}")]
    Report(String),
    #[error("naming the source commit: {0}")]
    Git(String),
    #[error("{} holds a table made with other settings ({what}); use another --out or delete it", dir.display())]
    OtherRecipe { what: String, dir: PathBuf },
}

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AblateOptions {
    pub skills: Vec<SynthSkill>,
    pub trials: usize,
    pub seed: u64,
    pub out: PathBuf,
    /// Synthetic clips per skill.
    pub clips: usize,
    /// `(width, height)` of the training frames.
    pub image_size: (u32, u32),
    /// The sim camera's `[width, height]` in the trials.
    #[serde(default = "paper_camera")]
    pub camera: [u32; 2],
    pub budget: TrainBudget,
    /// The CI smoke version: checks that the pipeline runs, not the numbers.
    pub quick: bool,
}

fn paper_camera() -> [u32; 2] {
    PAPER_CAMERA
}

impl AblateOptions {
    /// The default table: 50 trials per cell, 40 clips per skill, the small training preset.
    pub fn full(skills: Vec<SynthSkill>, seed: u64, out: PathBuf) -> Self {
        Self {
            skills,
            trials: 50,
            seed,
            out,
            clips: 40,
            image_size: (128, 72),
            camera: PAPER_CAMERA,
            budget: TrainBudget::default_table(),
            quick: false,
        }
    }

    /// `--quick`: 6 clips, a few optimizer steps, 2 trials per cell.
    pub fn quick(skills: Vec<SynthSkill>, seed: u64, out: PathBuf) -> Self {
        Self {
            trials: 2,
            clips: 6,
            image_size: (64, 36),
            camera: TEST_CAMERA,
            budget: TrainBudget::quick(),
            quick: true,
            ..Self::full(skills, seed, out)
        }
    }
}

/// Runs the whole table; returns it after writing `results.{json,md}` and `results.png`.
pub fn run_ablation(options: &AblateOptions) -> Result<Results, AblateError> {
    let started = Instant::now();
    let root = &options.out;
    std::fs::create_dir_all(root).map_err(|e| AblateError::Io {
        path: root.clone(),
        source: e,
    })?;
    check_same_recipe(root, options)?;
    let progress = ProgressBar::new_spinner().with_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    progress.enable_steady_tick(std::time::Duration::from_millis(200));
    let mut results = Vec::new();
    let mut trained_all = Vec::new();
    for &skill in &options.skills {
        let spec = VideoSpec {
            skill,
            clips: options.clips,
            seed: options.seed,
            image_size: options.image_size,
        };
        let trained = train_skill(root, &spec, options, &progress)?;
        progress.set_message(format!("{skill}: evaluating {} rows", eval_cells().len()));
        let rows = evaluate_skill(root, &spec, options, &trained)?;
        results.extend(rows);
        trained_all.extend(trained);
    }
    progress.finish_and_clear();
    let table = Results::new(
        options,
        results,
        trained_all,
        started.elapsed().as_secs_f64(),
    );
    report::write_all(root, &table)?;
    Ok(table)
}

fn train_skill(
    root: &Path,
    spec: &VideoSpec,
    options: &AblateOptions,
    progress: &ProgressBar,
) -> Result<Vec<TrainedCell>, AblateError> {
    let cells = train_cells();
    let variants: Vec<_> = cells.iter().map(|c| c.data).fold(Vec::new(), |mut v, d| {
        if !v.contains(&d) {
            v.push(d);
        }
        v
    });
    ensure_datasets(root, spec, &variants, progress)?;
    cells
        .iter()
        .map(|cell| ensure_trained(root, spec, cell, &options.budget, options.seed, progress))
        .collect()
}

fn evaluate_skill(
    root: &Path,
    spec: &VideoSpec,
    options: &AblateOptions,
    trained: &[TrainedCell],
) -> Result<Vec<CellResult>, AblateError> {
    let policy_of = |cell: &TrainCell| -> Result<Arc<TrainedPolicy>, AblateError> {
        let t = trained
            .iter()
            .find(|t| t.cell == *cell)
            .ok_or_else(|| AblateError::Eval {
                cell: cell.name(),
                reason: "not trained".into(),
            })?;
        TrainedPolicy::load(&t.checkpoint)
            .map(Arc::new)
            .map_err(|e| AblateError::Eval {
                cell: cell.name(),
                reason: e.to_string(),
            })
    };
    let mut loaded: Vec<(TrainCell, Arc<TrainedPolicy>)> = Vec::new();
    for t in trained {
        loaded.push((t.cell, policy_of(&t.cell)?));
    }
    let shared = |cell: &TrainCell| {
        loaded
            .iter()
            .find(|(c, _)| c == cell)
            .map(|(_, p)| Arc::clone(p))
    };
    let jobs: Vec<(EvalCell, SimEpisode, String)> = eval_cells()
        .into_iter()
        .map(|cell| {
            let choice = match cell.policy {
                RowPolicy::Trained(c) => shared(&c).map(PolicyChoice::Trained),
                RowPolicy::VrbLike(c) => shared(&c).map(PolicyChoice::VrbLike),
                RowPolicy::Zero => Some(PolicyChoice::Zero),
                RowPolicy::Scripted => Some(PolicyChoice::Scripted),
            }
            .ok_or_else(|| AblateError::Eval {
                cell: cell.id(),
                reason: "its policy was not trained".into(),
            })?;
            let episode = SimEpisode {
                selection: cell.selection,
                scripted_grasp: cell.scripted_grasp,
                steps_per_query: cell.steps_per_query,
                tracking: cell.tracking,
                image_size: options.camera,
                max_queries: cell
                    .steps_per_query
                    .map_or(MAX_QUERIES, |k| MAX_QUERIES * DEFAULT_CHUNK / k.max(1)),
                ..SimEpisode::new(spec.skill, choice)
            };
            let checkpoint = cell
                .train_cell()
                .and_then(|c| trained.iter().find(|t| t.cell == c))
                .map(|t| t.checkpoint.display().to_string());
            let command = report::eval_command(&cell, spec, options, checkpoint.as_deref());
            Ok((cell, episode, command))
        })
        .collect::<Result<_, AblateError>>()?;
    // Rows evaluated with another camera are other measurements: each camera has its cache.
    let [w, h] = options.camera;
    let cache = root
        .join("eval")
        .join(format!("{w}x{h}"))
        .join(spec.skill.name());
    std::fs::create_dir_all(&cache).map_err(|e| AblateError::Io {
        path: cache.clone(),
        source: e,
    })?;
    jobs.into_par_iter()
        .map(|(cell, episode, command)| {
            let file = cache.join(format!("{}.json", slug(&cell.id())));
            let report = match cached_score(&file, options) {
                Some(r) => r,
                None => {
                    let started = Instant::now();
                    let r =
                        evaluate(&episode, options.trials, options.seed, None).map_err(|e| {
                            AblateError::Eval {
                                cell: cell.id(),
                                reason: e.to_string(),
                            }
                        })?;
                    let wall_s = started.elapsed().as_secs_f64();
                    let mut value =
                        serde_json::to_value(&r).map_err(|e| AblateError::Report(e.to_string()))?;
                    value["wall_s"] = wall_s.into();
                    let json = serde_json::to_vec_pretty(&value)
                        .map_err(|e| AblateError::Report(e.to_string()))?;
                    zm_core::atomic::write_bytes(&file, &json).map_err(|e| AblateError::Io {
                        path: file.clone(),
                        source: e,
                    })?;
                    RowScore {
                        wall_s,
                        ..RowScore::from(&r)
                    }
                }
            };
            let val_l1 = cell
                .train_cell()
                .and_then(|c| trained.iter().find(|t| t.cell == c))
                .and_then(|t| t.val_l1);
            Ok(CellResult {
                skill: spec.skill.name().to_string(),
                group: cell.group,
                row: cell.name.to_string(),
                successes: report.successes,
                trials: report.trials,
                ci95: wilson_interval(report.successes, report.trials, 1.959_963_984_540_054),
                failures_by_stage: report.failures_by_stage.clone(),
                val_l1,
                eval_s: report.wall_s,
                command,
            })
        })
        .collect()
}

/// What the cached datasets and policies depend on: a folder made with other settings is
/// refused rather than silently mixed in (trials and skills may change freely).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Recipe {
    seed: u64,
    clips: usize,
    image_size: (u32, u32),
    budget: TrainBudget,
}

fn check_same_recipe(root: &Path, options: &AblateOptions) -> Result<(), AblateError> {
    let recipe = Recipe {
        seed: options.seed,
        clips: options.clips,
        image_size: options.image_size,
        budget: options.budget,
    };
    let file = root.join("recipe.json");
    if let Some(saved) = std::fs::read(&file)
        .ok()
        .and_then(|b| serde_json::from_slice::<Recipe>(&b).ok())
    {
        if saved != recipe {
            return Err(AblateError::OtherRecipe {
                what: format!("saved {saved:?}, asked {recipe:?}"),
                dir: root.to_path_buf(),
            });
        }
        return Ok(());
    }
    let json =
        serde_json::to_vec_pretty(&recipe).map_err(|e| AblateError::Report(e.to_string()))?;
    zm_core::atomic::write_bytes(&file, &json).map_err(|e| AblateError::Io {
        path: file.clone(),
        source: e,
    })
}

/// What the table keeps of a row's evaluation.
#[derive(Debug, Clone, PartialEq, Deserialize)]
struct RowScore {
    successes: usize,
    trials: usize,
    seed: u64,
    failures_by_stage: std::collections::BTreeMap<String, usize>,
    /// Seconds the row's trials took.
    #[serde(default)]
    wall_s: f64,
}

impl From<&EvalReport> for RowScore {
    fn from(r: &EvalReport) -> Self {
        Self {
            successes: r.successes,
            trials: r.trials,
            seed: r.seed,
            failures_by_stage: r.failures_by_stage.clone(),
            wall_s: 0.0,
        }
    }
}

/// A row evaluated before (its `EvalReport` file) with the same trials and seed.
fn cached_score(file: &Path, options: &AblateOptions) -> Option<RowScore> {
    let text = std::fs::read(file).ok()?;
    let score: RowScore = serde_json::from_slice(&text).ok()?;
    (score.trials == options.trials && score.seed == options.seed).then_some(score)
}

/// A file-name form of a row id.
pub fn slug(id: &str) -> String {
    id.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect::<String>()
        .split('_')
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}
