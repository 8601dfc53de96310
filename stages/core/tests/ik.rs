//! Inverse kinematics property tests: FK(IK(x)) = x within 1 µm (the solver's tolerance is
//! 1 nm) for targets made by forward kinematics of random joint values, on the paper's 3-DOF
//! arm and on a PUMA-560 with its joint limits; a calibrated model solved from the nominal
//! model's solution; a target out of reach reported as not converged.

use std::path::Path;

use dhcal_core::ik::{IkSettings, IkSolver, IkStatus};
use dhcal_core::{Kinematics, Robot};
use dhcal_testkit::{paper_arm, Arm, Rng};
use nalgebra::Vector3;

fn fixture(name: &str) -> Robot {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    dhcal_core::artefact::read_robot(&path).unwrap()
}

/// Random joint values inside the limits (or [-π, π]).
fn random_joints(rng: &mut Rng, robot: &Robot) -> Vec<f64> {
    robot
        .links
        .iter()
        .filter(|l| l.joint != dhcal_core::JointKind::Fixed)
        .map(|l| {
            let [lo, hi] = l.limits.unwrap_or([-std::f64::consts::PI, std::f64::consts::PI]);
            rng.unit_range(lo, hi)
        })
        .collect()
}

/// Solve `n` random reachable targets; returns (worst error, converged count).
fn round_trip(robot: &Robot, n: usize, seed: u64) -> (f64, usize) {
    let solver = IkSolver::new(robot, IkSettings::default());
    let kin = Kinematics::new(robot);
    let mut rng = Rng(seed);
    let (mut worst, mut ok) = (0.0f64, 0);
    for _ in 0..n {
        let q = random_joints(&mut rng, robot);
        let x = kin.position(&q);
        let sol = solver.solve(&x, None, None);
        let err = (kin.position(&sol.joints) - x).norm();
        assert!((err - sol.error_m).abs() < 1e-15);
        for (v, l) in sol.joints.iter().zip(robot.links.iter().filter_map(|l| l.limits)) {
            assert!(*v >= l[0] && *v <= l[1], "joint value {v} outside limits {l:?}");
        }
        if sol.status == IkStatus::Converged {
            ok += 1;
            worst = worst.max(err);
        }
    }
    (worst, ok)
}

#[test]
fn paper_arm_fk_of_ik_is_identity() {
    let robot = paper_arm(Arm::Nominal);
    let (worst, ok) = round_trip(&robot, 400, 1);
    assert_eq!(ok, 400, "every reachable target converges");
    assert!(worst < 1e-6, "worst FK(IK(x)) error {worst} m");
}

#[test]
fn puma560_with_limits_fk_of_ik_is_identity() {
    let robot = fixture("puma560.robot.json");
    let (worst, ok) = round_trip(&robot, 200, 2);
    assert_eq!(ok, 200, "every reachable target converges");
    assert!(worst < 1e-6, "worst FK(IK(x)) error {worst} m");
}

#[test]
fn mdh_arm_fk_of_ik_is_identity() {
    // The PUMA-560 in Craig's modified DH form (Craig, Table 3.4) with a tool point.
    let text = r#"{"schema": "dhcal.robot/1", "name": "puma-mdh", "convention": "mdh", "links": [
      {"name": "j1", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0, "alpha_deg": 0},
      {"name": "j2", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0, "alpha_deg": -90},
      {"name": "j3", "joint": "revolute", "d_m": 0.15005, "theta_deg": 0, "a_m": 0.4318, "alpha_deg": 0},
      {"name": "j4", "joint": "revolute", "d_m": 0.4318, "theta_deg": 0, "a_m": 0.0203, "alpha_deg": -90},
      {"name": "j5", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0, "alpha_deg": 90},
      {"name": "j6", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0, "alpha_deg": -90}],
      "tool": {"xyz_m": [0.01, 0, 0.1]}}"#;
    let doc = serde_json::from_str(text).unwrap();
    let robot = Robot::from_doc(doc, "puma-mdh").unwrap();
    let (worst, ok) = round_trip(&robot, 200, 3);
    assert_eq!(ok, 200);
    assert!(worst < 1e-6);
}

#[test]
fn calibrated_model_is_solved_from_the_nominal_solution() {
    // A "calibrated" paper arm a few mm and tenths of a degree off the nominal (about the size of
    // the paper's Table 5 deviations): starting at the nominal model's solution, a handful of
    // iterations reach the target on the calibrated model, in the same branch.
    let nominal = paper_arm(Arm::Nominal);
    let mut calibrated = nominal.clone();
    calibrated.links[0].d -= 0.0005;
    calibrated.links[0].theta -= 0.6036f64.to_radians();
    calibrated.links[1].a += 0.0002;
    calibrated.links[1].alpha -= 1.025f64.to_radians();
    calibrated.links[2].alpha -= 0.526f64.to_radians();
    let nominal_ik = IkSolver::new(&nominal, IkSettings::default());
    let calibrated_ik = IkSolver::new(&calibrated, IkSettings::default());
    let mut rng = Rng(4);
    let mut steps = Vec::new();
    for _ in 0..200 {
        let q = random_joints(&mut rng, &nominal);
        let x = Kinematics::new(&nominal).position(&q);
        let qn = nominal_ik.solve(&x, None, None);
        assert_eq!(qn.status, IkStatus::Converged);
        let qc = calibrated_ik.solve_from(&x, &qn.joints);
        if qc.status != IkStatus::Converged {
            // Rarely the target sits at the edge of the calibrated workspace; the full solve
            // then decides.
            let full = calibrated_ik.solve(&x, Some(&qn.joints), Some(&qn.joints));
            assert!(full.status == IkStatus::Converged || full.error_m > 1e-9);
            continue;
        }
        assert!(qc.iterations <= 20, "{} iterations", qc.iterations);
        let step: f64 = qc
            .joints
            .iter()
            .zip(&qn.joints)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        steps.push(step);
    }
    // The joint change is mostly the size of the deviations (degrees); it grows near the arm's
    // singular configurations, where a mm of position needs a large joint motion.
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    assert!(
        steps.len() > 190 && median < 0.1,
        "median joint change {median} rad"
    );
}

#[test]
fn target_out_of_reach_is_not_converged() {
    let robot = paper_arm(Arm::Nominal);
    let solver = IkSolver::new(&robot, IkSettings::default());
    // The arm reaches at most about 0.4 + 0.3543 + 0.076 m from the base.
    let sol = solver.solve(&Vector3::new(2.0, 0.0, 0.0), None, None);
    assert_ne!(sol.status, IkStatus::Converged);
    assert!(sol.error_m > 1.0);
    // Joint limits can make a reachable point unreachable: a PUMA whose joints may each move
    // only 0..5 deg cannot reach a point 0.3 m from where q = 0 puts the tool.
    let mut puma = fixture("puma560.robot.json");
    for l in &mut puma.links {
        l.limits = Some([0.0, 5f64.to_radians()]);
    }
    let home = Kinematics::new(&puma).position(&[0.0; 6]);
    let solver = IkSolver::new(&puma, IkSettings::default());
    let sol = solver.solve(&(home + Vector3::new(0.0, 0.3, 0.0)), None, None);
    assert_ne!(sol.status, IkStatus::Converged);
    assert!(sol.joints.iter().all(|v| (0.0..=5f64.to_radians()).contains(v)));
}

/// Success rate, worst error and time per target; `cargo test --release -p dhcal-core --test ik
/// -- --ignored --nocapture` prints them.
#[test]
#[ignore]
fn ik_statistics() {
    for name in ["paper.robot.json", "puma560.robot.json"] {
        let robot = fixture(name);
        let n = 2000;
        let t = std::time::Instant::now();
        let (worst, ok) = round_trip(&robot, n, 99);
        let per = t.elapsed().as_secs_f64() / n as f64;
        eprintln!(
            "{name}: {ok}/{n} converged, worst |FK(IK(x)) - x| = {worst:.3e} m, {:.1} us per target",
            per * 1e6
        );
    }
}
