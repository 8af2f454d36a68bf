//! Simulated evaluation: seeded trials of one skill, the success rate with its 95 % Wilson
//! interval, and failures by stage.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::Point3;
use serde::Serialize;
use zm_core::action::{ActionRepr, DEFAULT_CHUNK};
use zm_world::skill::SynthSkill;

use crate::executor::{EpisodeReport, ExecError, Executor, ExecutorConfig, Outcome, Stage};
use crate::frames::Retargeting;
use crate::grasp::{AntipodalParams, AntipodalSampler, HandleLabelAffordance, SelectionMode};
use crate::kinematics::ArmModel;
use crate::log::{EpisodeLog, LogError};
use crate::policy::{ChunkPolicy, Decoded, ZeroMotionPolicy};
use crate::safety::{SafetyGuard, SafetyLimits};
use crate::sim::{SimConfig, SimError, SimRobot};
use crate::tracking::Tracking;
use crate::trained_policy::TrainedPolicy;
use crate::vrb_like::VrbLikePolicy;

/// Which policy drives the post-grasp phase.
#[derive(Debug, Clone)]
pub enum PolicyChoice {
    /// Hold the pose (the baseline).
    Zero,
    /// The oracle that follows the part's true joint.
    Scripted,
    /// A trained checkpoint, shared by every trial.
    Trained(Arc<TrainedPolicy>),
    /// The VRB-like 2-D baseline on a trained checkpoint's image-space endpoint.
    VrbLike(Arc<TrainedPolicy>),
}

impl PolicyChoice {
    pub fn name(&self) -> String {
        match self {
            PolicyChoice::Zero => "zero".into(),
            PolicyChoice::Scripted => "scripted".into(),
            PolicyChoice::Trained(p) => p.name().into(),
            PolicyChoice::VrbLike(_) => "vrb-like".into(),
        }
    }

    /// The checkpoint directory, or `none`.
    pub fn checkpoint(&self) -> String {
        match self {
            PolicyChoice::Trained(p) | PolicyChoice::VrbLike(p) => p.dir().display().to_string(),
            _ => "none".into(),
        }
    }
}

/// The robot camera of `zm-robot run|eval` and the ablation table: 1280×720, the HD720 mode of
/// the paper's Franka camera (a Zed 2) and the depth resolution of its WidowX camera (a
/// RealSense D435). The grasp cloud is the depth image itself, so a handle seen nearly edge-on
/// needs these pixels; the policy sees the frame resized to its own input size either way.
pub const PAPER_CAMERA: [u32; 2] = [1280, 720];

/// A small camera for tests: the EPIC frame size, a ninth of the pixels of [`PAPER_CAMERA`].
pub const TEST_CAMERA: [u32; 2] = [456, 256];

/// Settings of one simulated episode.
#[derive(Debug, Clone)]
pub struct SimEpisode {
    pub skill: SynthSkill,
    pub arm: ArmModel,
    pub image_size: [u32; 2],
    pub policy: PolicyChoice,
    pub selection: SelectionMode,
    pub max_queries: usize,
    /// Steps executed per query; `None` executes the whole chunk, as the paper does.
    pub steps_per_query: Option<usize>,
    pub tracking: Tracking,
    /// Skip the grasp phase: the arm starts holding the handle with a nominal grasp (the
    /// paper's post-grasp comparison "after a successful grasp").
    pub scripted_grasp: bool,
}

impl SimEpisode {
    /// With the small [`TEST_CAMERA`]; the command line and the table use [`PAPER_CAMERA`].
    pub fn new(skill: SynthSkill, policy: PolicyChoice) -> Self {
        Self {
            skill,
            arm: ArmModel::franka_panda(),
            image_size: TEST_CAMERA,
            policy,
            selection: SelectionMode::paper(),
            max_queries: 12,
            steps_per_query: None,
            tracking: Tracking::Compliant,
            scripted_grasp: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("trial {trial}: cannot set up the simulation")]
    Setup {
        trial: usize,
        #[source]
        source: SimError,
    },
    #[error(transparent)]
    Exec(#[from] ExecError),
    #[error(transparent)]
    Log(#[from] LogError),
}

/// How many times a trial's set-up is redrawn when no reachable placement is found, as an
/// experimenter would re-place the robot.
const MAX_REDRAWS: usize = 20;

/// A simulated trial drawn from `seed`, redrawn from derived seeds while no reachable placement
/// exists. Returns the trial and the seed that made it.
pub fn sim_trial(config: &SimConfig, seed: u64) -> Result<(SimRobot, u64), SimError> {
    let mut last = None;
    for attempt in 0..=MAX_REDRAWS {
        let s = if attempt == 0 {
            seed
        } else {
            trial_seed(seed, attempt)
        };
        match SimRobot::new(config.clone(), s) {
            Ok(sim) => return Ok((sim, s)),
            Err(e @ SimError::NoPlacement(_)) => last = Some(e),
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or(SimError::NoPlacement(config.placement_tries)))
}

/// Runs one episode on a new simulated trial drawn from `seed` (see [`sim_trial`]); returns the
/// report, the simulator after the episode, and the seed of the trial.
pub fn run_sim_episode(
    episode: &SimEpisode,
    seed: u64,
    log: &mut EpisodeLog,
) -> Result<(EpisodeReport, SimRobot, u64), SimError> {
    let config = SimConfig {
        image_size: episode.image_size,
        ..SimConfig::new(episode.skill, episode.arm.clone())
    };
    let (mut sim, seed) = sim_trial(&config, seed)?;
    let calibration = sim.calibration();
    let gripper = sim.config().gripper;
    let guard = SafetyGuard::new(episode.arm.clone(), SafetyLimits::for_arm(&episode.arm));
    let goal = sim.goal_image().clone();
    let policy: Box<dyn ChunkPolicy> = match &episode.policy {
        PolicyChoice::Zero => Box::new(Decoded(ZeroMotionPolicy::default())),
        PolicyChoice::Scripted => sim.oracle(DEFAULT_CHUNK, ActionRepr::default()),
        PolicyChoice::Trained(p) => Box::new(Arc::clone(p)),
        PolicyChoice::VrbLike(p) => Box::new(VrbLikePolicy::new(
            Arc::clone(p),
            calibration.intrinsics,
            seed,
        )),
    };
    let sampler = AntipodalSampler::new(
        gripper,
        AntipodalParams {
            seed,
            ..AntipodalParams::default()
        },
    );
    let config = ExecutorConfig {
        selection: episode.selection,
        max_queries: episode.max_queries,
        steps_per_query: episode.steps_per_query,
        tracking: episode.tracking,
        release_at_end: episode.skill.releases(),
        ..ExecutorConfig::default()
    };
    let task = episode.skill.name().to_string();
    let scripted_grasp = episode.scripted_grasp.then(|| sim.scripted_grasp());
    let executor = Executor::new(
        &mut sim,
        guard,
        Retargeting::with_default_offset(calibration.t_bc),
        gripper,
        log,
        config,
    );
    let result = match scripted_grasp {
        Some(Ok(())) => executor.run_post_grasp(policy.as_ref(), &goal),
        Some(Err(e)) => Ok(failed(Stage::Grasp, e.to_string())),
        None => executor.run(
            &task,
            &HandleLabelAffordance,
            &sampler,
            policy.as_ref(),
            &goal,
        ),
    };
    let report = result.unwrap_or_else(|e| failed(Stage::PostGrasp, format!("robot error: {e}")));
    Ok((report, sim, seed))
}

fn failed(stage: Stage, reason: String) -> EpisodeReport {
    EpisodeReport::empty(Outcome::Failure { stage, reason })
}

/// A failure whose contact point missed the task's handle (or object's graspable part) is the
/// affordance's failure, whatever stage it surfaced in.
fn attribute(report: &EpisodeReport, handle_at_start: &Point3<f64>) -> Outcome {
    match &report.outcome {
        Outcome::Failure { stage, reason } if *stage != Stage::Affordance => {
            let missed = report
                .contact
                .is_some_and(|c| (c - handle_at_start).norm() > 0.06);
            if missed {
                Outcome::Failure {
                    stage: Stage::Affordance,
                    reason: format!(
                        "contact point off the task's handle or object (then: {reason})"
                    ),
                }
            } else {
                report.outcome.clone()
            }
        }
        other => other.clone(),
    }
}

/// One trial's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialResult {
    pub trial: usize,
    pub seed: u64,
    #[serde(flatten)]
    pub outcome: Outcome,
    pub queries: usize,
    pub steps: usize,
    pub candidates: usize,
    pub progress: Option<f64>,
}

/// The evaluation's summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    pub skill: String,
    pub policy: String,
    pub selection: String,
    /// How the chunks were followed (`absolute` or `compliant`).
    pub tracking: String,
    pub seed: u64,
    pub trials: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// 95 % Wilson score interval of the success rate.
    pub ci95: [f64; 2],
    pub failures_by_stage: BTreeMap<String, usize>,
    pub results: Vec<TrialResult>,
    /// Trials the sim could not stage, each replaced by the next seed.
    pub unstaged: Vec<UnstagedTrial>,
}

/// The Wilson score interval for `successes` of `n` at normal quantile `z`.
pub fn wilson_interval(successes: usize, n: usize, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let n = n as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The seed of trial `k` of an evaluation seeded `seed`, and of the `k`-th redraw of a trial
/// (SplitMix64, so trials are independent).
pub fn trial_seed(seed: u64, k: usize) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k as u64 + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A trial the sim could not stage (no reachable placement after every redraw, or no object
/// the arm's gripper can take); the evaluation draws another in its place.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnstagedTrial {
    pub trial: usize,
    pub seed: u64,
    pub reason: String,
}

/// Runs `trials` seeded trials; with `log_dir`, each writes `trial_K.mcap` there.
///
/// A trial the sim cannot stage is recorded in [`EvalReport::unstaged`] and replaced by the next
/// seed, as an experimenter re-sets a scene the robot cannot work in; it counts neither as a
/// success nor as a failure of the system. When more trials are unstaged than were asked for,
/// the skill cannot be staged for this arm and the evaluation fails with the last reason.
pub fn evaluate(
    episode: &SimEpisode,
    trials: usize,
    seed: u64,
    log_dir: Option<&PathBuf>,
) -> Result<EvalReport, EvalError> {
    let mut results = Vec::with_capacity(trials);
    let mut unstaged = Vec::new();
    let mut trial = 0;
    while results.len() < trials {
        let mut log = match log_dir {
            Some(dir) => EpisodeLog::create(&dir.join(format!("trial_{trial}.mcap")))?,
            None => EpisodeLog::disabled(),
        };
        let seed_k = trial_seed(seed, trial);
        let (report, sim, trial_seed_used) = match run_sim_episode(episode, seed_k, &mut log) {
            Ok(ran) => ran,
            Err(source @ (SimError::NoPlacement(_) | SimError::NothingToGrasp(..)))
                if unstaged.len() < trials.max(1) =>
            {
                let reason = source.to_string();
                let mut meta = trial_metadata(episode, "unstaged".into(), seed_k);
                meta.insert("reason".into(), reason.clone());
                log.finish(meta)?;
                unstaged.push(UnstagedTrial {
                    trial,
                    seed: seed_k,
                    reason,
                });
                trial += 1;
                continue;
            }
            Err(source) => return Err(EvalError::Setup { trial, source }),
        };
        let outcome = attribute(&report, &sim.target_in_camera(true));
        log.finish(trial_metadata(episode, outcome.label(), trial_seed_used))?;
        results.push(TrialResult {
            trial,
            seed: trial_seed_used,
            outcome,
            queries: report.queries,
            steps: report.steps,
            candidates: report.candidates,
            progress: report.progress,
        });
        trial += 1;
    }
    Ok(summarize(episode, seed, results, unstaged))
}

/// The `episode` metadata record of a trial's log.
fn trial_metadata(episode: &SimEpisode, outcome: String, seed: u64) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("task".to_string(), episode.skill.name().to_string()),
        ("checkpoint".to_string(), episode.policy.checkpoint()),
        ("policy".to_string(), episode.policy.name()),
        ("outcome".to_string(), outcome),
        ("seed".to_string(), seed.to_string()),
    ])
}

fn summarize(
    episode: &SimEpisode,
    seed: u64,
    results: Vec<TrialResult>,
    unstaged: Vec<UnstagedTrial>,
) -> EvalReport {
    let trials = results.len();
    let successes = results
        .iter()
        .filter(|r| r.outcome == Outcome::Success)
        .count();
    let mut failures_by_stage: BTreeMap<String, usize> = Stage::ALL
        .iter()
        .map(|s| (s.name().to_string(), 0))
        .collect();
    for r in &results {
        if let Outcome::Failure { stage, .. } = &r.outcome {
            *failures_by_stage
                .entry(stage.name().to_string())
                .or_default() += 1;
        }
    }
    EvalReport {
        skill: episode.skill.name().to_string(),
        policy: episode.policy.name(),
        selection: if episode.scripted_grasp {
            "scripted grasp".to_string()
        } else {
            episode.selection.name().to_string()
        },
        tracking: episode.tracking.name().to_string(),
        seed,
        trials,
        successes,
        success_rate: if trials == 0 {
            0.0
        } else {
            successes as f64 / trials as f64
        },
        ci95: wilson_interval(successes, trials, 1.959_963_984_540_054),
        failures_by_stage,
        results,
        unstaged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        // 8 of 10: [0.4902, 0.9433] (Wilson, z = 1.96).
        let [lo, hi] = wilson_interval(8, 10, 1.959_963_984_540_054);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson_interval(0, 20, 1.96);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.1611).abs() < 1e-3, "{hi}");
    }

    #[test]
    fn trial_seeds_differ() {
        let seeds: std::collections::BTreeSet<u64> = (0..100).map(|k| trial_seed(1, k)).collect();
        assert_eq!(seeds.len(), 100);
    }
}
