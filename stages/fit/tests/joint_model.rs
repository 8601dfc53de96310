//! The joint model in the fit, on synthetic data with known truth (issue 18): arms whose truth
//! has gear play and gravity compliance are measured at poses approached from both sides with
//! 0.28 mm noise, the link angles of the truth computed by the physics (the compliance's fixed
//! point iterated to convergence, not the model's single step). Freeing `*.backlash_deg` and
//! `*.compliance_deg_per_nm` beside the geometric set must recover the play and compliance
//! within their standard errors and predict held-out poses at the noise floor, where the
//! geometric fit cannot; an arm without play must get a play within its standard error of 0
//! and the geometric fit's held-out error; a joint approached from one side only, or one whose
//! gravity torque never changes, must be held and named.

mod common;

use common::assert_converged;
use dhcal_core::point_table::PointTable;
use dhcal_core::robot::{Convention, JointKind, Link, Robot};
use dhcal_core::{Kinematics, Observation};
use dhcal_fit::{fit, Fit, FitOptions};
use dhcal_testkit::{paper_arm, Arm, Rng};
use nalgebra::Vector3;

const NOISE_M: f64 = 0.28e-3;

/// How the poses are approached.
#[derive(Clone, Copy, PartialEq)]
enum Sides {
    /// Each joint from a random side.
    Both,
    /// Every joint from +.
    Plus,
}

/// The truth's link angles for encoder angles `q` approached from `s`: the play taken up, then
/// the static deflection `q = q_b + c tau(q)` iterated to its fixed point.
fn truth_links(kin: &Kinematics, truth: &Robot, q: &[f64], s: &[i8]) -> Vec<f64> {
    let movable: Vec<&Link> = truth
        .links
        .iter()
        .filter(|l| l.joint != JointKind::Fixed)
        .collect();
    let qb: Vec<f64> = q
        .iter()
        .zip(s)
        .zip(&movable)
        .map(|((q, s), l)| q - f64::from(*s) * l.backlash.unwrap_or(0.0) / 2.0)
        .collect();
    let mut ql = qb.clone();
    for _ in 0..30 {
        let tau = kin.gravity_torques(&ql);
        ql = qb
            .iter()
            .zip(&tau)
            .zip(&movable)
            .map(|((b, t), l)| b + l.compliance.unwrap_or(0.0) * t)
            .collect();
    }
    ql
}

/// `n` poses of `truth` in the joint box `boxes`, measured with noise.
fn sample(
    truth: &Robot,
    boxes: &[[f64; 2]],
    n: usize,
    sides: Sides,
    rng: &mut Rng,
    tag: &str,
) -> Vec<Observation> {
    let kin = Kinematics::new(truth);
    (0..n)
        .map(|i| {
            let q: Vec<f64> = boxes.iter().map(|[lo, hi]| rng.range(*lo, *hi)).collect();
            let s: Vec<i8> = boxes
                .iter()
                .map(|_| match sides {
                    Sides::Both => {
                        if rng.uniform() < 0.5 {
                            -1
                        } else {
                            1
                        }
                    }
                    Sides::Plus => 1,
                })
                .collect();
            let p = kin.position(&truth_links(&kin, truth, &q, &s))
                + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * NOISE_M;
            let mut extra = std::collections::BTreeMap::new();
            extra.insert("approach".to_string(), serde_json::json!(s));
            Observation {
                id: format!("{tag}{i}"),
                joints_rad: q,
                position_m: p.into(),
                sigma_m: None,
                extra,
            }
        })
        .collect()
}

fn table(points: &[Observation]) -> PointTable {
    PointTable::from_points(points, points[0].joints_rad.len()).expect("a table")
}

/// Mean distance (mm) between `model`'s prediction of each point (at its approach) and its
/// measured position.
fn held_out_mm(model: &Robot, points: &[Observation]) -> f64 {
    let k = Kinematics::new(model);
    points
        .iter()
        .map(|p| {
            (k.position_measured(&p.joints_rad, p.approach().as_deref()) - Vector3::from(p.position_m)).norm()
        })
        .sum::<f64>()
        / points.len() as f64
        * 1e3
}

fn run(nominal: &Robot, points: &[Observation], free: &[&str]) -> Fit<'static> {
    let table = Box::leak(Box::new(table(points)));
    let opts = FitOptions {
        free: free.iter().map(|s| s.to_string()).collect(),
        ..FitOptions::default()
    };
    let f = fit(nominal, table, &opts).expect("a fit");
    assert_converged(&f, &format!("{free:?}"));
    f
}

fn param<'a>(f: &'a Fit, name: &str) -> &'a dhcal_fit::fit_report::ParamReport {
    f.report
        .parameters
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("{name} is not in the report: {:?}", f.report.parameters))
}

/// The paper's arm with masses (link 2 3 kg at mid-link, link 3 and the tool 1.5 kg).
fn with_masses(mut r: Robot) -> Robot {
    let set = |l: &mut Link, m: f64, c: [f64; 3]| {
        l.mass = Some(m);
        l.com = Some(Vector3::from(c));
    };
    set(&mut r.links[1], 3.0, [-0.2, 0.0, 0.0]);
    set(&mut r.links[2], 0.8, [0.0, 0.0, 0.05]);
    set(&mut r.links[3], 1.5, [0.0, 0.0, 0.0]);
    r
}

const PAPER_BOX: [[f64; 2]; 3] = [[-1.0, 1.0], [-1.3, 0.1], [-1.0, 0.9]];
const NONGEOM: [&str; 2] = ["*.backlash_deg", "*.compliance_deg_per_nm"];

#[test]
fn play_and_compliance_of_the_paper_arm_are_recovered_and_predict_at_the_noise_floor() {
    let nominal = with_masses(paper_arm(Arm::Nominal));
    let mut truth = with_masses(paper_arm(Arm::Truth));
    let play = [0.003, 0.008, 0.008];
    let compliance = [0.0, 3e-4, 5e-4];
    for (k, l) in truth.links.iter_mut().take(3).enumerate() {
        l.backlash = Some(play[k]);
        l.compliance = Some(compliance[k]);
    }
    let mut rng = Rng(20261218);
    let cal = sample(&truth, &PAPER_BOX, 300, Sides::Both, &mut rng, "c");
    let held = sample(&truth, &PAPER_BOX, 300, Sides::Both, &mut rng, "h");
    let floor = held_out_mm(&truth, &held);
    let geometric = run(&nominal, &cal, &[]);
    let joint = run(&nominal, &cal, &NONGEOM);
    let (g, j) = (
        held_out_mm(&geometric.calibrated, &held),
        held_out_mm(&joint.calibrated, &held),
    );
    eprintln!("held-out mean: truth {floor:.3} mm, geometric {g:.3} mm, with the joint model {j:.3} mm");
    assert!(
        j <= 1.05 * floor,
        "joint model {j:.3} mm against the floor {floor:.3} mm"
    );
    assert!(
        g >= 2.0 * floor,
        "the geometric fit {g:.3} mm should be far above the floor {floor:.3} mm"
    );
    for (k, name) in ["j1", "j2", "j3"].iter().enumerate() {
        let b = param(&joint, &format!("{name}.backlash_deg"));
        let se = b.standard_error.expect("a standard error");
        let truth_deg = play[k].to_degrees();
        assert!(
            (b.fitted - truth_deg).abs() <= 3.0 * se,
            "{name} play {} deg +- {se} against {truth_deg}",
            b.fitted
        );
    }
    for (k, name) in ["j2", "j3"].iter().enumerate() {
        let c = param(&joint, &format!("{name}.compliance_deg_per_nm"));
        let se = c.standard_error.expect("a standard error");
        let truth_deg = compliance[k + 1].to_degrees();
        assert!(
            (c.fitted - truth_deg).abs() <= 3.0 * se,
            "{name} compliance {} deg/(N m) +- {se} against {truth_deg}",
            c.fitted
        );
    }
    // j1 turns about the vertical: gravity has no torque about it, its compliance is nothing to see.
    let j1c = joint
        .report
        .identifiability
        .held
        .iter()
        .find(|h| h.name == "j1.compliance_deg_per_nm")
        .expect("j1's compliance is held");
    assert!(j1c.reason.contains("the same at every point"), "{}", j1c.reason);
    // The calibrated model carries the fitted play, in degrees.
    let doc = joint.calibrated.to_doc();
    assert!(doc.links[1].backlash_deg.is_some_and(|b| b > 0.3 && b < 0.6));
}

#[test]
fn an_arm_without_play_gets_none_and_the_geometric_fits_accuracy() {
    let nominal = with_masses(paper_arm(Arm::Nominal));
    let truth = with_masses(paper_arm(Arm::Truth));
    let mut rng = Rng(7);
    let cal = sample(&truth, &PAPER_BOX, 300, Sides::Both, &mut rng, "c");
    let held = sample(&truth, &PAPER_BOX, 300, Sides::Both, &mut rng, "h");
    let geometric = run(&nominal, &cal, &[]);
    let joint = run(&nominal, &cal, &["*.backlash_deg"]);
    for name in ["j1", "j2", "j3"] {
        let b = param(&joint, &format!("{name}.backlash_deg"));
        // At 0 (its lower bound) or within two standard errors of it.
        let se = b.standard_error.unwrap_or(0.0);
        assert!(
            b.fitted <= 2.0 * se.max(1e-9),
            "{name} play {} deg +- {se}",
            b.fitted
        );
        assert!(!b.at_bound, "{name}: at 0 a play is absent, not on its bound");
    }
    let (g, j) = (
        held_out_mm(&geometric.calibrated, &held),
        held_out_mm(&joint.calibrated, &held),
    );
    eprintln!("no play: held-out geometric {g:.4} mm, with play free {j:.4} mm");
    assert!(
        (j - g).abs() <= 0.03 * g,
        "with play free {j:.4} mm against geometric {g:.4} mm"
    );
}

#[test]
fn a_joint_approached_from_one_side_has_its_play_held_by_name() {
    let nominal = with_masses(paper_arm(Arm::Nominal));
    let mut truth = with_masses(paper_arm(Arm::Truth));
    truth.links[1].backlash = Some(0.008);
    let mut rng = Rng(11);
    let cal = sample(&truth, &PAPER_BOX, 120, Sides::Plus, &mut rng, "c");
    let f = run(&nominal, &cal, &["*.backlash_deg"]);
    for name in ["j1", "j2", "j3"] {
        let h = f
            .report
            .identifiability
            .held
            .iter()
            .find(|h| h.name == format!("{name}.backlash_deg"))
            .unwrap_or_else(|| panic!("{name}'s play is held"));
        assert!(
            h.reason.contains("from the same side") && h.reason.contains(&format!("{name}.theta_deg")),
            "{}",
            h.reason
        );
    }
    assert!(f.calibrated.links.iter().all(|l| l.backlash.is_none()));
}

/// A Puma 560-like 6-DOF arm in modified DH with plausible link masses.
fn puma(truth: bool) -> Robot {
    let l = |name: &str, d: f64, th: f64, a: f64, al: f64, m: Option<(f64, [f64; 3])>| Link {
        name: name.into(),
        joint: JointKind::Revolute,
        d,
        theta: th.to_radians(),
        a,
        alpha: al.to_radians(),
        limits: None,
        mass: m.map(|m| m.0),
        com: m.map(|m| Vector3::from(m.1)),
        backlash: None,
        compliance: None,
        extra: Default::default(),
    };
    let e = if truth { 1.0 } else { 0.0 };
    let links = vec![
        l("j1", 0.0, 0.0, 0.0, 0.0, None),
        l(
            "j2",
            0.0 + 4e-4 * e,
            0.0,
            0.0,
            -90.0 + 0.1 * e,
            Some((17.4, [0.068, 0.006, -0.016])),
        ),
        l(
            "j3",
            0.15 - 3e-4 * e,
            0.2 * e,
            0.4318 + 5e-4 * e,
            0.0,
            Some((4.8, [0.0, -0.07, 0.014])),
        ),
        l(
            "j4",
            0.4318 + 2e-4 * e,
            0.0,
            0.0203,
            -90.0 - 0.05 * e,
            Some((0.8, [0.0, 0.0, -0.019])),
        ),
        l("j5", 0.0, -0.1 * e, 0.0, 90.0, Some((0.34, [0.0, 0.0, 0.0]))),
        l(
            "j6",
            0.0,
            0.0,
            0.0,
            -90.0 + 0.08 * e,
            Some((1.5, [0.0, 0.0, 0.06])),
        ),
    ];
    let mut r = Robot {
        name: "puma560-mdh".into(),
        convention: Convention::Mdh,
        links,
        base_xyz: Vector3::zeros(),
        base_rpy: Vector3::zeros(),
        tool: Vector3::new(0.0, 0.0, 0.12 + 4e-4 * e),
        has_base: false,
        has_tool: true,
        extra: Default::default(),
    };
    if truth {
        let play = [0.002, 0.003, 0.003, 0.004, 0.004, 0.005];
        let compliance = [0.0, 1.5e-4, 3e-4, 0.0, 0.0, 0.0];
        for (k, l) in r.links.iter_mut().enumerate() {
            l.backlash = Some(play[k]);
            l.compliance = Some(compliance[k]);
        }
    }
    r
}

#[test]
fn a_six_joint_modified_dh_arm_with_play_and_compliance_predicts_at_the_noise_floor() {
    let (nominal, truth) = (puma(false), puma(true));
    let boxes = [
        [-1.5, 1.5],
        [-2.0, -0.5],
        [-0.5, 1.0],
        [-1.5, 1.5],
        [-1.2, 1.2],
        [-2.0, 2.0],
    ];
    let mut rng = Rng(560);
    let cal = sample(&truth, &boxes, 500, Sides::Both, &mut rng, "c");
    let held = sample(&truth, &boxes, 300, Sides::Both, &mut rng, "h");
    let floor = held_out_mm(&truth, &held);
    let f = run(
        &nominal,
        &cal,
        &[
            "*.backlash_deg",
            "j2.compliance_deg_per_nm",
            "j3.compliance_deg_per_nm",
        ],
    );
    let g = run(&nominal, &cal, &[]);
    let (j, gm) = (
        held_out_mm(&f.calibrated, &held),
        held_out_mm(&g.calibrated, &held),
    );
    eprintln!("puma: held-out truth {floor:.3} mm, geometric {gm:.3} mm, with the joint model {j:.3} mm");
    assert!(j <= 1.05 * floor, "{j:.3} mm against the floor {floor:.3} mm");
    assert!(
        gm > 1.5 * floor,
        "the geometric fit {gm:.3} mm should be above the floor {floor:.3} mm"
    );
    let c3 = param(&f, "j3.compliance_deg_per_nm");
    let se = c3.standard_error.expect("a standard error");
    assert!(
        (c3.fitted - 3e-4f64.to_degrees()).abs() <= 3.0 * se,
        "{} +- {se}",
        c3.fitted
    );
}
