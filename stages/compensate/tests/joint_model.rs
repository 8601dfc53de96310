//! Compensating the joint model, with known truth: the "real" arm is the demo's truth geometry
//! (`pipelines/demo/truth.robot.json`) with gear play (3/8/8 mrad) and, in a second variant,
//! link masses and a compliance of 2e-4 rad/(N m). Targets commanded through `dhcal-compensate`
//! with the true model (joint model included) are executed on an independent model of the arm's
//! physics — the play operator `link = clamp(prev, motor - b/2, motor + b/2)` and three
//! fixed-point compliance iterations, as `dhcal-simulate` drives its truth arm — and must land
//! on the targets; commanded with the geometry alone they miss by the play (millimetres). With
//! compliance, the arm is also driven with one compliance step (the torque at the
//! backlash-corrected angles: exactly the dhcal joint model, which compensation inverts to
//! 1e-9 m) and with three (the simulator's physics: a few microns left, the model's own
//! second-order approximation `c^2 tau dtau/dq`, far below the 0.28 mm mocap noise). A model
//! without play or compliance gives the setpoints it always gave.

mod common;

use std::path::Path;

use dhcal_compensate::{pre_target_overshoot, Compensator};
use dhcal_core::artefact::{read_robot, Provenance};
use dhcal_core::ik::IkSettings;
use dhcal_core::setpoints::{SetpointsDoc, TargetsDoc};
use dhcal_core::{Kinematics, Robot};
use nalgebra::Vector3;

const PLAY: [f64; 3] = [0.003, 0.008, 0.008];
const COMPLIANCE: f64 = 2e-4;

fn geometry() -> Robot {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/demo");
    read_robot(&root.join("truth.robot.json")).unwrap()
}

/// The demo truth with gear play, and with masses and compliance when `compliant`.
fn truth(compliant: bool) -> Robot {
    let mut r = geometry();
    for (l, b) in r.links.iter_mut().zip(PLAY) {
        l.backlash = Some(b);
    }
    if compliant {
        // Shoulder housing at joint 2's axis, upper arm (a = 0.4 m along x_2, frame 2 at its
        // far end) centred mid-link, forearm (0.3545 m along z_3) centred mid-link, 1 kg at the
        // tool point.
        let masses: [(f64, [f64; 3]); 4] = [
            (3.0, [0.0, 0.0, 0.0]),
            (4.0, [-0.2, 0.0, 0.0]),
            (2.5, [0.0, 0.0, 0.177]),
            (1.0, [0.0, 0.0, 0.0]),
        ];
        for (l, (m, c)) in r.links.iter_mut().zip(masses) {
            l.mass = Some(m);
            l.com = Some(Vector3::from(c));
        }
        for l in r.links.iter_mut().take(3) {
            l.compliance = Some(COMPLIANCE);
        }
    }
    r
}

/// The arm's physics, independent of the model code: motors on the commands, links through the
/// play, then sagging under gravity (three fixed-point iterations, torque at the link angles).
struct RealArm {
    kin: Kinematics,
    play: Vec<f64>,
    compliance: Vec<f64>,
    rigid: Option<Vec<f64>>,
    /// Fixed-point iterations of the sag (1: the torque at the play-corrected angles only).
    sag_steps: usize,
}

impl RealArm {
    fn new(truth: &Robot, sag_steps: usize) -> Self {
        RealArm {
            kin: Kinematics::new(truth),
            play: truth
                .links
                .iter()
                .take(3)
                .map(|l| l.backlash.unwrap_or(0.0))
                .collect(),
            compliance: truth
                .links
                .iter()
                .take(3)
                .map(|l| l.compliance.unwrap_or(0.0))
                .collect(),
            rigid: None,
            sag_steps,
        }
    }

    /// The tool point with the motors at `motor` (reached by a monotonic move from the last).
    fn drive(&mut self, motor: &[f64]) -> Vector3<f64> {
        let rigid: Vec<f64> = match &self.rigid {
            None => motor.to_vec(),
            Some(prev) => (0..3)
                .map(|j| prev[j].clamp(motor[j] - self.play[j] / 2.0, motor[j] + self.play[j] / 2.0))
                .collect(),
        };
        let mut link = rigid.clone();
        for _ in 0..self.sag_steps {
            let tau = self.kin.gravity_torques(&link);
            link = (0..3).map(|j| rigid[j] + self.compliance[j] * tau[j]).collect();
        }
        self.rigid = Some(rigid);
        self.kin.position(&link)
    }
}

/// The demo's closed-loop poses and verification targets.
fn point_targets() -> TargetsDoc {
    let points = [
        [0.355, -0.275, 0.10],
        [0.295, -0.215, 0.16],
        [0.415, -0.215, 0.16],
        [0.415, -0.335, 0.04],
        [0.295, -0.335, 0.04],
        [0.355, -0.275, 0.05],
        [0.355, -0.135, 0.05],
        [0.495, -0.275, 0.05],
        [0.355, -0.415, 0.05],
        [0.215, -0.275, 0.05],
        [0.355, -0.275, 0.15],
    ];
    serde_json::from_value(serde_json::json!({
        "schema": "dhcal.targets/1",
        "points": points.iter().enumerate().map(|(k, p)| serde_json::json!({
            "id": format!("P{}", k + 1), "position_m": p
        })).collect::<Vec<_>>(),
        "reference_joints_rad": [-0.65, -0.8, -0.3]
    }))
    .unwrap()
}

/// The demo's closed-loop circle, seeded as the demo seeds it.
fn circle_targets() -> TargetsDoc {
    common::circle_targets(Some(vec![0.0, -0.25, -0.6]))
}

fn setpoints(model: &Robot, targets: &TargetsDoc) -> SetpointsDoc {
    let comp = Compensator::new(model, None, None, IkSettings::default());
    comp.compensate(targets, 50.0, Provenance::new("test")).unwrap()
}

/// Straight motor moves through `via` (pre-target points, if any) to `to`, on the arm.
fn go(arm: &mut RealArm, via: Option<&[f64]>, to: &[f64]) -> Vector3<f64> {
    if let Some(v) = via {
        arm.drive(v);
    }
    arm.drive(to)
}

/// Largest tool error over two cycles through every point target (the first cycle starting
/// at rest at the last target, linked to the motors).
fn point_error(truth: &Robot, doc: &SetpointsDoc, sag_steps: usize) -> f64 {
    let mut arm = RealArm::new(truth, sag_steps);
    arm.drive(&doc.points.last().unwrap().joints_rad);
    let mut worst: f64 = 0.0;
    for _ in 0..2 {
        for p in &doc.points {
            let tip = go(&mut arm, p.pre_target_joints_rad.as_deref(), &p.joints_rad);
            worst = worst.max((tip - Vector3::from(p.target_m)).norm());
        }
    }
    worst
}

/// Largest tool error over every sample of two laps of the circle, the arm coming to its start
/// from a pose above it.
fn path_error(truth: &Robot, doc: &SetpointsDoc, sag_steps: usize) -> f64 {
    let t = &doc.trajectories[0];
    let mut arm = RealArm::new(truth, sag_steps);
    let s0 = &t.samples[0];
    arm.drive(&s0.joints_rad.iter().map(|q| q + 0.05).collect::<Vec<_>>());
    go(&mut arm, s0.pre_target_joints_rad.as_deref(), &s0.joints_rad);
    let mut worst: f64 = 0.0;
    for _ in 0..2 {
        for s in &t.samples {
            let tip = arm.drive(&s.joints_rad);
            worst = worst.max((tip - Vector3::from(s.target_m)).norm());
        }
    }
    worst
}

#[test]
fn compensating_the_play_puts_the_tool_on_the_point_targets() {
    let truth = truth(false);
    let doc = setpoints(&truth, &point_targets());
    let with = point_error(&truth, &doc, 3);
    let without = point_error(&truth, &setpoints(&geometry(), &point_targets()), 3);
    eprintln!("play only, points: compensated {with:.3e} m, geometry only {without:.3e} m");
    assert!(with < 1e-8, "{with}");
    assert!(without > 1e-3, "{without}");
    // Every point is approached from +1 through a pre-target max(2b, 2 mrad) below it.
    for p in &doc.points {
        assert_eq!(p.approach.as_deref(), Some(&[1, 1, 1][..]));
        let pre = p.pre_target_joints_rad.as_ref().unwrap();
        let link = p.link_joints_rad.as_ref().unwrap();
        for j in 0..3 {
            assert!((p.joints_rad[j] - link[j] - PLAY[j] / 2.0).abs() < 1e-15);
            assert!((p.joints_rad[j] - pre[j] - pre_target_overshoot(PLAY[j])).abs() < 1e-15);
        }
    }
    assert_eq!(pre_target_overshoot(0.003), 0.006);
    assert_eq!(pre_target_overshoot(0.0005), 0.002);
    assert!(doc.summary.max_joint_model_residual_rad.unwrap() < 1e-15);
}

#[test]
fn compensating_play_and_compliance_puts_the_tool_on_the_point_targets() {
    let truth = truth(true);
    let doc = setpoints(&truth, &point_targets());
    let exact = point_error(&truth, &doc, 1);
    let with = point_error(&truth, &doc, 3);
    let without = point_error(&truth, &setpoints(&geometry(), &point_targets()), 3);
    let residual = doc.summary.max_joint_model_residual_rad.unwrap();
    let sag = doc
        .points
        .iter()
        .flat_map(|p| {
            let link = p.link_joints_rad.as_ref().unwrap();
            (0..3).map(move |j| (p.joints_rad[j] - PLAY[j] / 2.0 - link[j]).abs())
        })
        .fold(0.0, f64::max);
    eprintln!(
        "play + compliance, points: compensated {exact:.3e} m (one sag step), {with:.3e} m \
         (three), geometry only {without:.3e} m, \
         largest sag compensated {sag:.3e} rad, inversion residual {residual:.1e} rad"
    );
    assert!(sag > 1e-3, "the masses should sag the arm by mrad: {sag}");
    assert!(residual < 1e-12, "{residual}");
    assert!(exact < 1e-8, "{exact}");
    assert!(with < 1e-5, "{with}");
    assert!(without > 1e-3, "{without}");
}

#[test]
fn compensating_play_and_compliance_puts_the_circle_on_its_path() {
    for compliant in [false, true] {
        let truth = truth(compliant);
        let doc = setpoints(&truth, &circle_targets());
        let exact = path_error(&truth, &doc, 1);
        let with = path_error(&truth, &doc, 3);
        let without = path_error(&truth, &setpoints(&geometry(), &circle_targets()), 3);
        eprintln!(
            "compliant {compliant}, circle: compensated {exact:.3e} m (one sag step), {with:.3e} m \
             (three), geometry only {without:.3e} m"
        );
        assert!(exact < 1e-8, "{exact}");
        assert!(with < 1e-5, "{with}");
        assert!(without > 1e-3, "{without}");
        let t = &doc.trajectories[0];
        assert!(t.samples[0].pre_target_joints_rad.is_some());
        assert!(t.samples[1..].iter().all(|s| s.pre_target_joints_rad.is_none()));
        // Some joint reverses on a circle: the approach signs change along it.
        assert!(t.samples.iter().any(|s| s.approach != t.samples[0].approach));
    }
}

#[test]
fn an_approach_flag_turns_the_side() {
    let truth = truth(false);
    let mut comp = Compensator::new(&truth, None, None, IkSettings::default());
    comp.set_approach(&[1, -1, 1]).unwrap();
    let doc = comp
        .compensate(&point_targets(), 50.0, Provenance::new("test"))
        .unwrap();
    assert!(point_error(&truth, &doc, 3) < 1e-8);
    let p = &doc.points[0];
    let pre = p.pre_target_joints_rad.as_ref().unwrap();
    assert!(pre[1] > p.joints_rad[1] && pre[0] < p.joints_rad[0]);
    assert!(comp.set_approach(&[1, 0, 1]).is_err());
    assert!(comp.set_approach(&[1, 1]).is_err());
}

#[test]
fn a_model_without_play_or_compliance_gives_the_setpoints_it_always_gave() {
    let plain = geometry();
    // Zero play and compliance, and masses without compliance, change nothing.
    let mut zeros = truth(true);
    for l in zeros.links.iter_mut() {
        l.backlash = Some(0.0);
        l.compliance = None;
    }
    for targets in [point_targets(), circle_targets()] {
        let a = serde_json::to_string(&setpoints(&plain, &targets)).unwrap();
        let b = serde_json::to_string(&setpoints(&zeros, &targets)).unwrap();
        assert!(a == b, "setpoints differ");
        for key in [
            "link_joints_rad",
            "approach",
            "pre_target",
            "max_joint_model_residual_rad",
        ] {
            assert!(!a.contains(key), "{key} in a geometric model's setpoints");
        }
    }
}

#[test]
fn a_target_at_a_joint_limit_is_approached_from_inside_the_limits() {
    let mut truth = truth(false);
    // Joint 2's lower limit just below the first target's link angle: an approach from +1 would
    // put the pre-target beyond it.
    let first = setpoints(&truth, &point_targets()).points[0]
        .link_joints_rad
        .clone()
        .unwrap();
    truth.links[1].limits = Some([first[1] - 0.001, 3.0]);
    let doc = setpoints(&truth, &point_targets());
    let p = &doc.points[0];
    assert_eq!(
        p.approach.as_deref(),
        Some(&[1, -1, 1][..]),
        "joint 2 from the other side"
    );
    let pre = p.pre_target_joints_rad.as_ref().unwrap();
    assert!(
        pre[1] >= first[1] - 0.001,
        "pre-target {} inside the limit",
        pre[1]
    );
    // The others keep the run's side, and the tool still lands on every target.
    assert!(doc.points[1..]
        .iter()
        .all(|q| q.approach.as_deref() == Some(&[1, 1, 1][..])));
    assert!(point_error(&truth, &doc, 3) < 1e-8);
}
