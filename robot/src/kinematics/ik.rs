//! Damped-least-squares inverse kinematics with joint limits.
//!
//! Each iteration solves `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` for the pose error `e` (position, then
//! rotation vector, base frame), scales the step so no joint moves more than
//! `max_joint_step`, and projects back into the joint limits. Optional random restarts (seeded)
//! cover the targets that the first seed cannot reach without crossing a limit.

use nalgebra::{DMatrix, DVector, Vector6};
use rand::Rng;
use zm_core::pose::Pose;

use super::arm::ArmModel;

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    pub max_iterations: usize,
    /// Converged when the TCP is within this distance (m) …
    pub position_tolerance: f64,
    /// … and this angle (rad) of the target.
    pub rotation_tolerance: f64,
    /// λ of the damped least squares.
    pub damping: f64,
    /// The largest joint change in one iteration (rad).
    pub max_joint_step: f64,
    /// Extra attempts from random configurations when the seed does not converge.
    pub restarts: usize,
    /// Solutions stay this far inside the joint limits (radians).
    pub limit_margin: f64,
    /// Gain of the null-space pull towards mid-range (redundant arms only; 0 turns it off).
    pub centering: f64,
}

impl IkOptions {
    /// For reaching an arbitrary target: restarts allowed.
    pub fn global() -> Self {
        Self {
            max_iterations: 400,
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            damping: 0.05,
            max_joint_step: 0.3,
            restarts: 30,
            limit_margin: 0.02,
            centering: 0.05,
        }
    }

    /// For tracking a small motion from the current configuration: no restarts, so the
    /// solution stays on the current branch and never jumps, and only a gentle pull towards
    /// mid-range, so the redundant joints drift slowly instead of swinging in one step.
    pub fn tracking() -> Self {
        Self {
            restarts: 0,
            max_iterations: 150,
            centering: 0.002,
            ..Self::global()
        }
    }
}

impl Default for IkOptions {
    fn default() -> Self {
        Self::global()
    }
}

/// A converged solution.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    pub q: Vec<f64>,
    pub position_error: f64,
    pub rotation_error: f64,
    pub iterations: usize,
    /// 0 when the seed converged, k for the k-th random restart.
    pub attempt: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error(
        "IK did not converge: best error {position_error:.4} m, {rotation_error:.4} rad after {attempts} attempt(s)"
    )]
    NotConverged {
        position_error: f64,
        rotation_error: f64,
        attempts: usize,
        /// The best configuration found (within the limits).
        best_q: Vec<f64>,
    },
    #[error("IK target or seed is not finite")]
    NonFinite,
    #[error("IK seed has {got} values for a {expected}-joint arm")]
    WrongSeedLength { expected: usize, got: usize },
}

fn pose_error(current: &Pose, target: &Pose) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

struct Attempt {
    q: Vec<f64>,
    position_error: f64,
    rotation_error: f64,
    iterations: usize,
}

impl Attempt {
    fn converged(&self, options: &IkOptions) -> bool {
        self.position_error <= options.position_tolerance
            && self.rotation_error <= options.rotation_tolerance
    }

    /// A scalar for comparing failed attempts (1 rad weighs like 0.1 m).
    fn badness(&self) -> f64 {
        self.position_error + 0.1 * self.rotation_error
    }
}

impl ArmModel {
    /// Solves for a configuration putting the TCP at `target` (base frame), starting from
    /// `seed`. `rng` draws the restarts.
    pub fn inverse<R: Rng + ?Sized>(
        &self,
        target: &Pose,
        seed: &[f64],
        options: &IkOptions,
        rng: &mut R,
    ) -> Result<IkSolution, IkError> {
        if seed.len() != self.dof() {
            return Err(IkError::WrongSeedLength {
                expected: self.dof(),
                got: seed.len(),
            });
        }
        let finite_target = target.translation.vector.iter().all(|v| v.is_finite())
            && target.rotation.coords.iter().all(|v| v.is_finite());
        if !finite_target || !seed.iter().all(|v| v.is_finite()) {
            return Err(IkError::NonFinite);
        }
        let mut best: Option<Attempt> = None;
        for attempt in 0..=options.restarts {
            let start: Vec<f64> = if attempt == 0 {
                let mut q = seed.to_vec();
                self.clamp(&mut q);
                q
            } else {
                self.joints
                    .iter()
                    .map(|j| rng.random_range(j.lower..=j.upper))
                    .collect()
            };
            let result = self.descend(target, start, options);
            if result.converged(options) {
                return Ok(IkSolution {
                    q: result.q,
                    position_error: result.position_error,
                    rotation_error: result.rotation_error,
                    iterations: result.iterations,
                    attempt,
                });
            }
            if best.as_ref().is_none_or(|b| result.badness() < b.badness()) {
                best = Some(result);
            }
        }
        let best = best.unwrap_or(Attempt {
            q: seed.to_vec(),
            position_error: f64::INFINITY,
            rotation_error: f64::INFINITY,
            iterations: 0,
        });
        Err(IkError::NotConverged {
            position_error: best.position_error,
            rotation_error: best.rotation_error,
            attempts: options.restarts + 1,
            best_q: best.q,
        })
    }

    fn descend(&self, target: &Pose, mut q: Vec<f64>, options: &IkOptions) -> Attempt {
        let n = self.dof();
        let lambda2 = options.damping * options.damping;
        let mut iterations = 0;
        loop {
            let fk = self.forward(&q);
            let e = pose_error(&fk.t_base_tcp, target);
            let position_error = e.fixed_rows::<3>(0).norm();
            let rotation_error = e.fixed_rows::<3>(3).norm();
            let done = position_error <= options.position_tolerance
                && rotation_error <= options.rotation_tolerance;
            if done || iterations >= options.max_iterations {
                return Attempt {
                    q,
                    position_error,
                    rotation_error,
                    iterations,
                };
            }
            let j = fk.jacobian();
            let jjt = &j * j.transpose() + DMatrix::identity(6, 6) * lambda2;
            let e = DVector::from_column_slice(e.as_slice());
            let Some(y) = jjt.cholesky().map(|c| c.solve(&e)) else {
                return Attempt {
                    q,
                    position_error,
                    rotation_error,
                    iterations,
                };
            };
            let mut dq = j.transpose() * y;
            if options.centering > 0.0 && n > 6 {
                dq += self.centering_step(&j, &q, options.centering);
            }
            let largest = dq.amax();
            if largest > options.max_joint_step {
                dq *= options.max_joint_step / largest;
            }
            for (i, joint) in self.joints.iter().enumerate() {
                let m = options.limit_margin.min(0.25 * (joint.upper - joint.lower));
                q[i] = (q[i] + dq[i]).clamp(joint.lower + m, joint.upper - m);
            }
            iterations += 1;
        }
    }

    /// A joint motion that leaves the TCP still (projected exactly on the Jacobian's null space,
    /// so it cannot fight convergence) and pulls each joint towards the middle of its range,
    /// harder near the limits.
    fn centering_step(&self, j: &DMatrix<f64>, q: &[f64], gain: f64) -> DVector<f64> {
        let n = self.dof();
        let mut step = DVector::from_iterator(
            n,
            self.joints.iter().zip(q).map(|(joint, v)| {
                let mid = 0.5 * (joint.lower + joint.upper);
                let half = 0.5 * (joint.upper - joint.lower);
                let x = (v - mid) / half;
                -gain * x * x * x.signum() * half
            }),
        );
        let svd = j.clone().svd(false, true);
        let (Some(v_t), largest) = (svd.v_t, svd.singular_values.max()) else {
            return DVector::zeros(n);
        };
        for (k, sigma) in svd.singular_values.iter().enumerate() {
            if *sigma > 1e-9 * largest.max(1e-12) {
                let row = v_t.row(k).transpose();
                let along = row.dot(&step);
                step -= row * along;
            }
        }
        step
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn solves_a_target_near_home_from_home() {
        let arm = ArmModel::franka_panda();
        let mut q = arm.home.clone();
        q[0] += 0.2;
        q[3] += 0.1;
        let target = arm.tcp_pose(&q);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let sol = arm
            .inverse(&target, &arm.home, &IkOptions::tracking(), &mut rng)
            .expect("a nearby target converges");
        let reached = arm.tcp_pose(&sol.q);
        assert!((reached.translation.vector - target.translation.vector).norm() < 1e-4);
        assert!(arm.within_limits(&sol.q));
    }

    #[test]
    fn an_unreachable_target_is_an_error_with_the_best_effort() {
        let arm = ArmModel::widowx_250s();
        let target = Pose::translation(3.0, 0.0, 0.3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let err = arm
            .inverse(&target, &arm.home, &IkOptions::tracking(), &mut rng)
            .unwrap_err();
        match err {
            IkError::NotConverged {
                position_error,
                best_q,
                ..
            } => {
                assert!(position_error > 2.0);
                assert!(arm.within_limits(&best_q));
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn non_finite_targets_are_refused() {
        let arm = ArmModel::franka_panda();
        let target = Pose::translation(f64::NAN, 0.0, 0.3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            arm.inverse(&target, &arm.home, &IkOptions::tracking(), &mut rng),
            Err(IkError::NonFinite)
        );
    }
}
