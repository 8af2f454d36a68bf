//! Planning one clip: the kitchen, which part the hand moves, the skill's joint and wrist
//! trajectories, the head camera and the detector's reports, frame by frame. Planning is cheap
//! and sequential per clip (one seeded RNG stream), so rendering can then run in any order.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::hand_model::{GRASP_POINT, HandModel};
use super::skill::{NarrationWords, SynthSkill, narrate};
use super::{SynthConfig, SynthError};
use crate::hands::{CONTACT_FURNITURE, CONTACT_NONE, Hand};
use zm_core::camera::Intrinsics;
use zm_core::pose::Pose;
use zm_world::camera_motion::{HeadMotion, egocentric_eye, gaussian_vector};
use zm_world::motion::{interpolate_pose, min_jerk, min_jerk_between};
use zm_world::object::ObjectStage;
use zm_world::scene::{Kitchen, KitchenState, PartKind};
use zm_world::skill::SkillTarget;

/// Everything about one frame of a clip's video, before rendering.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePlan {
    /// 1-based frame number in the video.
    pub frame: u64,
    /// The true metric world-to-camera pose.
    pub t_cw: Pose,
    pub state: KitchenState,
    /// The true wrist pose (the official wrist frame, see [`super::hand_model`]), metric world.
    pub t_world_wrist: Pose,
    /// The held object's world pose (object skills).
    pub held: Option<Pose>,
    pub grip: f64,
    /// Where the forearm ends, world frame.
    pub elbow: Point3<f64>,
    /// The right hand's 100DOH contact state.
    pub contact: i32,
    /// What the detector reports; `None` = no hand file for this frame.
    pub detection: Option<Hand>,
    /// Whether the frame is registered in the EPIC-Fields reconstruction.
    pub registered: bool,
}

/// One clip (and its video, which holds it with a few frames of padding on each side).
#[derive(Debug, Clone, PartialEq)]
pub struct ClipPlan {
    pub index: usize,
    pub skill: SynthSkill,
    pub participant_id: String,
    pub video_id: String,
    pub narration_id: String,
    pub words: NarrationWords,
    /// The narration's spoken time, as a frame number.
    pub narration_frame: u64,
    pub kitchen: Kitchen,
    /// What the hand moves.
    pub subject: Subject,
    pub hand: HandModel,
    pub camera: Intrinsics,
    /// COLMAP units per metre of this video's reconstruction.
    pub scale: f64,
    pub start_frame: u64,
    pub stop_frame: u64,
    pub frames: Vec<FramePlan>,
    /// Seeds the per-frame randomness of rendering (sensor noise, sparse points).
    pub frame_seed: u64,
    /// Exposure factor of this video's camera.
    pub exposure: f32,
}

/// What the hand moves in a clip.
#[derive(Debug, Clone, PartialEq)]
pub enum Subject {
    /// The articulated part of this index in `kitchen.parts`.
    Part(usize),
    /// A free object, with what stands beside it and the path the skill moves it on.
    Object(Box<ObjectStage>),
}

impl ClipPlan {
    /// The index of the part the hand moves (articulated skills).
    pub fn part(&self) -> Option<usize> {
        match self.subject {
            Subject::Part(i) => Some(i),
            Subject::Object(_) => None,
        }
    }

    /// The staged object skill (object skills).
    pub fn object_stage(&self) -> Option<&ObjectStage> {
        match &self.subject {
            Subject::Object(stage) => Some(stage),
            Subject::Part(_) => None,
        }
    }
}

/// The random generator of clip `index`: its own ChaCha stream of the master seed, so clips are
/// independent of each other and of the order they are made in.
pub fn clip_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// The phases of a clip's video, in frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Timeline {
    pub(super) pre: usize,
    pub(super) approach: usize,
    pub(super) manipulation: usize,
    pub(super) hold: usize,
    pub(super) post: usize,
}

impl Timeline {
    pub(super) fn random<R: Rng + ?Sized>(rng: &mut R, config: &SynthConfig) -> Timeline {
        let [lo, hi] = config.frames_per_clip;
        let length = rng.random_range(lo..=hi.max(lo));
        let approach = ((length as f64 * rng.random_range(0.2..0.3)).round() as usize).max(3);
        let hold = ((length as f64 * rng.random_range(0.05..0.1)).round() as usize).max(2);
        let manipulation = length.saturating_sub(approach + hold).max(2);
        let [plo, phi] = config.padding_frames;
        Timeline {
            pre: rng.random_range(plo..=phi.max(plo)),
            approach,
            manipulation,
            hold,
            post: rng.random_range(plo..=phi.max(plo)),
        }
    }

    pub(super) fn clip_length(&self) -> usize {
        self.approach + self.manipulation + self.hold
    }

    pub(super) fn total(&self) -> usize {
        self.pre + self.clip_length() + self.post
    }
}

/// Where the hand is and what the part (or the held object) does at one frame.
pub(super) struct HandKeyframe {
    pub(super) q: f64,
    pub(super) t_world_wrist: Pose,
    pub(super) held: Option<Pose>,
    pub(super) grip: f64,
    pub(super) contact: i32,
}

/// Plans clip `index` of the configured set.
pub fn plan_clip(config: &SynthConfig, index: usize) -> Result<ClipPlan, SynthError> {
    config.validate()?;
    let mut rng = clip_rng(config.seed, index);
    let skill = config.skills[index % config.skills.len()];
    let kitchen = Kitchen::random(&mut rng, &config.kitchen);
    let kind = match skill.target() {
        SkillTarget::Part(kind) => kind,
        SkillTarget::Object(object_skill) => {
            return super::object_clip::plan(config, index, rng, kitchen, skill, object_skill);
        }
    };
    let part = *kitchen
        .parts_of_kind(kind)
        .choose(&mut rng)
        .ok_or(SynthError::NoPart { clip: index, skill })?;
    let hand = HandModel::random(&mut rng);
    let (q_start, q_end) = joint_travel(&mut rng, &kitchen, part, skill);
    let t_handle_wrist = random_grip(&mut rng, kitchen.parts[part].handle.length);
    let timeline = Timeline::random(&mut rng, config);
    let keyframes = hand_keyframes(
        &mut rng,
        &kitchen,
        part,
        &t_handle_wrist,
        q_start,
        q_end,
        &timeline,
    );

    let camera = random_camera(&mut rng, config.image_size);
    let head = random_head(&mut rng, &kitchen, part, &keyframes, timeline.total());
    let handle_start = kitchen.parts[part].handle_pose(q_start).translation.vector;
    let clip = ClipScene {
        kitchen,
        subject: Subject::Part(part),
        hand,
        camera,
        head,
        look_start: handle_start,
    };
    Ok(assemble(
        config, index, &mut rng, skill, clip, &keyframes, &timeline,
    ))
}

/// What a clip films, before its frames are laid out.
pub(super) struct ClipScene {
    pub(super) kitchen: Kitchen,
    pub(super) subject: Subject,
    pub(super) hand: HandModel,
    pub(super) camera: Intrinsics,
    pub(super) head: HeadMotion,
    /// Where the person looks at first (the handle, the object); the gaze drifts towards the hand.
    pub(super) look_start: Vector3<f64>,
}

/// The frames of a clip from its hand keyframes, then its ids, narration and scale (drawn in
/// this order from `rng`, after the scene).
pub(super) fn assemble(
    config: &SynthConfig,
    index: usize,
    rng: &mut ChaCha8Rng,
    skill: SynthSkill,
    clip: ClipScene,
    keyframes: &[HandKeyframe],
    timeline: &Timeline,
) -> ClipPlan {
    let ClipScene {
        kitchen,
        subject,
        hand,
        camera,
        head,
        look_start,
    } = clip;
    let wrist_start = keyframes[timeline.pre].t_world_wrist.translation.vector;
    let missed = config.detector.missed_frames(rng, timeline.total());
    let mut frames = Vec::with_capacity(timeline.total());
    for (k, key) in keyframes.iter().enumerate() {
        let grasp_point = key.t_world_wrist * Point3::from(GRASP_POINT);
        let target = Point3::from(look_start.lerp(&grasp_point.coords, 0.6));
        let hand_offset = key.t_world_wrist.translation.vector - wrist_start;
        let t_cw = head.t_cw(k as f64 / config.fps, k, &target, &hand_offset);
        let mut state = kitchen.rest_state();
        if let Subject::Part(part) = subject {
            state.set(part, key.q);
        }
        let detection = if missed[k] {
            None
        } else {
            config
                .detector
                .detect(rng, &hand, key.grip, &key.t_world_wrist, &t_cw, &camera)
        };
        frames.push(FramePlan {
            frame: k as u64 + 1,
            t_cw,
            state,
            t_world_wrist: key.t_world_wrist,
            held: key.held,
            grip: key.grip,
            elbow: elbow(&key.t_world_wrist, &t_cw, hand.size),
            contact: key.contact,
            detection,
            registered: !rng.random_bool(config.unregistered_fraction.clamp(0.0, 1.0)),
        });
    }
    let participant_id = format!("S{:02}", rng.random_range(1..=8));
    let video_id = format!("{participant_id}_{:03}", index + 1);
    let start_frame = timeline.pre as u64 + 1;
    let stop_frame = (timeline.pre + timeline.clip_length()) as u64;
    let stage = match &subject {
        Subject::Object(stage) => Some(stage.as_ref()),
        Subject::Part(_) => None,
    };
    let words = narrate(skill, stage, rng);
    let narration_frame = (start_frame as i64 + rng.random_range(-10..=10)).max(1) as u64;
    let [lo, hi] = config.scale_range;
    let scale = (rng.random_range(lo.ln()..=hi.ln().max(lo.ln()))).exp();
    ClipPlan {
        index,
        skill,
        narration_id: format!("{video_id}_0"),
        participant_id,
        video_id,
        words,
        narration_frame,
        kitchen,
        subject,
        hand,
        camera,
        scale,
        start_frame,
        stop_frame,
        frames,
        frame_seed: rng.random(),
        exposure: rng.random_range(0.9..1.1),
    }
}

/// Start and end joint positions of the moved part.
fn joint_travel<R: Rng + ?Sized>(
    rng: &mut R,
    kitchen: &Kitchen,
    part: usize,
    skill: SynthSkill,
) -> (f64, f64) {
    let joint = &kitchen.parts[part].joint;
    let closed = joint.at_fraction(rng.random_range(0.0..0.04));
    let open = match kitchen.parts[part].kind {
        PartKind::Drawer => joint.at_fraction(rng.random_range(0.6..1.0)),
        PartKind::Door => joint.clamp(rng.random_range(1.0..1.6)),
    };
    if skill.opens() {
        (closed, open)
    } else {
        (open, closed)
    }
}

/// `T_handle_wrist` of a power grasp on a bar of length `bar_length`: fingers pointing into the
/// front (wrist z = −handle z), thumb along the bar (wrist x = handle x), palm facing the handle's
/// +y side (palm down on a drawer bar, towards the left on a vertical door bar), perturbed so
/// no two grasps are alike.
pub(super) fn random_grip<R: Rng + ?Sized>(rng: &mut R, bar_length: f64) -> Pose {
    let base = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let wobble = UnitQuaternion::from_euler_angles(
        rng.random_range(-0.2..0.2),
        rng.random_range(-0.15..0.15),
        rng.random_range(-0.25..0.25),
    );
    let r_hw = base * wobble;
    let along = rng.random_range(-0.25..0.25) * bar_length;
    let grasp_on_bar = Vector3::new(along, 0.0, 0.0);
    let p_hw = grasp_on_bar - r_hw * Vector3::from(GRASP_POINT);
    Pose::from_parts(Translation3::from(p_hw), r_hw)
}

#[allow(clippy::too_many_arguments)]
fn hand_keyframes<R: Rng + ?Sized>(
    rng: &mut R,
    kitchen: &Kitchen,
    part: usize,
    t_handle_wrist: &Pose,
    q_start: f64,
    q_end: f64,
    timeline: &Timeline,
) -> Vec<HandKeyframe> {
    let the_part = &kitchen.parts[part];
    let grasp_at = |q: f64| the_part.handle_pose(q) * t_handle_wrist;
    let grasp_start = grasp_at(q_start);
    let grasp_end = grasp_at(q_end);
    // The hand comes from below and in front, turned a little away from its grasp.
    let reach_offset = Vector3::new(
        rng.random_range(-0.06..0.06),
        rng.random_range(0.12..0.22),
        -rng.random_range(0.05..0.15),
    );
    let reach_turn = UnitQuaternion::from_scaled_axis(gaussian_vector(rng, 0.25));
    let reach_start = Pose::from_parts(
        Translation3::from(grasp_start.translation.vector + reach_offset),
        reach_turn * grasp_start.rotation,
    );
    let release_back = the_part.front_normal_at(q_end).into_inner() * rng.random_range(0.05..0.1);
    let release_end = Pose::from_parts(
        Translation3::from(grasp_end.translation.vector + release_back + Vector3::z() * -0.03),
        grasp_end.rotation,
    );
    let open_grip = rng.random_range(0.1..0.3);
    let mut keys = Vec::with_capacity(timeline.total());
    for _ in 0..timeline.pre {
        keys.push(HandKeyframe {
            q: q_start,
            t_world_wrist: reach_start,
            held: None,
            grip: open_grip,
            contact: CONTACT_NONE,
        });
    }
    for a in 0..timeline.approach {
        let s = min_jerk((a + 1) as f64 / timeline.approach as f64);
        keys.push(HandKeyframe {
            q: q_start,
            t_world_wrist: interpolate_pose(&reach_start, &grasp_start, s),
            held: None,
            grip: open_grip + (1.0 - open_grip) * min_jerk((s - 0.5) * 2.0),
            contact: CONTACT_NONE,
        });
    }
    for m in 0..timeline.manipulation {
        let q = min_jerk_between(q_start, q_end, m, timeline.manipulation);
        keys.push(HandKeyframe {
            q,
            t_world_wrist: grasp_at(q),
            held: None,
            grip: 1.0,
            contact: CONTACT_FURNITURE,
        });
    }
    for _ in 0..timeline.hold {
        keys.push(HandKeyframe {
            q: q_end,
            t_world_wrist: grasp_end,
            held: None,
            grip: 1.0,
            contact: CONTACT_FURNITURE,
        });
    }
    for p in 0..timeline.post {
        let s = min_jerk((p + 1) as f64 / timeline.post as f64);
        keys.push(HandKeyframe {
            q: q_end,
            t_world_wrist: interpolate_pose(&grasp_end, &release_end, s),
            held: None,
            grip: 1.0 + (open_grip - 1.0) * s,
            contact: CONTACT_NONE,
        });
    }
    keys
}

/// EPIC's camera at the configured image size: fx ≈ 250, fy ≈ 249 at 456×256, principal point at
/// the centre, no distortion.
pub(super) fn random_camera<R: Rng + ?Sized>(rng: &mut R, image_size: [u32; 2]) -> Intrinsics {
    let fx = rng.random_range(248.0..253.0);
    let fy = fx * rng.random_range(0.993..0.998);
    Intrinsics::pinhole(456, 256, fx, fy, 228.0, 128.0).resized(image_size[0], image_size[1])
}

/// A head placed as an egocentric camera sees a hand at work: 0.5–0.8 m from the grasp, above
/// it (crouching for low drawers), a little to the left of the right hand, and clear of the
/// hand's and the part's whole sweep so a swinging door never reaches it.
fn random_head<R: Rng + ?Sized>(
    rng: &mut R,
    kitchen: &Kitchen,
    part: usize,
    keys: &[HandKeyframe],
    frames: usize,
) -> HeadMotion {
    let the_part = &kitchen.parts[part];
    let grasps: Vec<Point3<f64>> = keys
        .iter()
        .filter(|k| k.contact == CONTACT_FURNITURE)
        .map(|k| k.t_world_wrist * Point3::from(GRASP_POINT))
        .collect();
    let reference = grasps
        .get(grasps.len() / 2)
        .copied()
        .unwrap_or_else(|| Point3::from(the_part.handle_pose(0.0).translation.vector));
    let sweep = |y: f64, k: &HandKeyframe| {
        let panel_edge = the_part.handle_pose(k.q).translation.y + 0.06;
        y.max(k.t_world_wrist.translation.y + 0.12)
            .max(panel_edge + 0.2)
    };
    let clearance = keys.iter().fold(f64::MIN, sweep);
    let base = egocentric_eye(rng, &reference, clearance);
    HeadMotion::random(rng, base, frames)
}

/// The elbow: a forearm length back from the wrist, bent towards the right shoulder.
fn elbow(t_world_wrist: &Pose, t_cw: &Pose, hand_size: f64) -> Point3<f64> {
    let t_wc = t_cw.inverse();
    let shoulder = t_wc * Point3::new(0.18, 0.25, -0.05);
    let wrist = Point3::from(t_world_wrist.translation.vector);
    let back = -(t_world_wrist.rotation * Vector3::z());
    let towards_shoulder = (shoulder - wrist).try_normalize(1e-9).unwrap_or(back);
    let direction = (back * 0.6 + towards_shoulder * 0.4)
        .try_normalize(1e-9)
        .unwrap_or(back);
    wrist + direction * 0.27 * hand_size
}
