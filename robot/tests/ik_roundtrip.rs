//! IK round trips: random reachable targets (FK of random configurations inside the limits),
//! solved from the arm's home configuration, for each shipped arm. Prints the success rate and
//! the errors.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use zm_robot::kinematics::{ArmModel, IkOptions};

struct Stats {
    successes: usize,
    trials: usize,
    max_position_error: f64,
    max_rotation_error: f64,
    mean_position_error: f64,
    first_try: usize,
}

fn round_trips(arm: &ArmModel, trials: usize, seed: u64) -> Stats {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let options = IkOptions::global();
    let (mut ok, mut first, mut max_p, mut max_r, mut sum_p) = (0, 0, 0.0f64, 0.0f64, 0.0);
    for _ in 0..trials {
        // Targets well inside the limits so the margin the solver keeps cannot exclude them.
        let q: Vec<f64> = arm
            .joints
            .iter()
            .map(|j| rng.random_range(j.lower + 0.05..j.upper - 0.05))
            .collect();
        let target = arm.tcp_pose(&q);
        if let Ok(solution) = arm.inverse(&target, &arm.home, &options, &mut rng) {
            // Check independently of the solver's own error report.
            let reached = arm.tcp_pose(&solution.q);
            let dp = (reached.translation.vector - target.translation.vector).norm();
            let dr = reached.rotation.angle_to(&target.rotation);
            assert!(
                arm.within_limits(&solution.q),
                "{}: solution outside limits",
                arm.name
            );
            assert!(dp <= options.position_tolerance * 1.0001, "{dp}");
            assert!(dr <= options.rotation_tolerance * 1.0001, "{dr}");
            ok += 1;
            first += usize::from(solution.attempt == 0);
            max_p = max_p.max(dp);
            max_r = max_r.max(dr);
            sum_p += dp;
        }
    }
    Stats {
        successes: ok,
        trials,
        max_position_error: max_p,
        max_rotation_error: max_r,
        mean_position_error: sum_p / ok.max(1) as f64,
        first_try: first,
    }
}

fn check(arm: ArmModel, seed: u64) {
    let trials = 250;
    let s = round_trips(&arm, trials, seed);
    let rate = s.successes as f64 / s.trials as f64;
    println!(
        "{}: IK success {}/{} = {:.1} % ({} from the home seed without restarts); position error mean {:.2e} m, max {:.2e} m; rotation error max {:.2e} rad",
        arm.name,
        s.successes,
        s.trials,
        100.0 * rate,
        s.first_try,
        s.mean_position_error,
        s.max_position_error,
        s.max_rotation_error
    );
    assert!(rate >= 0.97, "{}: success rate {rate}", arm.name);
}

#[test]
fn franka_ik_round_trips() {
    check(ArmModel::franka_panda(), 11);
}

#[test]
fn widowx_ik_round_trips() {
    check(ArmModel::widowx_250s(), 12);
}
