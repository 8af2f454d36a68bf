//! `zm-robot eval`: seeded simulated trials of one skill, with the success rate's 95 % interval
//! and the failures by stage.

use std::path::PathBuf;

use anyhow::{Context, Result};
use zm_robot::eval::{SimEpisode, evaluate};
use zm_robot::kinematics::ArmModel;
use zm_robot::sim::skill_from_task;

use super::common::{Common, image_size, policy_choice};
use super::out;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// One of the nine skills (slide_opening, slide_closing, hinge_opening, hinge_closing,
    /// pouring, picking, placing, cutting, stirring) or a task text ("open drawer", "pour water
    /// into the pot", ...).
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
}

pub fn run(args: EvalArgs) -> Result<()> {
    let EvalArgs {
        skill,
        trials,
        seed,
        json,
        log_dir,
        common,
    } = args;
    let policy = policy_choice(&common)?;
    let episode = SimEpisode {
        arm: ArmModel::by_name_or_file(&common.arm)?,
        image_size: image_size(&common.image_size)?,
        selection: common.selection.mode(),
        max_queries: common.max_queries,
        steps_per_query: common.steps_per_query,
        tracking: common.tracking,
        scripted_grasp: common.scripted_grasp,
        ..SimEpisode::new(skill_from_task(&skill)?, policy)
    };
    if let Some(dir) = &log_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let report = evaluate(&episode, trials, seed, log_dir.as_ref())?;
    if json {
        out(&serde_json::to_string_pretty(&report)?)?;
    } else {
        out(&format!(
            "{} with the {} policy ({}, {} tracking): {}/{} = {:.0} % (95 % CI {:.0}–{:.0} %)",
            report.skill,
            report.policy,
            report.selection,
            report.tracking,
            report.successes,
            report.trials,
            100.0 * report.success_rate,
            100.0 * report.ci95[0],
            100.0 * report.ci95[1]
        ))?;
        for (stage, n) in &report.failures_by_stage {
            out(&format!("  failed at {stage}: {n}"))?;
        }
        for u in &report.unstaged {
            out(&format!(
                "  trial {} (seed {}) not staged, replaced by the next seed: {}",
                u.trial, u.seed, u.reason
            ))?;
        }
    }
    Ok(())
}
