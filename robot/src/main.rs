//! `zm-robot`: run one episode on the simulator or a bridged robot, or evaluate a skill over
//! seeded simulated trials.

use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use zm_core::action::{ActionRepr, DEFAULT_CHUNK};

use zm_robot::bridge::{BridgeConfig, BridgeRobot};
use zm_robot::eval::{PolicyChoice, SimEpisode, evaluate, run_sim_episode};
use zm_robot::executor::{Executor, ExecutorConfig};
use zm_robot::frames::{Calibration, Retargeting};
use zm_robot::grasp::{
    Affordance, AntipodalParams, AntipodalSampler, GraspGroupSource, GraspSource, SelectionMode,
    VrbJsonAffordance,
};
use zm_robot::gripper::GripperGeometry;
use zm_robot::kinematics::ArmModel;
use zm_robot::log::{EpisodeLog, read_back};
use zm_robot::policy::{ChunkPolicy, Decoded, ZeroMotionPolicy};
use zm_robot::safety::{SafetyGuard, SafetyLimits};
use zm_robot::sim::skill_from_task;
use zm_robot::trained_policy::TrainedPolicy;
use zm_robot::vrb_like::VrbLikePolicy;

#[derive(Parser)]
#[command(
    name = "zm-robot",
    version,
    about = "ZeroMimic robot executor: sim, bridge, eval"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum RobotKind {
    Sim,
    Bridge,
}

#[derive(Clone, Copy, ValueEnum)]
enum PolicyArg {
    /// Hold the pose (the baseline a trained policy must beat).
    Zero,
    /// Follow the part's true joint (sim oracle).
    Scripted,
    /// The checkpoint's own prediction (the default with --checkpoint).
    Trained,
    /// The VRB-like 2-D baseline on the checkpoint: its endpoint pixel at a random depth,
    /// a straight line, the orientation fixed.
    VrbLike,
}

#[derive(Clone, Copy, ValueEnum)]
enum SelectionArg {
    /// Best grasp within 3 cm of the affordance point (the paper).
    Paper,
    /// Ablation: best grasp score anywhere.
    ScoreOnly,
    /// Ablation: the affordance point with the initial gripper orientation.
    PointOnly,
}

impl SelectionArg {
    fn mode(self) -> SelectionMode {
        match self {
            SelectionArg::Paper => SelectionMode::paper(),
            SelectionArg::ScoreOnly => SelectionMode::ScoreOnly,
            SelectionArg::PointOnly => SelectionMode::AffordancePointOnly,
        }
    }
}

#[derive(clap::Args)]
struct Common {
    /// A checkpoint directory trained by zm-train (or a LeRobot one).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// The post-grasp policy (default: trained with --checkpoint, zero without).
    #[arg(long, value_enum)]
    policy: Option<PolicyArg>,
    /// Sim only: skip the grasp phase and start holding the handle with a nominal grasp
    /// (the post-grasp comparisons "after a successful grasp").
    #[arg(long)]
    scripted_grasp: bool,
    /// Built-in arm (franka_panda, widowx_250s) or an arm .json file.
    #[arg(long, default_value = "franka_panda")]
    arm: String,
    #[arg(long, value_enum, default_value = "paper")]
    selection: SelectionArg,
    /// Policy queries per episode.
    #[arg(long, default_value_t = 12)]
    max_queries: usize,
    /// Execute only the first K steps of each chunk before querying again (default: the
    /// whole chunk, as the paper does).
    #[arg(long)]
    steps_per_query: Option<usize>,
    /// Simulated camera size, WIDTHxHEIGHT.
    #[arg(long, default_value = "456x256")]
    image_size: String,
}

#[derive(Subcommand)]
enum Command {
    /// One episode: grasp phase, then the post-grasp policy loop.
    Run {
        #[arg(long, value_enum)]
        robot: RobotKind,
        #[arg(long)]
        task: String,
        /// Camera calibration JSON (T_bc + intrinsics); required for the bridge.
        #[arg(long)]
        calib: Option<PathBuf>,
        /// Write the episode's MCAP log here.
        #[arg(long)]
        log: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The bridge server (loopback unless --allow-remote).
        #[arg(long, default_value = "127.0.0.1:7070")]
        bridge: SocketAddr,
        #[arg(long)]
        allow_remote: bool,
        /// Environment variable holding the bridge's shared token.
        #[arg(long, default_value = "ZM_BRIDGE_TOKEN")]
        token_env: String,
        /// VRB-style affordance JSON (needed on a real robot).
        #[arg(long)]
        affordance: Option<PathBuf>,
        /// AnyGrasp/graspnet GraspGroup .npy (N×17); otherwise the antipodal sampler.
        #[arg(long)]
        grasps: Option<PathBuf>,
        /// A photo of the achieved goal (the simulator renders its own).
        #[arg(long)]
        goal: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Seeded simulated trials of one skill.
    Eval {
        /// slide_opening, slide_closing, hinge_opening, hinge_closing (or "open drawer", ...).
        #[arg(long)]
        skill: String,
        #[arg(long, default_value_t = 10)]
        trials: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        /// Write trial_K.mcap logs into this directory.
        #[arg(long)]
        log_dir: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Print a log's topics, message counts and metadata.
    Inspect { file: PathBuf },
}

fn image_size(text: &str) -> Result<[u32; 2]> {
    let (w, h) = text
        .split_once('x')
        .with_context(|| format!("--image-size '{text}' is not WIDTHxHEIGHT"))?;
    let size = [w.parse::<u32>()?, h.parse::<u32>()?];
    if size.contains(&0) {
        bail!("--image-size must be positive");
    }
    Ok(size)
}

fn policy_choice(common: &Common) -> Result<PolicyChoice> {
    let checkpoint = || -> Result<Arc<TrainedPolicy>> {
        let dir = common
            .checkpoint
            .as_ref()
            .context("--policy trained and vrb-like need --checkpoint DIR")?;
        Ok(Arc::new(TrainedPolicy::load(dir)?))
    };
    let default = if common.checkpoint.is_some() {
        PolicyArg::Trained
    } else {
        PolicyArg::Zero
    };
    Ok(match common.policy.unwrap_or(default) {
        PolicyArg::Zero => PolicyChoice::Zero,
        PolicyArg::Scripted => PolicyChoice::Scripted,
        PolicyArg::Trained => PolicyChoice::Trained(checkpoint()?),
        PolicyArg::VrbLike => PolicyChoice::VrbLike(checkpoint()?),
    })
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        // A closed pipe (`zm-robot eval | head`) is the reader's choice, not a failure.
        let broken_pipe = e
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe);
        if !broken_pipe {
            eprintln!("zm-robot: {e:#}");
            std::process::exit(1);
        }
    }
}

/// Writes to stdout, returning an error instead of panicking when the pipe is closed.
fn out(text: &str) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    stdout.write_all(text.as_bytes())?;
    stdout.write_all(b"\n")?;
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Eval {
            skill,
            trials,
            seed,
            json,
            log_dir,
            common,
        } => {
            let policy = policy_choice(&common)?;
            let episode = SimEpisode {
                arm: ArmModel::by_name_or_file(&common.arm)?,
                image_size: image_size(&common.image_size)?,
                selection: common.selection.mode(),
                max_queries: common.max_queries,
                steps_per_query: common.steps_per_query,
                scripted_grasp: common.scripted_grasp,
                ..SimEpisode::new(skill_from_task(&skill)?, policy)
            };
            if let Some(dir) = &log_dir {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create {}", dir.display()))?;
            }
            let report = evaluate(&episode, trials, seed, log_dir.as_ref())?;
            if json {
                out(&serde_json::to_string_pretty(&report)?)?;
            } else {
                out(&format!(
                    "{} with the {} policy ({}): {}/{} = {:.0} % (95 % CI {:.0}–{:.0} %)",
                    report.skill,
                    report.policy,
                    report.selection,
                    report.successes,
                    report.trials,
                    100.0 * report.success_rate,
                    100.0 * report.ci95[0],
                    100.0 * report.ci95[1]
                ))?;
                for (stage, n) in &report.failures_by_stage {
                    out(&format!("  failed at {stage}: {n}"))?;
                }
            }
            Ok(())
        }
        Command::Run {
            robot,
            task,
            calib,
            log,
            seed,
            bridge,
            allow_remote,
            token_env,
            affordance,
            grasps,
            goal,
            common,
        } => {
            let mut episode_log = match &log {
                Some(path) => EpisodeLog::create(path)?,
                None => EpisodeLog::disabled(),
            };
            let skill = skill_from_task(&task)?;
            let (report, robot_name) = match robot {
                RobotKind::Sim => {
                    let episode = SimEpisode {
                        arm: ArmModel::by_name_or_file(&common.arm)?,
                        image_size: image_size(&common.image_size)?,
                        selection: common.selection.mode(),
                        max_queries: common.max_queries,
                        steps_per_query: common.steps_per_query,
                        scripted_grasp: common.scripted_grasp,
                        ..SimEpisode::new(skill, policy_choice(&common)?)
                    };
                    if calib.is_some() || affordance.is_some() || grasps.is_some() || goal.is_some()
                    {
                        eprintln!(
                            "zm-robot: note: the simulator uses its own calibration, affordance heuristic and antipodal sampler; --calib/--affordance/--grasps/--goal are for the bridge"
                        );
                    }
                    let (report, _, used) = run_sim_episode(&episode, seed, &mut episode_log)?;
                    if used != seed {
                        eprintln!(
                            "zm-robot: seed {seed} could not place the robot; trial seed {used}"
                        );
                    }
                    (report, "sim")
                }
                RobotKind::Bridge => {
                    let report = run_bridge(
                        &task,
                        &common,
                        calib.as_ref(),
                        bridge,
                        allow_remote,
                        &token_env,
                        affordance.as_ref(),
                        grasps.as_ref(),
                        goal.as_ref(),
                        &mut episode_log,
                    )?;
                    (report, "bridge")
                }
            };
            let mut meta = BTreeMap::new();
            meta.insert("task".to_string(), task.clone());
            meta.insert(
                "checkpoint".to_string(),
                common
                    .checkpoint
                    .as_ref()
                    .map(|p| p.display().to_string())
                    .unwrap_or_else(|| "none".into()),
            );
            meta.insert("outcome".to_string(), report.outcome.label());
            meta.insert("robot".to_string(), robot_name.to_string());
            meta.insert("seed".to_string(), seed.to_string());
            meta.insert(
                "selection".to_string(),
                common.selection.mode().name().to_string(),
            );
            episode_log.finish(meta)?;
            out(&serde_json::to_string_pretty(&report)?)
        }
        Command::Inspect { file } => {
            let summary = read_back(&file)?;
            for (topic, count) in &summary.counts {
                let schema = summary.schemas.get(topic).map(String::as_str).unwrap_or("");
                out(&format!("{topic:24} {schema:28} {count}"))?;
            }
            for (key, value) in &summary.metadata {
                out(&format!("metadata {key} = {value}"))?;
            }
            Ok(())
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_bridge(
    task: &str,
    common: &Common,
    calib: Option<&PathBuf>,
    address: SocketAddr,
    allow_remote: bool,
    token_env: &str,
    affordance: Option<&PathBuf>,
    grasps: Option<&PathBuf>,
    goal: Option<&PathBuf>,
    log: &mut EpisodeLog,
) -> Result<zm_robot::executor::EpisodeReport> {
    let calib = calib.context("--robot bridge needs --calib FILE (T_bc and intrinsics)")?;
    let calibration = Calibration::from_file(calib)?;
    let affordance_file =
        affordance.context("--robot bridge needs --affordance FILE (VRB-style JSON)")?;
    let affordance: Box<dyn Affordance> = Box::new(VrbJsonAffordance::from_file(affordance_file)?);
    let arm = ArmModel::by_name_or_file(&common.arm)?;
    let gripper = GripperGeometry::with_max_width(arm.gripper_width[1]);
    let grasp_source: Box<dyn GraspSource> = match grasps {
        Some(path) => Box::new(GraspGroupSource::from_file(path)?),
        None => Box::new(AntipodalSampler::new(gripper, AntipodalParams::default())),
    };
    let policy: Box<dyn ChunkPolicy> = match policy_choice(common)? {
        PolicyChoice::Zero => Box::new(Decoded(ZeroMotionPolicy {
            repr: ActionRepr::default(),
            chunk: DEFAULT_CHUNK,
        })),
        PolicyChoice::Scripted => bail!("the scripted policy needs the simulator's ground truth"),
        PolicyChoice::Trained(p) => Box::new(p),
        PolicyChoice::VrbLike(p) => Box::new(VrbLikePolicy::new(p, calibration.intrinsics, 0)),
    };
    let goal_file =
        goal.context("--robot bridge needs --goal IMAGE (a photo of the achieved goal)")?;
    let goal = image::open(goal_file)
        .with_context(|| format!("cannot read the goal image {}", goal_file.display()))?
        .to_rgb8();
    let token = std::env::var(token_env)
        .with_context(|| format!("set the bridge token in ${token_env}"))?;
    let mut robot = BridgeRobot::connect(BridgeConfig {
        address,
        allow_remote,
        ..BridgeConfig::loopback(0, &token)
    })?;
    if robot.dof != arm.dof() {
        bail!(
            "the bridge serves a {}-joint arm ({}), --arm {} has {}",
            robot.dof,
            robot.arm,
            arm.name,
            arm.dof()
        );
    }
    let guard = SafetyGuard::new(arm.clone(), SafetyLimits::for_arm(&arm));
    let executor = Executor::new(
        &mut robot,
        guard,
        Retargeting::with_default_offset(calibration.t_bc),
        gripper,
        log,
        ExecutorConfig {
            selection: common.selection.mode(),
            max_queries: common.max_queries,
            steps_per_query: common.steps_per_query,
            ..ExecutorConfig::default()
        },
    );
    Ok(executor.run(
        task,
        affordance.as_ref(),
        grasp_source.as_ref(),
        policy.as_ref(),
        &goal,
    )?)
}
