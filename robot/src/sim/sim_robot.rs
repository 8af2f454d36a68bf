//! [`SimRobot`]: an arm that reaches every configuration it is sent (ideal tracking), a parallel
//! gripper that takes hold of a handle or a free object between its fingers, and a camera
//! rendering the kitchen with the gripper in it.

use image::RgbImage;
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_world::render::camera_effects;
use zm_world::render::{self, Mesh};
use zm_world::scene::{ArticulatedPart, Kitchen, KitchenState, PartKind};
use zm_world::skill::SkillTarget;

pub use super::config::{SimConfig, SimError};
use super::hold::{Hold, Jaws, handle_between_fingers};
use super::object_scene::{Closing, ObjectScene};
use super::placement::Placement;
use super::subject::{Subject, object_trial, part_trial};
use super::task::SimTask;
use crate::frames::Calibration;
use crate::kinematics::{ArmModel, IkOptions};
use crate::path_policy::PathPolicy;
use crate::policy::{ChunkPolicy, Decoded, ScriptedPolicy};
use crate::robot::{
    CameraFrame, DepthImage, GripperCommand, GripperState, Robot, RobotError, RobotState,
    TaskProgress,
};

/// The longest motion the simulated controller accepts, seconds: a step of a policy takes a
/// fraction of a second, and a real controller refuses a trajectory of hours.
const MAX_MOTION_S: f64 = 60.0;

/// The simulated robot and its world.
#[derive(Debug, Clone)]
pub struct SimRobot {
    config: SimConfig,
    kitchen: Kitchen,
    state: KitchenState,
    subject: Subject,
    placement: Placement,
    intrinsics: Intrinsics,
    q: Vec<f64>,
    gripper_width: f64,
    gripper_closed: bool,
    time_ns: u64,
    stopped: Option<String>,
    resisted_steps: usize,
    slips: usize,
    goal_image: RgbImage,
}

impl SimRobot {
    /// A new trial: kitchen, the part or object and its task, placement, all drawn from
    /// `seed`.
    pub fn new(config: SimConfig, seed: u64) -> Result<SimRobot, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let kitchen = Kitchen::random(&mut rng, &config.kitchen);
        let (subject, placement, state, goal_scene) = match config.skill.target() {
            SkillTarget::Part(kind) => part_trial(&mut rng, &kitchen, kind, &config)?,
            SkillTarget::Object(skill) => object_trial(&mut rng, &kitchen, skill, &config)?,
        };
        let intrinsics = Intrinsics::pinhole(456, 256, 250.0, 249.3, 228.0, 128.0)
            .resized(config.image_size[0], config.image_size[1]);
        let mut goal_image = render::render(
            &[&goal_scene],
            &kitchen.lighting,
            &intrinsics,
            &placement.t_cw,
        )
        .rgb;
        camera_effects(&mut goal_image, 1.0, seed);
        Ok(SimRobot {
            q: placement.home_q.clone(),
            gripper_width: config.gripper.max_width,
            config,
            kitchen,
            state,
            subject,
            placement,
            intrinsics,
            gripper_closed: false,
            time_ns: 0,
            stopped: None,
            resisted_steps: 0,
            slips: 0,
            goal_image,
        })
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn arm(&self) -> &ArmModel {
        &self.config.arm
    }

    /// The part task, for an articulated skill.
    pub fn task(&self) -> Option<&SimTask> {
        match &self.subject {
            Subject::Part { task, .. } => Some(task),
            Subject::Object { .. } => None,
        }
    }

    /// The staged object skill, for an object skill.
    pub fn object_scene(&self) -> Option<&ObjectScene> {
        match &self.subject {
            Subject::Object { scene, .. } => Some(scene),
            Subject::Part { .. } => None,
        }
    }

    pub fn kitchen(&self) -> &Kitchen {
        &self.kitchen
    }

    /// The task's part, for an articulated skill.
    pub fn part(&self) -> Option<&ArticulatedPart> {
        self.task().map(|t| &self.kitchen.parts[t.part])
    }

    pub fn placement(&self) -> &Placement {
        &self.placement
    }

    /// The true calibration (camera → base and intrinsics).
    pub fn calibration(&self) -> Calibration {
        Calibration {
            t_bc: self.placement.t_wb.inverse() * self.placement.t_cw.inverse(),
            intrinsics: self.intrinsics,
        }
    }

    /// The goal image: the part at its goal position, no gripper in view.
    pub fn goal_image(&self) -> &RgbImage {
        &self.goal_image
    }

    /// Where the task's handle, or the held object's graspable part, is in the camera frame:
    /// now, or at the trial's start (ground truth, for evaluation).
    pub fn target_in_camera(&self, at_start: bool) -> Point3<f64> {
        let world = match &self.subject {
            Subject::Part { task, .. } => {
                let q = if at_start {
                    task.q_start
                } else {
                    self.state.position(task.part)
                };
                Point3::from(
                    self.kitchen.parts[task.part]
                        .handle_pose(q)
                        .translation
                        .vector,
                )
            }
            Subject::Object { scene, .. } => {
                let pose = if at_start {
                    scene.stage.held.pose
                } else {
                    scene.pose
                };
                pose * scene.grasp_point()
            }
        };
        self.placement.t_cw * world
    }

    /// A scripted successful grasp: the arm jumps to the placement's nominal grasp of the
    /// task's handle or object and closes the gripper on it (for post-grasp-only evaluation).
    pub fn scripted_grasp(&mut self) -> Result<(), SimError> {
        self.q = self.placement.grasp_q.clone();
        self.gripper_width = self.config.gripper.max_width;
        self.gripper_closed = false;
        if let Subject::Part { hold, .. } = &mut self.subject {
            *hold = None;
        }
        self.gripper(GripperCommand::Close)
            .map_err(|e| SimError::ScriptedGrasp(e.to_string()))?;
        if self.holding_target() {
            Ok(())
        } else {
            Err(SimError::ScriptedGrasp(
                "the nominal grasp does not close on the task's handle or object".into(),
            ))
        }
    }

    /// Whether the gripper holds the task's handle or object.
    pub fn holding_target(&self) -> bool {
        match &self.subject {
            Subject::Part { task, hold } => hold.is_some_and(|h| h.part == task.part),
            Subject::Object { scene, .. } => scene.hold().is_some(),
        }
    }

    /// Which part the gripper holds, if any.
    pub fn held_part(&self) -> Option<usize> {
        match &self.subject {
            Subject::Part { hold, .. } => hold.map(|h| h.part),
            Subject::Object { .. } => None,
        }
    }

    /// The oracle policy for this trial: the part's true joint, or the object's staged path.
    pub fn oracle(&self, chunk: usize, repr: ActionRepr) -> Box<dyn ChunkPolicy + Send + Sync> {
        match &self.subject {
            Subject::Part { task, .. } => {
                let part = &self.kitchen.parts[task.part];
                Box::new(Decoded(ScriptedPolicy {
                    joint: part.joint,
                    t_cw: self.placement.t_cw,
                    direction: task.direction(),
                    step: scripted_step(part.kind),
                    chunk,
                    repr,
                }))
            }
            Subject::Object { scene, .. } => {
                let stage = scene.stage.clone();
                Box::new(Decoded(PathPolicy::new(
                    move |s| stage.held_pose_at(s),
                    self.placement.t_cw,
                    chunk,
                    repr,
                )))
            }
        }
    }

    pub fn slips(&self) -> usize {
        self.slips
    }

    fn t_world_tcp(&self) -> Pose {
        self.placement.t_wb * self.config.arm.tcp_pose(&self.q)
    }

    fn gripper_state(&self) -> GripperState {
        GripperState {
            width: self.gripper_width,
            closed: self.gripper_closed,
        }
    }

    fn robot_state(&self) -> RobotState {
        RobotState {
            q: self.q.clone(),
            t_b_tcp: self.config.arm.tcp_pose(&self.q),
            gripper: self.gripper_state(),
            time_ns: self.time_ns,
        }
    }

    fn ensure_running(&self) -> Result<(), RobotError> {
        match &self.stopped {
            Some(reason) => Err(RobotError::Stopped(reason.clone())),
            None => Ok(()),
        }
    }

    fn advance_clock(&mut self, duration_s: f64) {
        self.time_ns = self
            .time_ns
            .saturating_add((duration_s.max(0.0) * 1e9) as u64);
    }

    /// Applies a reached configuration to what the gripper holds.
    fn move_held(&mut self, q_commanded: Vec<f64>) {
        match &self.subject {
            Subject::Part {
                hold: Some(hold), ..
            } => {
                let hold = *hold;
                self.drag_held_part(hold, q_commanded);
            }
            Subject::Part { hold: None, .. } => self.q = q_commanded,
            Subject::Object { .. } => self.carry_held_object(q_commanded),
        }
    }

    /// The held object moves rigidly with the gripper, unless that would push it into the
    /// counter: then the motion is resisted and not carried out.
    fn carry_held_object(&mut self, q_commanded: Vec<f64>) {
        let commanded = self.placement.t_wb * self.config.arm.tcp_pose(&q_commanded);
        let Subject::Object {
            scene,
            judge,
            progress,
        } = &mut self.subject
        else {
            return;
        };
        if scene.hold().is_none() {
            self.q = q_commanded;
            return;
        }
        match scene.carried_to(&commanded) {
            Some(pose) => {
                scene.move_to(pose);
                self.q = q_commanded;
            }
            None => self.resisted_steps += 1,
        }
        *progress = judge.observe(scene);
    }

    fn set_part_hold(&mut self, new: Option<Hold>) {
        if let Subject::Part { hold, .. } = &mut self.subject {
            *hold = new;
        }
    }

    /// Applies a reached configuration to the held part: the part follows, the arm ends where
    /// the handle holds it.
    fn drag_held_part(&mut self, hold: Hold, q_commanded: Vec<f64>) {
        let commanded = self.placement.t_wb * self.config.arm.tcp_pose(&q_commanded);
        let part = &self.kitchen.parts[hold.part];
        let follow = hold.follow(part, self.state.position(hold.part), &commanded);
        if follow.resisted_translation > self.config.slip_distance {
            // Pulled too hard against the joint: the fingers slide off the handle.
            self.set_part_hold(None);
            self.slips += 1;
            self.gripper_width = self.config.arm.gripper_width[0];
            self.q = q_commanded;
            return;
        }
        self.state.set(hold.part, follow.q);
        let resisted = follow.resisted_translation > self.config.resist_tolerance
            || follow.resisted_rotation > 10.0 * self.config.resist_tolerance;
        if !resisted {
            self.q = q_commanded;
            return;
        }
        self.resisted_steps += 1;
        let constrained = self.placement.t_wb.inverse() * follow.t_world_tcp;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        match self
            .config
            .arm
            .inverse(&constrained, &q_commanded, &IkOptions::tracking(), &mut rng)
        {
            Ok(solution) => self.q = solution.q,
            Err(_) => {
                self.set_part_hold(None);
                self.slips += 1;
                self.q = q_commanded;
            }
        }
    }

    /// Closes on the handle between the fingers, if any; the opening the jaws stop at.
    fn close_on_handle(&mut self) -> f64 {
        let jaws = Jaws {
            gripper: &self.config.gripper,
            t_world_tcp: self.t_world_tcp(),
            width: self.gripper_width,
            min_width: self.config.arm.gripper_width[0],
        };
        match handle_between_fingers(&self.kitchen, &self.state, &jaws) {
            Some((part, thickness)) => {
                let handle = self.kitchen.parts[part].handle_pose(self.state.position(part));
                let t_world_tcp = self.t_world_tcp();
                self.set_part_hold(Some(Hold {
                    part,
                    t_handle_tcp: handle.inverse() * t_world_tcp,
                }));
                thickness
            }
            None => self.config.arm.gripper_width[0],
        }
    }

    /// Closes on the free object; the opening the jaws stop at. Taken off its graspable part,
    /// the object slips out: the jaws stop on it but hold nothing.
    fn close_on_object(&mut self) -> f64 {
        let t_world_tcp = self.t_world_tcp();
        let (gripper, width, min) = (
            self.config.gripper,
            self.gripper_width,
            self.config.arm.gripper_width[0],
        );
        let Subject::Object { scene, .. } = &mut self.subject else {
            return min;
        };
        match scene.closing(&gripper, &t_world_tcp, width) {
            Closing::Held { width: across } if across >= min && across <= width => {
                scene.take(&t_world_tcp);
                across
            }
            Closing::OffGraspable { width: across } if across >= min && across <= width => {
                self.slips += 1;
                across
            }
            _ => min,
        }
    }

    fn scene_meshes(&self, with_gripper: bool) -> (Mesh, Mesh) {
        let mut parts = Mesh::new();
        for (i, part) in self.kitchen.parts.iter().enumerate() {
            parts.append(&part.mesh_at(self.state.position(i)));
        }
        if let Subject::Object { scene, .. } = &self.subject {
            parts.append(&scene.mesh());
        }
        let gripper = if with_gripper {
            self.config
                .gripper
                .mesh(&self.t_world_tcp(), self.gripper_width)
        } else {
            Mesh::new()
        };
        (parts, gripper)
    }
}

impl Robot for SimRobot {
    fn name(&self) -> &str {
        "sim"
    }

    fn state(&mut self) -> Result<RobotState, RobotError> {
        Ok(self.robot_state())
    }

    fn move_joints(&mut self, q: &[f64], duration_s: f64) -> Result<RobotState, RobotError> {
        self.ensure_running()?;
        let arm = &self.config.arm;
        if q.len() != arm.dof() || !q.iter().all(|v| v.is_finite()) {
            return Err(RobotError::Refused(format!(
                "joint command must be {} finite values",
                arm.dof()
            )));
        }
        if !arm.within_limits(q) {
            return Err(RobotError::Refused(
                "joint command outside the joint limits".into(),
            ));
        }
        // A motion takes a finite, non-negative time, as a real controller requires; a huge
        // one would also overflow the clock.
        if !(duration_s.is_finite() && (0.0..=MAX_MOTION_S).contains(&duration_s)) {
            return Err(RobotError::Refused(format!(
                "motion duration {duration_s} s outside [0, {MAX_MOTION_S}] s"
            )));
        }
        self.move_held(q.to_vec());
        self.advance_clock(duration_s);
        Ok(self.robot_state())
    }

    fn move_tcp(&mut self, t_b_tcp: &Pose, duration_s: f64) -> Result<RobotState, RobotError> {
        self.ensure_running()?;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let solution = self
            .config
            .arm
            .inverse(t_b_tcp, &self.q, &IkOptions::tracking(), &mut rng)
            .map_err(|e| RobotError::Refused(e.to_string()))?;
        self.move_joints(&solution.q, duration_s)
    }

    fn gripper(&mut self, command: GripperCommand) -> Result<GripperState, RobotError> {
        self.ensure_running()?;
        match command {
            GripperCommand::Open => {
                self.gripper_closed = false;
                self.gripper_width = self.config.gripper.max_width;
                match &mut self.subject {
                    Subject::Part { hold, .. } => *hold = None,
                    Subject::Object {
                        scene,
                        judge,
                        progress,
                    } => {
                        scene.let_go();
                        *progress = judge.observe(scene);
                    }
                }
            }
            GripperCommand::Close => {
                self.gripper_closed = true;
                self.gripper_width = match &self.subject {
                    Subject::Part { .. } => self.close_on_handle(),
                    Subject::Object { .. } => self.close_on_object(),
                };
            }
        }
        self.advance_clock(0.5);
        Ok(self.gripper_state())
    }

    fn capture(&mut self) -> Result<CameraFrame, RobotError> {
        let (parts, gripper) = self.scene_meshes(true);
        let frame = render::render(
            &[&self.kitchen.static_mesh, &parts, &gripper],
            &self.kitchen.lighting,
            &self.intrinsics,
            &self.placement.t_cw,
        );
        // The synthetic training videos went through the same sensor model.
        let mut rgb = frame.rgb;
        camera_effects(&mut rgb, 1.0, self.time_ns);
        Ok(CameraFrame {
            depth: DepthImage::from_depth_map(&frame.depth),
            rgb,
            intrinsics: frame.camera,
            labels: Some(frame.labels),
            time_ns: self.time_ns,
        })
    }

    /// Latches until the robot is rebuilt. A stop while stopped keeps the first reason: that is
    /// what stopped the arm, and every later refusal names it.
    fn stop(&mut self, reason: &str) -> Result<(), RobotError> {
        self.stopped.get_or_insert_with(|| reason.to_string());
        Ok(())
    }

    fn task_progress(&mut self) -> Option<TaskProgress> {
        let (measure, fraction, success) = match &self.subject {
            Subject::Part { task, .. } => {
                let q = self.state.position(task.part);
                (q, task.fraction(q), task.succeeded(q))
            }
            Subject::Object { progress, .. } => {
                (progress.measure, progress.fraction, progress.success)
            }
        };
        Some(TaskProgress {
            measure,
            fraction,
            success,
            holding_target: self.holding_target(),
            resisted_steps: self.resisted_steps,
        })
    }
}

/// A joint step per chunk step that the scripted policy can follow within the default safety
/// limits: 1.5 cm for drawers, 0.04 rad for doors.
pub fn scripted_step(kind: PartKind) -> f64 {
    match kind {
        PartKind::Drawer => 0.015,
        PartKind::Door => 0.04,
    }
}

#[cfg(test)]
mod tests;
