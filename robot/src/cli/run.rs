//! `zm-robot run`: one episode, the grasp phase then the post-grasp policy loop, on the simulator
//! or on a real arm over the bridge, optionally logged to MCAP.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use zm_core::action::{ActionRepr, DEFAULT_CHUNK};
use zm_robot::bridge::{BridgeConfig, BridgeRobot};
use zm_robot::eval::{PolicyChoice, SimEpisode, run_sim_episode};
use zm_robot::executor::{Executor, ExecutorConfig};
use zm_robot::frames::{Calibration, Retargeting};
use zm_robot::grasp::{
    Affordance, AntipodalParams, AntipodalSampler, GraspGroupSource, GraspSource, VrbJsonAffordance,
};
use zm_robot::gripper::GripperGeometry;
use zm_robot::kinematics::ArmModel;
use zm_robot::log::EpisodeLog;
use zm_robot::policy::{ChunkPolicy, Decoded, ZeroMotionPolicy};
use zm_robot::safety::{SafetyGuard, SafetyLimits};
use zm_robot::sim::skill_from_task;
use zm_robot::vrb_like::VrbLikePolicy;

use super::common::{Common, image_size, policy_choice};
use super::out;

#[derive(Clone, Copy, ValueEnum)]
pub enum RobotKind {
    Sim,
    Bridge,
}

#[derive(clap::Args)]
pub struct RunArgs {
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
}

pub fn run(args: RunArgs) -> Result<()> {
    let RunArgs {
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
    } = args;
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
                tracking: common.tracking,
                scripted_grasp: common.scripted_grasp,
                ..SimEpisode::new(skill, policy_choice(&common)?)
            };
            if calib.is_some() || affordance.is_some() || grasps.is_some() || goal.is_some() {
                eprintln!(
                    "zm-robot: note: the simulator uses its own calibration, affordance heuristic and antipodal sampler; --calib/--affordance/--grasps/--goal are for the bridge"
                );
            }
            let (report, _, used) = run_sim_episode(&episode, seed, &mut episode_log)?;
            if used != seed {
                eprintln!("zm-robot: seed {seed} could not place the robot; trial seed {used}");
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
            tracking: common.tracking,
            release_at_end: skill_from_task(task).is_ok_and(|s| s.releases()),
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
