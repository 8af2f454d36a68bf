//! [`SimRobot`]: an arm that reaches every configuration it is sent (ideal tracking), a parallel
//! gripper that takes hold of a handle between its fingers, and a camera rendering the kitchen
//! with the gripper in it.

use image::RgbImage;
use nalgebra::Point3;
use rand::SeedableRng;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;
use zm_core::action::ActionRepr;
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_world::render::camera_effects;
use zm_world::render::{self, Mesh};
use zm_world::scene::{ArticulatedPart, Kitchen, KitchenConfig, KitchenState, PartKind};
use zm_world::skill::SynthSkill;

use super::hold::Hold;
use super::placement::{Placement, random_placement};
use super::task::SimTask;
use crate::frames::Calibration;
use crate::gripper::GripperGeometry;
use crate::kinematics::{ArmModel, IkOptions};
use crate::policy::ScriptedPolicy;
use crate::robot::{
    CameraFrame, DepthImage, GripperCommand, GripperState, Robot, RobotError, RobotState,
    TaskProgress,
};
use crate::safety::SafetyLimits;

/// Knobs of a simulated trial.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub skill: SynthSkill,
    pub arm: ArmModel,
    /// Camera image size (EPIC's 456×256 by default).
    pub image_size: [u32; 2],
    /// Fraction of the start→goal travel that counts as success.
    pub success_fraction: f64,
    pub kitchen: KitchenConfig,
    pub gripper: GripperGeometry,
    pub placement_tries: usize,
    /// A held handle is lost when the commanded TCP strays this far from it (m).
    pub slip_distance: f64,
    /// Commanded motion this far off the joint's feasible motion counts as resisted (m).
    pub resist_tolerance: f64,
}

impl SimConfig {
    pub fn new(skill: SynthSkill, arm: ArmModel) -> Self {
        let gripper = GripperGeometry::with_max_width(arm.gripper_width[1]);
        Self {
            skill,
            arm,
            image_size: [456, 256],
            success_fraction: 0.5,
            kitchen: KitchenConfig {
                sections: [2, 3],
                drawers_per_stack: [1, 3],
                objects: [2, 5],
                wall_cabinets: true,
            },
            gripper,
            placement_tries: 40,
            slip_distance: 0.03,
            resist_tolerance: 0.005,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("the kitchen has no {0:?} for skill {1}")]
    NoPart(PartKind, SynthSkill),
    #[error(
        "the sim does not stage the object skill {0} yet: it stages slide_opening, slide_closing, hinge_opening and hinge_closing (the generator films all nine)"
    )]
    NotStaged(SynthSkill),
    #[error("no reachable robot placement found in {0} tries")]
    NoPlacement(usize),
    #[error("scripted grasp failed: {0}")]
    ScriptedGrasp(String),
}

/// The simulated robot and its world.
#[derive(Debug, Clone)]
pub struct SimRobot {
    config: SimConfig,
    kitchen: Kitchen,
    state: KitchenState,
    task: SimTask,
    placement: Placement,
    intrinsics: Intrinsics,
    q: Vec<f64>,
    gripper_width: f64,
    gripper_closed: bool,
    hold: Option<Hold>,
    time_ns: u64,
    stopped: Option<String>,
    resisted_steps: usize,
    slips: usize,
    goal_image: RgbImage,
}

impl SimRobot {
    /// A new trial: kitchen, part, task, placement, all drawn from `seed`.
    pub fn new(config: SimConfig, seed: u64) -> Result<SimRobot, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let kitchen = Kitchen::random(&mut rng, &config.kitchen);
        let kind = config
            .skill
            .part_kind()
            .ok_or(SimError::NotStaged(config.skill))?;
        let part = *kitchen
            .parts_of_kind(kind)
            .choose(&mut rng)
            .ok_or(SimError::NoPart(kind, config.skill))?;
        let the_part = &kitchen.parts[part];
        let task = SimTask::random(
            &mut rng,
            config.skill,
            part,
            kind,
            &the_part.joint,
            config.success_fraction,
        );
        let limits = SafetyLimits::for_arm(&config.arm);
        let placement = random_placement(
            &mut rng,
            the_part,
            &task,
            &config.arm,
            &limits,
            config.placement_tries,
        )
        .ok_or(SimError::NoPlacement(config.placement_tries))?;
        let intrinsics = Intrinsics::pinhole(456, 256, 250.0, 249.3, 228.0, 128.0)
            .resized(config.image_size[0], config.image_size[1]);
        let mut state = kitchen.rest_state();
        state.set(part, task.q_start);
        let mut goal_state = state.clone();
        goal_state.set(part, task.q_goal);
        let mut goal_image = render::render(
            &[&kitchen.mesh(&goal_state)],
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
            task,
            placement,
            intrinsics,
            gripper_closed: false,
            hold: None,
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

    pub fn task(&self) -> &SimTask {
        &self.task
    }

    pub fn kitchen(&self) -> &Kitchen {
        &self.kitchen
    }

    pub fn part(&self) -> &ArticulatedPart {
        &self.kitchen.parts[self.task.part]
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

    /// The target handle's centre in the camera frame now (ground truth, for evaluation).
    pub fn target_handle_in_camera(&self) -> Point3<f64> {
        let q = self.state.position(self.task.part);
        let h = self.part().handle_pose(q);
        self.placement.t_cw * Point3::from(h.translation.vector)
    }

    /// A scripted successful grasp: the arm jumps to the placement's nominal grasp of the
    /// task's handle and closes the gripper on it (for post-grasp-only evaluation).
    pub fn scripted_grasp(&mut self) -> Result<(), SimError> {
        self.q = self.placement.grasp_q.clone();
        self.gripper_width = self.config.gripper.max_width;
        self.gripper_closed = false;
        self.hold = None;
        self.gripper(GripperCommand::Close)
            .map_err(|e| SimError::ScriptedGrasp(e.to_string()))?;
        match self.hold {
            Some(h) if h.part == self.task.part => Ok(()),
            _ => Err(SimError::ScriptedGrasp(
                "the nominal grasp does not close on the task's handle".into(),
            )),
        }
    }

    /// Which part the gripper holds, if any.
    pub fn held_part(&self) -> Option<usize> {
        self.hold.map(|h| h.part)
    }

    /// The oracle policy for this trial's part.
    pub fn scripted_policy(&self, step: f64, chunk: usize, repr: ActionRepr) -> ScriptedPolicy {
        ScriptedPolicy {
            joint: self.part().joint,
            t_cw: self.placement.t_cw,
            direction: self.task.direction(),
            step,
            chunk,
            repr,
        }
    }

    /// A joint step per chunk step that a scripted policy can follow within the default
    /// safety limits: 1.5 cm for drawers, 0.04 rad for doors.
    pub fn scripted_step(&self) -> f64 {
        match self.part().kind {
            PartKind::Drawer => 0.015,
            PartKind::Door => 0.04,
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
        self.time_ns += (duration_s.max(0.0) * 1e9) as u64;
    }

    /// Applies a reached configuration to the held part: the part follows, the arm ends where
    /// the handle holds it.
    fn drag_held_part(&mut self, q_commanded: Vec<f64>) {
        let Some(hold) = self.hold else {
            self.q = q_commanded;
            return;
        };
        let commanded = self.placement.t_wb * self.config.arm.tcp_pose(&q_commanded);
        let part = &self.kitchen.parts[hold.part];
        let follow = hold.follow(part, self.state.position(hold.part), &commanded);
        if follow.resisted_translation > self.config.slip_distance {
            // Pulled too hard against the joint: the fingers slide off the handle.
            self.hold = None;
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
                self.hold = None;
                self.slips += 1;
                self.q = q_commanded;
            }
        }
    }

    /// The handle, if any, between the open fingers: a bar crossing the closing region, not
    /// lying along the closing axis, thin enough for the current opening.
    fn handle_between_fingers(&self) -> Option<(usize, f64)> {
        let t_tcp_world = self.t_world_tcp().inverse();
        let g = &self.config.gripper;
        let region = g.closing_region(self.gripper_width);
        self.kitchen.parts.iter().enumerate().find_map(|(i, part)| {
            let handle = part.handle;
            let pose = t_tcp_world * part.handle_pose(self.state.position(i));
            let along = pose.rotation * nalgebra::Vector3::x();
            // Too thick to enter the open jaws, or thinner than the jaws can close on.
            let min_width = self.config.arm.gripper_width[0];
            if along.y.abs() > 0.7
                || handle.thickness + 0.002 > self.gripper_width
                || handle.thickness < min_width
            {
                return None;
            }
            let half = handle.length / 2.0 - 2.0 * handle.thickness;
            let crosses = (0..=10).any(|k| {
                let x = -half + 2.0 * half * k as f64 / 10.0;
                region.contains(&(pose * Point3::new(x, 0.0, 0.0)))
            });
            crosses.then_some((i, handle.thickness))
        })
    }

    fn scene_meshes(&self, with_gripper: bool) -> (Mesh, Mesh) {
        let mut parts = Mesh::new();
        for (i, part) in self.kitchen.parts.iter().enumerate() {
            parts.append(&part.mesh_at(self.state.position(i)));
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
        self.drag_held_part(q.to_vec());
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
                self.hold = None;
                self.gripper_closed = false;
                self.gripper_width = self.config.gripper.max_width;
            }
            GripperCommand::Close => {
                self.gripper_closed = true;
                match self.handle_between_fingers() {
                    Some((part, thickness)) => {
                        let handle =
                            self.kitchen.parts[part].handle_pose(self.state.position(part));
                        self.hold = Some(Hold {
                            part,
                            t_handle_tcp: handle.inverse() * self.t_world_tcp(),
                        });
                        self.gripper_width = thickness;
                    }
                    None => self.gripper_width = self.config.arm.gripper_width[0],
                }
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

    fn stop(&mut self, reason: &str) -> Result<(), RobotError> {
        self.stopped = Some(reason.to_string());
        Ok(())
    }

    fn task_progress(&mut self) -> Option<TaskProgress> {
        let q = self.state.position(self.task.part);
        Some(TaskProgress {
            joint_position: q,
            fraction: self.task.fraction(q),
            success: self.task.succeeded(q),
            holding_target: self.hold.is_some_and(|h| h.part == self.task.part),
            resisted_steps: self.resisted_steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn small(skill: SynthSkill) -> SimConfig {
        SimConfig {
            image_size: [96, 54],
            ..SimConfig::new(skill, ArmModel::franka_panda())
        }
    }

    #[test]
    fn same_seed_same_trial_and_the_handle_is_in_view() {
        let a = SimRobot::new(small(SynthSkill::SlideOpening), 3).unwrap();
        let b = SimRobot::new(small(SynthSkill::SlideOpening), 3).unwrap();
        assert_eq!(a.placement(), b.placement());
        let h = a.target_handle_in_camera();
        let px = a.calibration().intrinsics.project(&h).expect("in front");
        assert!(a.calibration().intrinsics.contains(&px), "{px}");
    }

    #[test]
    fn a_closed_gripper_on_the_handle_drags_the_drawer_open() {
        let mut sim = SimRobot::new(small(SynthSkill::SlideOpening), 5).unwrap();
        let t_bw = sim.placement().t_wb.inverse();
        let rotation = super::super::placement::nominal_grasp_rotations()[0];
        let grasp = t_bw
            * sim.part().handle_pose(sim.task().q_start)
            * Pose::from_parts(Translation3::identity(), rotation);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let q_now = sim.state().unwrap().q;
        let q_grasp = sim
            .arm()
            .inverse(&grasp, &q_now, &IkOptions::global(), &mut rng)
            .expect("the placement made the grasp reachable")
            .q;
        sim.move_joints(&q_grasp, 1.0).unwrap();
        sim.gripper(GripperCommand::Close).unwrap();
        assert_eq!(sim.held_part(), Some(sim.task().part));
        // Pull 25 cm out along the front normal (world +y) in 1 cm steps.
        let pull = t_bw.rotation * nalgebra::Vector3::y();
        let mut target = grasp;
        for _ in 0..25 {
            target = Pose::from_parts(
                Translation3::from(target.translation.vector + pull * 0.01),
                target.rotation,
            );
            sim.move_tcp(&target, 0.1).unwrap();
        }
        let progress = sim.task_progress().unwrap();
        assert!(
            progress.joint_position > sim.task().q_start + 0.2,
            "{progress:?}"
        );
        assert!(progress.holding_target);
        assert_eq!(progress.resisted_steps, 0);
    }
}
