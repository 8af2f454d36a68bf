//! A staged object skill in the simulator: the free object the robot is to move and what stands
//! beside it ([`zm_world::object`]), a dense sample of the object's surface for the grasp test,
//! the rigid hold, and the release.
//!
//! The physics is that of a firm grasp on a rigid object: once the jaws close on the object's
//! graspable part it moves with the gripper; it never passes through the counter (a commanded
//! motion that would push it in is resisted and not carried out); let go, it falls straight
//! down onto the counter, and stands if it was upright and low, or lies where it fell.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use zm_core::pose::Pose;
use zm_world::object::{ObjectStage, Placed};
use zm_world::render::Mesh;
use zm_world::scene::labels;

use crate::gripper::GripperGeometry;

/// What the jaws closed on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Closing {
    /// Nothing of the object between the fingers, or too little to hold.
    Nothing,
    /// The graspable part, `width` across: the object is held.
    Held { width: f64 },
    /// Mostly the object's ungraspable part (a blade, a spoon's bowl): the fingers close on it
    /// but it slips out.
    OffGraspable { width: f64 },
}

/// How a let-go object came to rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Release {
    /// Upright and low: it stands on the counter.
    Resting,
    /// Let go tilted or from too high: it fell, from `height` metres.
    Dropped { height: f64 },
}

/// An object let go this close above the counter, tilted this little, stands where it was put.
pub const PLACE_HEIGHT: f64 = 0.03;
pub const PLACE_TILT: f64 = 0.35;

/// Of the object points between the fingers, at least this fraction must lie on the graspable
/// part for the grasp to hold.
const GRASPABLE_SHARE: f64 = 0.5;

/// The rigid hold: where the TCP took the object, in the object frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectHold {
    pub t_object_tcp: Pose,
}

/// One staged object skill and the held object's state.
#[derive(Debug, Clone)]
pub struct ObjectScene {
    pub stage: ObjectStage,
    /// Height of the counter's top.
    pub counter_z: f64,
    /// The held object's pose now.
    pub pose: Pose,
    /// Surface points, object frame, each with whether it is graspable.
    surface: Vec<(Point3<f64>, bool)>,
    hold: Option<ObjectHold>,
    released: Option<Release>,
}

impl ObjectScene {
    /// The scene at the stage's start, the object's surface sampled every ~4 mm.
    pub fn new<R: Rng + ?Sized>(rng: &mut R, stage: ObjectStage, counter_z: f64) -> Self {
        let object = &stage.held.object;
        let count = ((object.mesh.area() / 1.6e-5) as usize).clamp(600, 6000);
        let surface = object
            .mesh
            .sample_surface(rng, count)
            .into_iter()
            .map(|s| (s.position, object.graspable(&s.position)))
            .collect();
        Self {
            pose: stage.held.pose,
            stage,
            counter_z,
            surface,
            hold: None,
            released: None,
        }
    }

    pub fn hold(&self) -> Option<ObjectHold> {
        self.hold
    }

    pub fn released(&self) -> Option<Release> {
        self.released
    }

    /// What closing the jaws at `t_world_tcp`, open `width`, would take.
    pub fn closing(&self, gripper: &GripperGeometry, t_world_tcp: &Pose, width: f64) -> Closing {
        let region = gripper.closing_region(width);
        let t_tcp_object = t_world_tcp.inverse() * self.pose;
        let (mut lo, mut hi, mut count, mut graspable) = (f64::MAX, f64::MIN, 0usize, 0usize);
        for (p, ok) in &self.surface {
            let q = t_tcp_object * p;
            if region.contains(&q) {
                lo = lo.min(q.y);
                hi = hi.max(q.y);
                count += 1;
                graspable += usize::from(*ok);
            }
        }
        // A few stray points are a graze, not a grip.
        if count < 4 {
            return Closing::Nothing;
        }
        let across = hi - lo;
        if (graspable as f64) < GRASPABLE_SHARE * count as f64 {
            Closing::OffGraspable { width: across }
        } else {
            Closing::Held { width: across }
        }
    }

    /// Takes hold at `t_world_tcp`.
    pub fn take(&mut self, t_world_tcp: &Pose) {
        self.hold = Some(ObjectHold {
            t_object_tcp: self.pose.inverse() * t_world_tcp,
        });
        self.released = None;
    }

    /// Where the held object would be with the TCP at `t_world_tcp`, or `None` when that pushes
    /// it into the counter.
    pub fn carried_to(&self, t_world_tcp: &Pose) -> Option<Pose> {
        let hold = self.hold?;
        let pose = t_world_tcp * hold.t_object_tcp.inverse();
        (self.lowest_point(&pose) >= self.counter_z - 0.005).then_some(pose)
    }

    pub fn move_to(&mut self, pose: Pose) {
        self.pose = pose;
    }

    /// Lets go: the object falls onto the counter.
    pub fn let_go(&mut self) {
        if self.hold.take().is_none() {
            return;
        }
        let height = self.lowest_point(&self.pose) - self.counter_z;
        let up = self.pose.rotation * Vector3::z();
        let tilt = up.angle(&Vector3::z());
        if height <= PLACE_HEIGHT && tilt <= PLACE_TILT {
            let yaw = self.pose.rotation.euler_angles().2;
            let at = self.pose.translation.vector;
            self.pose = Pose::from_parts(
                Translation3::new(at.x, at.y, self.counter_z),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            );
            self.released = Some(Release::Resting);
        } else {
            let fallen = Vector3::new(0.0, 0.0, -height.max(0.0));
            self.pose = Pose::from_parts(
                Translation3::from(self.pose.translation.vector + fallen),
                self.pose.rotation,
            );
            self.released = Some(Release::Dropped { height });
        }
    }

    /// The world height of the object's lowest surface point at `pose`.
    pub fn lowest_point(&self, pose: &Pose) -> f64 {
        self.surface
            .iter()
            .step_by(8)
            .map(|(p, _)| (pose * p).z)
            .fold(f64::MAX, f64::min)
    }

    /// The centre of the graspable surface points nearest the object's grasp bar (object
    /// frame): where a hand would take it.
    pub fn grasp_point(&self) -> Point3<f64> {
        let bar = self.stage.held.object.grasp_bar().t_object_bar;
        let centre = Point3::from(bar.translation.vector);
        let near: Vec<&Point3<f64>> = self
            .surface
            .iter()
            .filter(|(p, ok)| *ok && (p - centre).norm() < 0.04)
            .map(|(p, _)| p)
            .collect();
        if near.is_empty() {
            return centre;
        }
        let sum = near.iter().fold(Vector3::zeros(), |acc, p| acc + p.coords);
        Point3::from(sum / near.len() as f64)
    }

    /// The surface points (object frame) and whether each is graspable.
    pub fn surface(&self) -> &[(Point3<f64>, bool)] {
        &self.surface
    }

    /// The objects at `pose` for the held one: the held object labelled with its graspable
    /// part (the task's affordance region), the companion as a loose object.
    pub fn mesh_with_held_at(&self, pose: &Pose) -> Mesh {
        let held = &self.stage.held.object;
        let mut mesh = held.mesh_with_graspable(pose, labels::HELD, labels::GRASPABLE);
        if let Some(Placed { object, pose }) = &self.stage.companion {
            mesh.append(&object.mesh_at(pose, labels::OBJECT));
        }
        mesh
    }

    pub fn mesh(&self) -> Mesh {
        self.mesh_with_held_at(&self.pose)
    }
}
