//! The executor: the grasp phase (affordance → grasp → straight, collision-checked approach →
//! close) and the post-grasp loop (observe → policy → decode → retarget → safety → execute all
//! steps → query again), logging everything.
//!
//! Failures are attributed to the paper's stages: a refusal during the approach is an approach
//! failure, a refusal after the grasp a safety stop; either way the robot is stopped and the
//! reason logged.

use std::fmt;

use image::RgbImage;
use nalgebra::Point3;
use serde::Serialize;
use zm_core::pose::Pose;

use crate::frames::Retargeting;
use crate::grasp::affordance::lift_pixel;
use crate::grasp::{
    Affordance, GraspCandidate, GraspSource, SceneCloud, SceneCollider, SelectionMode,
    closest_equivalent, select_grasp,
};
use crate::gripper::GripperGeometry;
use crate::log::EpisodeLog;
use crate::log::foxglove::Level;
use crate::policy::ChunkPolicy;
use crate::robot::{CameraFrame, GripperCommand, Robot, RobotError, RobotState};
use crate::safety::{Refusal, SafetyGuard};
pub use crate::tracking::Tracking;
use crate::tracking::compliant_step;

/// The stages a trial can fail in (the paper's breakdown).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Affordance,
    Grasp,
    Approach,
    PostGrasp,
    Safety,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Affordance,
        Stage::Grasp,
        Stage::Approach,
        Stage::PostGrasp,
        Stage::Safety,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            Stage::Affordance => "affordance",
            Stage::Grasp => "grasp",
            Stage::Approach => "approach",
            Stage::PostGrasp => "post_grasp",
            Stage::Safety => "safety",
        }
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Outcome {
    /// The simulator says the goal was reached.
    Success,
    /// Every query ran without a refusal; the robot cannot tell whether the goal was reached.
    Completed,
    Failure {
        stage: Stage,
        reason: String,
    },
}

impl Outcome {
    pub fn label(&self) -> String {
        match self {
            Outcome::Success => "success".into(),
            Outcome::Completed => "completed".into(),
            Outcome::Failure { stage, .. } => format!("failure:{stage}"),
        }
    }
}

/// What happened in one episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeReport {
    pub outcome: Outcome,
    pub queries: usize,
    pub steps: usize,
    pub refusals: Vec<Refusal>,
    /// The lifted affordance point, camera frame.
    #[serde(skip)]
    pub contact: Option<Point3<f64>>,
    #[serde(skip)]
    pub grasp: Option<GraspCandidate>,
    pub candidates: usize,
    /// The task's progress at the end (sim only).
    pub progress: Option<f64>,
}

impl EpisodeReport {
    /// A report of nothing done yet, ending in `outcome`.
    pub fn empty(outcome: Outcome) -> Self {
        Self {
            outcome,
            queries: 0,
            steps: 0,
            refusals: Vec::new(),
            contact: None,
            grasp: None,
            candidates: 0,
            progress: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExecutorConfig {
    pub selection: SelectionMode,
    /// Distance of the pre-grasp behind the grasp along the approach, metres.
    pub pre_grasp_standoff: f64,
    /// Pixel stride of the grasp cloud and the collision mesh.
    pub cloud_stride: u32,
    /// The grasp cloud keeps points this close to the contact point (paper and point-only modes).
    pub crop_radius: f64,
    pub max_queries: usize,
    /// Steps executed per chunk; `None` executes the whole chunk, as the paper does.
    pub steps_per_query: Option<usize>,
    /// A predicted waypoint may take up to this many control steps within the per-step
    /// limits (the robot moves slower than the human did); one farther away is refused.
    pub max_substeps: usize,
    /// Step length of the approach moves, metres (radians: 2.5× this).
    pub approach_step: f64,
    /// End by opening the gripper (placing): ZeroMimic learns no release, so the executor lets
    /// go once the policy predicts no more motion (a chunk within [`STILL_TRANSLATION`] and
    /// [`STILL_ROTATION`] of the current pose), or after the last query.
    pub release_at_end: bool,
    /// How the chunk's waypoints are followed when the held part holds the arm back.
    pub tracking: Tracking,
}

/// A chunk that stays this close to the current pose (m, rad) says the motion is over.
pub const STILL_TRANSLATION: f64 = 0.005;
pub const STILL_ROTATION: f64 = 0.05;

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            selection: SelectionMode::paper(),
            pre_grasp_standoff: 0.10,
            cloud_stride: 1,
            crop_radius: 0.2,
            max_queries: 12,
            steps_per_query: None,
            max_substeps: 3,
            approach_step: 0.01,
            release_at_end: false,
            tracking: Tracking::Compliant,
        }
    }
}

/// One episode's failure on the way (internal).
struct Stop {
    stage: Stage,
    reason: String,
}

/// An error that ends a run outright (the robot itself failed), as opposed to a trial failure.
#[derive(Debug, thiserror::Error)]
pub enum ExecError {
    #[error(transparent)]
    Robot(#[from] RobotError),
}

pub struct Executor<'a> {
    pub robot: &'a mut dyn Robot,
    pub guard: SafetyGuard,
    pub retarget: Retargeting,
    pub gripper: GripperGeometry,
    pub log: &'a mut EpisodeLog,
    pub config: ExecutorConfig,
    report: EpisodeReport,
}

impl<'a> Executor<'a> {
    pub fn new(
        robot: &'a mut dyn Robot,
        guard: SafetyGuard,
        retarget: Retargeting,
        gripper: GripperGeometry,
        log: &'a mut EpisodeLog,
        config: ExecutorConfig,
    ) -> Self {
        Self {
            robot,
            guard,
            retarget,
            gripper,
            log,
            config,
            report: EpisodeReport::empty(Outcome::Completed),
        }
    }

    /// Runs the whole episode: grasp phase, then the post-grasp loop.
    pub fn run(
        mut self,
        task: &str,
        affordance: &dyn Affordance,
        grasps: &dyn GraspSource,
        policy: &dyn ChunkPolicy,
        goal: &RgbImage,
    ) -> Result<EpisodeReport, ExecError> {
        let result = match self.grasp_phase(task, affordance, grasps)? {
            Err(stop) => Err(stop),
            Ok(()) => self.post_grasp(policy, goal)?,
        };
        Ok(self.finish(result))
    }

    /// Runs only the post-grasp loop (the gripper already holds the object).
    pub fn run_post_grasp(
        mut self,
        policy: &dyn ChunkPolicy,
        goal: &RgbImage,
    ) -> Result<EpisodeReport, ExecError> {
        let result = self.post_grasp(policy, goal)?;
        Ok(self.finish(result))
    }

    fn finish(mut self, result: Result<Outcome, Stop>) -> EpisodeReport {
        self.report.outcome = match result {
            Ok(outcome) => outcome,
            Err(stop) => Outcome::Failure {
                stage: stop.stage,
                reason: stop.reason,
            },
        };
        self.report.progress = self.robot.task_progress().map(|p| p.fraction);
        self.report
    }

    fn observe(&mut self) -> Result<(RobotState, CameraFrame), ExecError> {
        let state = self.robot.state()?;
        let frame = self.robot.capture()?;
        self.log
            .transforms(state.time_ns, &self.retarget.t_bc, &state.t_b_tcp);
        self.log.camera(&frame);
        Ok((state, frame))
    }

    /// Stops the robot for `refusal`, logging it.
    fn refuse(&mut self, stage: Stage, refusal: Refusal, time_ns: u64) -> Result<Stop, ExecError> {
        let reason = format!("{stage}: {refusal}");
        self.log.event(time_ns, Level::Error, &reason);
        self.robot.stop(&reason)?;
        self.report.refusals.push(refusal);
        Ok(Stop { stage, reason })
    }

    /// Checks and executes one TCP target (base frame).
    fn step_to(
        &mut self,
        target: &Pose,
        stage: Stage,
    ) -> Result<Result<RobotState, Stop>, ExecError> {
        let state = self.robot.state()?;
        match self.guard.plan_step(&state.q, target) {
            Ok(command) => {
                let reached = self.robot.move_joints(&command.q, command.duration_s)?;
                self.log.executed(reached.time_ns, &reached.t_b_tcp);
                self.report.steps += 1;
                Ok(Ok(reached))
            }
            Err(refusal) => Ok(Err(self.refuse(stage, refusal, state.time_ns)?)),
        }
    }

    /// Reaches one policy waypoint, retimed into at most `max_substeps` guarded steps. Each
    /// step is planned from where the robot really is: a held part resists motion against its
    /// joint, and the rest of a resisted waypoint is given up, not forced.
    fn waypoint_to(&mut self, target: &Pose) -> Result<Result<(), Stop>, ExecError> {
        for _ in 0..self.config.max_substeps.max(1) {
            let state = self.robot.state()?;
            let steps =
                match self
                    .guard
                    .retime_waypoint(&state.t_b_tcp, target, self.config.max_substeps)
                {
                    Ok(steps) => steps,
                    Err(refusal) => {
                        return Ok(Err(self.refuse(Stage::Safety, refusal, state.time_ns)?));
                    }
                };
            let last = steps.len() == 1;
            if let Err(stop) = self.step_to(&steps[0], Stage::Safety)? {
                return Ok(Err(stop));
            }
            if last {
                break;
            }
        }
        Ok(Ok(()))
    }

    /// The waypoint to send for `planned` under compliant tracking (see [`Tracking`]),
    /// logging a give-way.
    fn compliant_target(
        &mut self,
        planned: &Pose,
        (previous_planned, previous_sent): (Pose, Pose),
    ) -> Result<Pose, ExecError> {
        let state = self.robot.state()?;
        let next = compliant_step(planned, &previous_planned, &previous_sent, &state.t_b_tcp);
        if let Some((miss, turn)) = next.held_back {
            self.log.event(
                state.time_ns,
                Level::Info,
                &format!(
                    "compliant: held back {:.1} mm, {:.3} rad from the waypoint; the chunk goes on from here",
                    1e3 * miss,
                    turn
                ),
            );
        }
        Ok(next.target)
    }

    /// Moves in a straight line in steps the guard accepts.
    fn straight_to(&mut self, target: &Pose, stage: Stage) -> Result<Result<(), Stop>, ExecError> {
        let state = self.robot.state()?;
        let (dt, dr) = (self.config.approach_step, 2.5 * self.config.approach_step);
        for waypoint in self.guard.interpolate_with(&state.t_b_tcp, target, dt, dr) {
            if let Err(stop) = self.step_to(&waypoint, stage)? {
                return Ok(Err(stop));
            }
        }
        Ok(Ok(()))
    }

    fn grasp_phase(
        &mut self,
        task: &str,
        affordance: &dyn Affordance,
        grasps: &dyn GraspSource,
    ) -> Result<Result<(), Stop>, ExecError> {
        let (state, frame) = self.observe()?;
        let t = state.time_ns;
        let stop = |stage, reason: String| Ok(Err(Stop { stage, reason }));
        let contact = match affordance
            .contact_pixel(&frame, task)
            .and_then(|px| lift_pixel(&frame, &px, 2))
        {
            Ok(p) => p,
            Err(e) => return stop(Stage::Affordance, e.to_string()),
        };
        self.report.contact = Some(contact);
        self.log.contact(t, &contact);
        let t_c_tcp = self.retarget.t_bc.inverse() * state.t_b_tcp;
        // The gripper sees itself: drop what lies within its bounding sphere.
        let body = t_c_tcp * Point3::new(0.0, 0.0, -0.06);
        let own = move |p: &Point3<f64>| (p - body).norm() < 0.1;
        let mode = self.config.selection;
        // The grasp cloud: around the contact point, or the whole view without affordance.
        let cloud = match mode {
            SelectionMode::AffordancePointOnly => None,
            SelectionMode::ScoreOnly => Some((
                SceneCloud::from_frame(&frame, self.config.cloud_stride + 1, None, &own),
                None,
            )),
            SelectionMode::AffordanceAndGrasp { .. } => {
                let crop = Some((contact, self.config.crop_radius));
                Some((
                    SceneCloud::from_frame(&frame, self.config.cloud_stride, crop, &own),
                    Some(contact),
                ))
            }
        };
        // The surface the object rests on: grasps may touch it, the approach may not pass it.
        let support = cloud.as_ref().and_then(|(c, _)| c.support());
        let candidates = match &cloud {
            None => Vec::new(),
            Some((cloud, focus)) => match grasps.propose(cloud, focus.as_ref()) {
                Ok(c) => c,
                Err(e) => return stop(Stage::Grasp, e.to_string()),
            },
        };
        self.report.candidates = candidates.len();
        let selected = select_grasp(
            mode,
            &candidates,
            Some(&contact),
            &t_c_tcp.rotation,
            self.gripper.max_width,
        );
        self.log
            .grasps(t, &candidates, selected.as_ref(), &self.gripper);
        let Some(grasp) = selected.map(|g| closest_equivalent(&g, &t_c_tcp.rotation)) else {
            return stop(
                Stage::Grasp,
                format!(
                    "no grasp selected ({} candidates, mode {})",
                    candidates.len(),
                    mode.name()
                ),
            );
        };
        self.report.grasp = Some(grasp);
        let collider = match SceneCollider::from_frame(&frame, 2, &own, support) {
            Ok(c) => c,
            Err(e) => return stop(Stage::Approach, e.to_string()),
        };
        let plan = match collider.plan(
            &self.gripper,
            &t_c_tcp,
            &grasp,
            self.config.pre_grasp_standoff,
        ) {
            Ok(plan) => plan,
            Err(e) => {
                self.log.event(t, Level::Warning, &format!("approach: {e}"));
                return stop(Stage::Approach, e.to_string());
            }
        };
        self.robot.gripper(GripperCommand::Open)?;
        let t_bc = self.retarget.t_bc;
        for waypoint in [t_bc * plan.pre_grasp, t_bc * plan.grasp] {
            if let Err(stop) = self.straight_to(&waypoint, Stage::Approach)? {
                return Ok(Err(stop));
            }
        }
        let closed = self.robot.gripper(GripperCommand::Close)?;
        let t = self.robot.state()?.time_ns;
        if closed.width <= self.guard.arm.gripper_width[0] + 1e-3 {
            self.log
                .event(t, Level::Warning, "grasp: the gripper closed on nothing");
            return stop(Stage::Grasp, "the gripper closed on nothing".into());
        }
        if let Some(progress) = self.robot.task_progress()
            && !progress.holding_target
        {
            self.log.event(
                t,
                Level::Warning,
                "grasp: not holding the task's handle or object by its graspable part",
            );
            return stop(
                Stage::Grasp,
                "not holding the task's handle or object by its graspable part".into(),
            );
        }
        self.log.event(t, Level::Info, "grasp: holding");
        Ok(Ok(()))
    }

    /// Lets go and judges the result.
    fn release(&mut self) -> Result<Result<Outcome, Stop>, ExecError> {
        self.robot.gripper(GripperCommand::Open)?;
        let t = self.robot.state()?.time_ns;
        self.log.event(t, Level::Info, "released");
        Ok(match self.robot.task_progress() {
            Some(p) if p.success => Ok(Outcome::Success),
            Some(p) => Err(Stop {
                stage: Stage::PostGrasp,
                reason: format!(
                    "let go short of the goal ({:.0} % of the way)",
                    100.0 * p.fraction
                ),
            }),
            None => Ok(Outcome::Completed),
        })
    }

    fn post_grasp(
        &mut self,
        policy: &dyn ChunkPolicy,
        goal: &RgbImage,
    ) -> Result<Result<Outcome, Stop>, ExecError> {
        let stop = |stage, reason: String| Ok(Err(Stop { stage, reason }));
        policy.reset();
        for _ in 0..self.config.max_queries {
            let (state, frame) = self.observe()?;
            let pose_in_camera = self.retarget.wrist_in_camera(&state.t_b_tcp);
            let chunk = match policy.predict(&frame.rgb, goal, &pose_in_camera) {
                Ok(c) => c,
                Err(e) => return stop(Stage::PostGrasp, e.to_string()),
            };
            self.report.queries += 1;
            self.log.predicted(state.time_ns, &chunk);
            let still = |p: &zm_core::pose::Pose| {
                (p.translation.vector - pose_in_camera.translation.vector).norm()
                    <= STILL_TRANSLATION
                    && p.rotation.angle_to(&pose_in_camera.rotation) <= STILL_ROTATION
            };
            if self.config.release_at_end && chunk.iter().all(still) {
                return self.release();
            }
            let n = self.config.steps_per_query.unwrap_or(chunk.len());
            // The last predicted waypoint and where it was sent (base frame).
            let mut previous = (state.t_b_tcp, state.t_b_tcp);
            for predicted in chunk.iter().take(n) {
                let planned = self.retarget.tcp_target(predicted);
                let target = match self.config.tracking {
                    Tracking::Absolute => planned,
                    Tracking::Compliant => self.compliant_target(&planned, previous)?,
                };
                previous = (planned, target);
                if let Err(stop) = self.waypoint_to(&target)? {
                    return Ok(Err(stop));
                }
                if let Some(progress) = self.robot.task_progress() {
                    if progress.success {
                        let t = self.robot.state()?.time_ns;
                        self.log.event(t, Level::Info, "goal reached");
                        return Ok(Ok(Outcome::Success));
                    }
                    if !progress.holding_target {
                        return stop(
                            Stage::PostGrasp,
                            "the handle or object slipped out of the gripper".into(),
                        );
                    }
                }
            }
        }
        if self.config.release_at_end {
            return self.release();
        }
        match self.robot.task_progress() {
            Some(p) => stop(
                Stage::PostGrasp,
                format!(
                    "goal not reached after {} queries ({:.0} % of the way)",
                    self.config.max_queries,
                    100.0 * p.fraction
                ),
            ),
            None => Ok(Ok(Outcome::Completed)),
        }
    }
}
