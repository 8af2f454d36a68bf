//! A model-free antipodal grasp sampler on a single-view point cloud (after Dex-Net and GPD).
//!
//! For each sampled surface point with a normal:
//! 1. the approach runs against the normal (into the surface);
//! 2. the closing axis is taken across the object's local extent (the principal direction of
//!    the neighbourhood, turned a quarter about the approach), and at a few rolls about it;
//! 3. the TCP is pushed a few depths into the object; the points between the open fingers must
//!    be enough, and their extent along the closing axis (plus clearance) must fit the jaw;
//!    the grasp is centred on them;
//! 4. **friction cone**: on each jaw, the contacts are the points at the object's extreme along
//!    the closing axis. A contact whose normal lies within `atan(μ)` of the jaw's push direction
//!    (reversed) holds (side score 1). A side whose contacts face the jaw but outside the cone
//!    would slip: the grasp is refused. A side whose surface faces away from the camera is
//!    unseen (single view): it is assumed antipodal at half score. At least one side must be
//!    seen and inside its cone; and the jaws must close across the held segment (its principal
//!    direction, over a slab 2.5× the fingers' breadth, at most 60° from the breadth axis);
//! 5. **collision**: no cloud point may lie inside either finger or the palm (parry
//!    point-in-cuboid tests on the boxes of [`GripperGeometry`]).
//!
//! The support the objects rest on (the cloud's dominant plane, [`SupportPlane`]) is taken out
//! first, as Dex-Net and GPD segment the object from its table: no seed lies on it, its points
//! are neither held nor obstacles, and instead no finger or palm corner of the open gripper may
//! reach more than [`SUPPORT_TOLERANCE`] through it. So a spoon lying on the counter is taken
//! with the fingertips at the counter, as a person would.
//!
//! The score is the mean side score × how well the region is filled × a preference for narrow
//! openings × how squarely the jaws cross the segment; near-duplicates are suppressed.

use nalgebra::{Matrix3, Point3, Rotation3, Unit, UnitQuaternion, Vector3};
use parry3d_f64::query::PointQuery;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use zm_core::pose::Pose;

use super::cloud::{SceneCloud, scatter};
use super::support::{SUPPORT_TOLERANCE, SupportPlane};
use super::{GraspCandidate, GraspOrigin, GraspSource, GraspSourceError};
use crate::gripper::{GripperGeometry, TcpBox};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntipodalParams {
    /// Coulomb friction coefficient μ; the cone's half-angle is atan(μ).
    pub friction: f64,
    pub seeds: usize,
    /// Rolls of the closing axis tried per seed (spread over half a turn).
    pub rolls: usize,
    /// How far behind the seed surface the TCP is placed, metres.
    pub depths: [f64; 4],
    /// Fewest points between the fingers.
    pub min_points: usize,
    /// Free space left between the object and each finger when open, metres.
    pub clearance: f64,
    /// Only seeds within this distance of the focus point (when one is given); half of them
    /// within a quarter of it.
    pub focus_radius: f64,
    pub max_candidates: usize,
    pub seed: u64,
}

impl Default for AntipodalParams {
    fn default() -> Self {
        Self {
            friction: 0.5,
            seeds: 160,
            rolls: 4,
            depths: [0.004, 0.008, 0.012, 0.016],
            min_points: 6,
            clearance: 0.006,
            focus_radius: 0.12,
            max_candidates: 40,
            seed: 0,
        }
    }
}

/// The sampler (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntipodalSampler {
    pub gripper: GripperGeometry,
    pub params: AntipodalParams,
}

enum Side {
    InCone,
    Unseen,
    Slips,
}

impl AntipodalSampler {
    pub fn new(gripper: GripperGeometry, params: AntipodalParams) -> Self {
        Self { gripper, params }
    }

    /// The direction of largest spread of the points near `p`, flattened against `approach`.
    fn principal_direction(
        &self,
        cloud: &SceneCloud,
        p: &Point3<f64>,
        approach: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        let near = cloud.within(p, 0.015);
        if near.len() < 4 {
            return None;
        }
        let points: Vec<Point3<f64>> = near.iter().map(|&i| cloud.points[i]).collect();
        let (_, eig) = scatter(&points)?;
        let k = eig.eigenvalues.imax();
        let v: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
        (v - approach * v.dot(approach)).try_normalize(1e-9)
    }

    fn side(&self, cloud: &SceneCloud, contacts: &[usize], outward: &Vector3<f64>) -> Side {
        let cone = self.params.friction.atan().cos();
        let mut facing = false;
        for &i in contacts {
            let Some(n) = cloud.normals[i] else {
                continue;
            };
            let c = n.dot(outward);
            if c >= cone {
                return Side::InCone;
            }
            facing |= c > 75f64.to_radians().cos();
        }
        if facing { Side::Slips } else { Side::Unseen }
    }

    /// How far from the TCP any part of the open gripper reaches.
    fn reach(&self) -> f64 {
        let g = &self.gripper;
        (g.finger_length + g.palm_depth + g.tip)
            .hypot(g.max_width / 2.0 + g.finger_thickness)
            .hypot(g.palm_breadth / 2.0)
    }

    /// Evaluates the grasp at `seed_point` pushed `depth` along the approach, with rotation
    /// `rotation` (camera frame). `near` are the cloud points around the seed and `local` their
    /// coordinates in the rotated frame at the seed (so the TCP frame is `local − depth·z`).
    #[allow(clippy::too_many_arguments)]
    fn evaluate(
        &self,
        cloud: &SceneCloud,
        support: Option<&SupportPlane>,
        near: &[usize],
        near_on_support: &[bool],
        local_at_seed: &[Point3<f64>],
        seed_point: &Point3<f64>,
        rotation: &UnitQuaternion<f64>,
        depth: f64,
    ) -> Option<GraspCandidate> {
        let g = &self.gripper;
        let local: Vec<Point3<f64>> = local_at_seed
            .iter()
            .map(|p| Point3::new(p.x, p.y, p.z - depth))
            .collect();
        let open = g.closing_region(g.max_width);
        let on_support = |k: usize| near_on_support[k];
        let between: Vec<usize> = (0..near.len())
            .filter(|&k| inside(&open, &local[k]) && !on_support(k))
            .collect();
        if between.len() < self.params.min_points {
            return None;
        }
        let (lo, hi) = between.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &k| {
            (lo.min(local[k].y), hi.max(local[k].y))
        });
        let width = hi - lo + 2.0 * self.params.clearance;
        if width > g.max_width {
            return None;
        }
        // The jaws must close across the held segment, not along it: the segment's direction,
        // seen over a slab 2.5× the fingers' breadth (the fingers' own breadth is too short to
        // tell a bar's length from its thickness), must lie near the fingers' breadth axis.
        let slab = TcpBox {
            half_extents: Vector3::new(
                2.5 * open.half_extents.x,
                open.half_extents.y,
                open.half_extents.z,
            ),
            ..open
        };
        let held: Vec<Point3<f64>> = (0..local.len())
            .filter(|&k| inside(&slab, &local[k]) && !on_support(k))
            .map(|k| local[k])
            .collect();
        let across = principal_axis(&held).map_or(0.0, |e| e.y.abs());
        if across > 0.5 {
            return None;
        }
        let shift = (hi + lo) / 2.0;
        let y_axis = rotation * Vector3::y();
        let approach = rotation * Vector3::z();
        let centre = seed_point + approach * depth + y_axis * shift;
        let band = 0.003;
        let contacts = |upper: bool| -> Vec<usize> {
            between
                .iter()
                .filter(|&&k| {
                    if upper {
                        local[k].y >= hi - band
                    } else {
                        local[k].y <= lo + band
                    }
                })
                .map(|&k| near[k])
                .collect()
        };
        let sides = [
            self.side(cloud, &contacts(true), &y_axis),
            self.side(cloud, &contacts(false), &-y_axis),
        ];
        if sides.iter().any(|s| matches!(s, Side::Slips))
            || !sides.iter().any(|s| matches!(s, Side::InCone))
        {
            return None;
        }
        let off_support: Vec<Point3<f64>> = (0..local.len())
            .filter(|&k| !on_support(k))
            .map(|k| local[k])
            .collect();
        if self.collides(&off_support, shift, width)
            || support.is_some_and(|plane| self.passes_through(plane, &centre, rotation))
        {
            return None;
        }
        let side_score: f64 = sides
            .iter()
            .map(|s| if matches!(s, Side::InCone) { 1.0 } else { 0.5 })
            .sum::<f64>()
            / 2.0;
        let fill = (between.len() as f64 / 30.0).min(1.0);
        let narrow = 1.0 - 0.5 * width / g.max_width;
        Some(GraspCandidate {
            t_c_tcp: Pose::from_parts(centre.into(), *rotation),
            width,
            score: side_score * fill * narrow * (1.0 - across),
            origin: GraspOrigin::Antipodal,
        })
    }

    /// Whether any point (TCP-frame coordinates before centring by `shift` along y) lies inside
    /// a finger at opening `width` or the palm: parry's point-in-cuboid test on each box.
    fn collides(&self, local: &[Point3<f64>], shift: f64, width: f64) -> bool {
        self.gripper.collision_boxes(width).iter().any(|b| {
            let cuboid = b.cuboid();
            let centre = b.t_tcp_box.translation.vector + Vector3::new(0.0, shift, 0.0);
            local
                .iter()
                .any(|p| cuboid.contains_local_point(&(p - centre)))
        })
    }

    /// Whether a finger or the palm, the TCP at `centre` turned by `rotation`, reaches more than
    /// [`SUPPORT_TOLERANCE`] through the support plane. The gripper arrives fully open, so the
    /// fingers stand at their widest.
    fn passes_through(
        &self,
        plane: &SupportPlane,
        centre: &Point3<f64>,
        rotation: &UnitQuaternion<f64>,
    ) -> bool {
        let t_c_tcp = Pose::from_parts(centre.coords.into(), *rotation);
        self.gripper
            .collision_boxes(self.gripper.max_width)
            .iter()
            .any(|b| plane.penetration(&t_c_tcp, b) > SUPPORT_TOLERANCE)
    }

    fn candidates_at(
        &self,
        cloud: &SceneCloud,
        support: Option<&SupportPlane>,
        seed: usize,
    ) -> Vec<GraspCandidate> {
        let Some(normal) = cloud.normals[seed] else {
            return Vec::new();
        };
        let p = cloud.points[seed];
        let approach = -normal;
        let Some(along) = self.principal_direction(cloud, &p, &approach) else {
            return Vec::new();
        };
        let deepest = self.params.depths.iter().cloned().fold(0.0, f64::max);
        let near = cloud.within(&p, self.reach() + deepest);
        let near_on_support: Vec<bool> = near
            .iter()
            .map(|&i| support.is_some_and(|plane| plane.holds(&cloud.points[i])))
            .collect();
        let base_closing = approach.cross(&along);
        let axis = Unit::new_normalize(approach);
        let mut out = Vec::new();
        for r in 0..self.params.rolls.max(1) {
            let roll = std::f64::consts::PI * r as f64 / self.params.rolls.max(1) as f64;
            let closing = Rotation3::from_axis_angle(&axis, roll) * base_closing;
            let x = closing.cross(&approach);
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                Matrix3::from_columns(&[x, closing, approach]),
            ));
            let inverse = rotation.inverse();
            let local: Vec<Point3<f64>> = near
                .iter()
                .map(|&i| Point3::from(inverse * (cloud.points[i] - p)))
                .collect();
            for depth in self.params.depths {
                if let Some(c) = self.evaluate(
                    cloud,
                    support,
                    &near,
                    &near_on_support,
                    &local,
                    &p,
                    &rotation,
                    depth,
                ) {
                    out.push(c);
                }
            }
        }
        out
    }
}

/// Whether a TCP-frame point lies in an axis-aligned TCP box (all gripper boxes are).
fn inside(b: &TcpBox, p: &Point3<f64>) -> bool {
    let c = b.t_tcp_box.translation.vector;
    let h = b.half_extents;
    (p.x - c.x).abs() <= h.x && (p.y - c.y).abs() <= h.y && (p.z - c.z).abs() <= h.z
}

/// The unit direction of largest spread of `points`.
fn principal_axis(points: &[Point3<f64>]) -> Option<Vector3<f64>> {
    let (_, eig) = scatter(points)?;
    let k = eig.eigenvalues.imax();
    Some(eig.eigenvectors.column(k).into_owned())
}

/// Keeps the best of candidates closer than 1 cm and 0.3 rad to each other.
fn suppress_duplicates(mut all: Vec<GraspCandidate>, max: usize) -> Vec<GraspCandidate> {
    all.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<GraspCandidate> = Vec::new();
    for c in all {
        let duplicate = kept.iter().any(|k| {
            (k.t_c_tcp.translation.vector - c.t_c_tcp.translation.vector).norm() < 0.01
                && k.t_c_tcp.rotation.angle_to(&c.t_c_tcp.rotation) < 0.3
        });
        if !duplicate {
            kept.push(c);
        }
        if kept.len() >= max {
            break;
        }
    }
    kept
}

impl GraspSource for AntipodalSampler {
    fn name(&self) -> &str {
        "antipodal"
    }

    fn propose(
        &self,
        cloud: &SceneCloud,
        focus: Option<&Point3<f64>>,
    ) -> Result<Vec<GraspCandidate>, GraspSourceError> {
        let support = cloud.support();
        // Seeds on the support never give a grasp.
        let with_normal = (0..cloud.len()).filter(|&i| {
            cloud.normals[i].is_some()
                && !support.is_some_and(|plane| plane.holds(&cloud.points[i]))
        });
        let distance = |i: usize| focus.map_or(0.0, |f| (cloud.points[i] - f).norm());
        let mut far: Vec<usize> = with_normal
            .filter(|&i| distance(i) <= self.params.focus_radius)
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.params.seed);
        far.shuffle(&mut rng);
        // Half the seeds come from close to the focus, where the caller wants to grasp.
        let (mut near, far): (Vec<usize>, Vec<usize>) = far
            .into_iter()
            .partition(|&i| focus.is_some() && distance(i) <= self.params.focus_radius / 4.0);
        near.truncate(self.params.seeds / 2);
        let rest = self.params.seeds - near.len();
        let seeds: Vec<usize> = near.into_iter().chain(far.into_iter().take(rest)).collect();
        let all: Vec<GraspCandidate> = seeds
            .iter()
            .flat_map(|&s| self.candidates_at(cloud, support.as_ref(), s))
            .collect();
        Ok(suppress_duplicates(all, self.params.max_candidates))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera-frame cloud of a horizontal bar (square 1.2 cm section, 15 cm long, along camera
    /// x) 0.5 m ahead, seen from the front and from above (camera y is down), in front of a wall
    /// 3 cm behind it.
    fn bar_scene() -> SceneCloud {
        let (mut points, mut normals) = (Vec::new(), Vec::new());
        let t = 0.012;
        let step = 0.002;
        let mut x = -0.075;
        while x <= 0.075 {
            let mut s = -t / 2.0;
            while s <= t / 2.0 {
                // Front face (normal −z, towards the camera), top face (normal −y, up).
                points.push(Point3::new(x, s, 0.5 - t / 2.0));
                normals.push(Some(Vector3::new(0.0, 0.0, -1.0)));
                points.push(Point3::new(x, -t / 2.0, 0.5 + s));
                normals.push(Some(Vector3::new(0.0, -1.0, 0.0)));
                s += step;
            }
            x += step;
        }
        // The wall behind, with a shadow gap where the bar hides it.
        let mut x: f64 = -0.15;
        while x <= 0.15 {
            let mut y: f64 = -0.15;
            while y <= 0.15 {
                if !(x.abs() < 0.076 && y.abs() < 0.008) {
                    points.push(Point3::new(x, y, 0.5 + 0.03));
                    normals.push(Some(Vector3::new(0.0, 0.0, -1.0)));
                }
                y += 0.004;
            }
            x += 0.004;
        }
        SceneCloud::from_points(points, normals)
    }

    #[test]
    fn grasps_on_a_bar_approach_its_front_and_close_across_it() {
        let sampler = AntipodalSampler::new(GripperGeometry::default(), AntipodalParams::default());
        let focus = Point3::new(0.0, 0.0, 0.5);
        let grasps = sampler.propose(&bar_scene(), Some(&focus)).unwrap();
        assert!(!grasps.is_empty(), "no grasp found on the bar");
        let best = grasps[0];
        let approach = best.t_c_tcp.rotation * Vector3::z();
        let closing = best.t_c_tcp.rotation * Vector3::y();
        assert!(approach.z > 0.9, "approach {approach}");
        assert!(closing.x.abs() < 0.3, "closing along the bar: {closing}");
        assert!(best.width < 0.04 && best.width > 0.012, "{}", best.width);
        let centre = best.t_c_tcp.translation.vector;
        assert!(
            centre.y.abs() < 0.006 && (centre.z - 0.5).abs() < 0.012,
            "{centre}"
        );
    }

    /// A camera looking straight down at a table 0.6 m away (normal −z) with a bar (1.2 cm
    /// square section, 15 cm long, along x) lying on it; the bar's top and its near side are
    /// seen.
    fn bar_on_a_table() -> SceneCloud {
        let (mut points, mut normals) = (Vec::new(), Vec::new());
        let (table, t, y0) = (0.6, 0.012, 0.05);
        let step = 0.002;
        for i in 0..=100 {
            for j in 0..=100 {
                let (x, y) = (-0.1 + step * i as f64, -0.05 + step * j as f64);
                if (y - y0).abs() > t / 2.0 || x.abs() > 0.075 {
                    points.push(Point3::new(x, y, table));
                    normals.push(Some(Vector3::new(0.0, 0.0, -1.0)));
                }
            }
        }
        for i in 0..=75 {
            let x = -0.075 + step * i as f64;
            for k in 0..=6 {
                let s = k as f64 * step;
                points.push(Point3::new(x, y0 - t / 2.0 + s, table - t));
                normals.push(Some(Vector3::new(0.0, 0.0, -1.0)));
                points.push(Point3::new(x, y0 - t / 2.0, table - t + s));
                normals.push(Some(Vector3::new(0.0, -1.0, 0.0)));
            }
        }
        SceneCloud::from_points(points, normals)
    }

    #[test]
    fn a_bar_lying_on_a_table_is_grasped_with_the_fingers_touching_the_table_not_through_it() {
        // The TCP no deeper than 3 mm below the bar's top: the open fingers' tips then reach
        // the table, so the table must be told apart from what the jaws hold.
        let params = AntipodalParams {
            depths: [0.003, 0.006, 0.009, 0.012],
            ..AntipodalParams::default()
        };
        let sampler = AntipodalSampler::new(GripperGeometry::default(), params);
        let cloud = bar_on_a_table();
        let grasps = sampler
            .propose(&cloud, Some(&Point3::new(0.0, 0.05, 0.588)))
            .unwrap();
        assert!(!grasps.is_empty(), "no grasp on the bar");
        let table = SupportPlane::fit(&cloud).expect("the table is the support");
        for g in &grasps {
            let closing = g.t_c_tcp.rotation * Vector3::y();
            assert!(closing.y.abs() > 0.9, "closing along the bar: {closing}");
            assert!(g.width < 0.04, "{}", g.width);
            for b in GripperGeometry::default().collision_boxes(0.08) {
                assert!(table.penetration(&g.t_c_tcp, &b) <= SUPPORT_TOLERANCE);
            }
        }
    }

    #[test]
    fn a_flat_wall_gives_no_grasp() {
        let (mut points, mut normals) = (Vec::new(), Vec::new());
        for i in 0..60 {
            for j in 0..60 {
                points.push(Point3::new(
                    -0.12 + 0.004 * i as f64,
                    -0.12 + 0.004 * j as f64,
                    0.6,
                ));
                normals.push(Some(Vector3::new(0.0, 0.0, -1.0)));
            }
        }
        let sampler = AntipodalSampler::new(GripperGeometry::default(), AntipodalParams::default());
        let grasps = sampler
            .propose(&SceneCloud::from_points(points, normals), None)
            .unwrap();
        assert!(grasps.is_empty(), "{} grasps on a wall", grasps.len());
    }
}
