//! Grasp selection as the paper does it, and its two ablations.

use nalgebra::{Point3, UnitQuaternion};
use serde::Serialize;
use zm_core::pose::Pose;

use super::{GraspCandidate, GraspOrigin};

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum SelectionMode {
    /// The paper: the best-scored grasp within `radius` (m) of the affordance point.
    AffordanceAndGrasp { radius: f64 },
    /// Ablation: the best-scored grasp anywhere (no affordance).
    ScoreOnly,
    /// Ablation: no grasp model; the TCP goes to the affordance point with the gripper's
    /// initial orientation.
    AffordancePointOnly,
}

impl SelectionMode {
    /// 3 cm: on the shortest handles (10 cm) that keeps the fingers clear of the handle's posts.
    pub fn paper() -> Self {
        SelectionMode::AffordanceAndGrasp { radius: 0.03 }
    }

    pub fn name(&self) -> &'static str {
        match self {
            SelectionMode::AffordanceAndGrasp { .. } => "affordance+grasp",
            SelectionMode::ScoreOnly => "score-only",
            SelectionMode::AffordancePointOnly => "affordance-point-only",
        }
    }
}

/// Chooses the grasp (camera frame). `contact` is the lifted affordance point, `initial` the
/// gripper's current orientation in the camera frame, `max_width` the gripper's full opening.
pub fn select_grasp(
    mode: SelectionMode,
    candidates: &[GraspCandidate],
    contact: Option<&Point3<f64>>,
    initial: &UnitQuaternion<f64>,
    max_width: f64,
) -> Option<GraspCandidate> {
    let best = |it: &mut dyn Iterator<Item = &GraspCandidate>| {
        it.max_by(|a, b| a.score.total_cmp(&b.score)).copied()
    };
    match mode {
        SelectionMode::AffordanceAndGrasp { radius } => {
            let contact = contact?;
            best(&mut candidates.iter().filter(|c| {
                (Point3::from(c.t_c_tcp.translation.vector) - contact).norm() <= radius
            }))
        }
        SelectionMode::ScoreOnly => best(&mut candidates.iter()),
        SelectionMode::AffordancePointOnly => contact.map(|p| GraspCandidate {
            t_c_tcp: Pose::from_parts(p.coords.into(), *initial),
            width: max_width,
            score: 0.0,
            origin: GraspOrigin::AffordancePoint,
        }),
    }
}

/// A parallel gripper is symmetric under a half turn about its approach axis: of the two
/// equivalent poses of `grasp`, the one closer to `reference` (so the wrist turns less).
pub fn closest_equivalent(
    grasp: &GraspCandidate,
    reference: &UnitQuaternion<f64>,
) -> GraspCandidate {
    let half_turn =
        UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), std::f64::consts::PI);
    let flipped = grasp.t_c_tcp.rotation * half_turn;
    if flipped.angle_to(reference) < grasp.t_c_tcp.rotation.angle_to(reference) {
        GraspCandidate {
            t_c_tcp: Pose::from_parts(grasp.t_c_tcp.translation, flipped),
            ..*grasp
        }
    } else {
        *grasp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64, score: f64) -> GraspCandidate {
        GraspCandidate {
            t_c_tcp: Pose::translation(x, 0.0, 0.5),
            width: 0.03,
            score,
            origin: GraspOrigin::Antipodal,
        }
    }

    #[test]
    fn each_mode_picks_as_documented() {
        let cands = [at(0.0, 0.5), at(0.02, 0.7), at(0.3, 0.99)];
        let contact = Point3::new(0.0, 0.0, 0.5);
        let id = UnitQuaternion::identity();
        let paper =
            select_grasp(SelectionMode::paper(), &cands, Some(&contact), &id, 0.08).unwrap();
        assert_eq!(paper.score, 0.7);
        let score = select_grasp(SelectionMode::ScoreOnly, &cands, None, &id, 0.08).unwrap();
        assert_eq!(score.score, 0.99);
        let point = select_grasp(
            SelectionMode::AffordancePointOnly,
            &[],
            Some(&contact),
            &id,
            0.08,
        )
        .unwrap();
        assert_eq!(point.origin, GraspOrigin::AffordancePoint);
        let far = Point3::new(1.0, 0.0, 0.5);
        assert!(select_grasp(SelectionMode::paper(), &cands, Some(&far), &id, 0.08).is_none());
    }

    #[test]
    fn the_equivalent_grasp_nearer_the_reference_is_kept() {
        let g = at(0.0, 1.0);
        let turned = UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0);
        let e = closest_equivalent(&g, &turned);
        assert!(e.t_c_tcp.rotation.angle_to(&turned) < 0.2);
        assert_eq!(closest_equivalent(&g, &UnitQuaternion::identity()), g);
    }
}
