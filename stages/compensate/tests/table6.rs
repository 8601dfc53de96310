//! The paper's Table 6 in miniature, closed loop: the "real" arm is the calibrated model (the
//! paper's Table 5 "normal" fit). A 5 cm circle about (300, 0, 200) mm, given as 12 waypoints with
//! tangential velocities, is commanded once with the nominal model's IK (uncompensated) and once
//! with dhcal-compensate's; the executed paths (FK of the real arm) get a least-squares circle
//! each, whose centre offset and mean path error against the ideal circle show what
//! compensation removes.

mod common;

use std::path::Path;

use dhcal_compensate::Compensator;
use dhcal_core::artefact::{read_robot, Provenance};
use dhcal_core::ik::IkSettings;
use dhcal_core::iso9283::{self, Circle};
use dhcal_core::Kinematics;
use dhcal_testkit::{paper_arm, Arm};
use nalgebra::{Unit, Vector3};

#[test]
fn compensation_puts_the_executed_circle_on_the_ideal_one() {
    let fixture = |n: &str| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(n)
    };
    let real = read_robot(&fixture("calibrated.robot.json")).unwrap();
    let nominal = paper_arm(Arm::Nominal);
    let targets = common::circle_targets(None);
    let (centre, radius) = (Vector3::new(0.3, 0.0, 0.2), 0.05);
    let comp = Compensator::new(&real, Some(&nominal), None, IkSettings::default());
    let doc = comp.compensate(&targets, 20.0, Provenance::new("test")).unwrap();
    let samples = &doc.trajectories[0].samples;
    let kin = Kinematics::new(&real);
    let executed = |q: &dyn Fn(usize) -> Vec<f64>| -> Vec<Vector3<f64>> {
        (0..samples.len()).map(|i| kin.position(&q(i))).collect()
    };
    let uncompensated = executed(&|i| samples[i].nominal_joints_rad.clone().unwrap());
    let compensated = executed(&|i| samples[i].joints_rad.clone());
    let ideal = Circle {
        centre,
        radius,
        normal: Unit::new_normalize(Vector3::z()),
    };

    let before = iso9283::fit_circle(&uncompensated).unwrap();
    let after = iso9283::fit_circle(&compensated).unwrap();
    let offset_before = iso9283::centre_offset(&before.circle, &centre);
    let offset_after = iso9283::centre_offset(&after.circle, &centre);
    let error_before = iso9283::mean_path_error(&uncompensated, &ideal);
    let error_after = iso9283::mean_path_error(&compensated, &ideal);
    eprintln!(
        "centre offset {:.3} -> {:.3} mm, mean path error {:.3} ± {:.3} -> {:.4} mm, improvement {:.1} %",
        offset_before * 1e3,
        offset_after * 1e3,
        error_before.mean * 1e3,
        error_before.ci95 * 1e3,
        error_after.mean * 1e3,
        iso9283::improvement_percent(error_before.mean, error_after.mean)
    );
    // Uncompensated, the arm runs millimetres off; compensated, only the cubic's own deviation
    // from the circle (30 degree segments: well under 0.1 mm) is left.
    assert!(error_before.mean > 1e-3, "{}", error_before.mean);
    assert!(error_after.mean < 1e-4, "{}", error_after.mean);
    assert!(offset_after < 1e-4 && offset_before > 1e-3);
    assert!((after.circle.radius - radius).abs() < 1e-4);
    assert!(after.circle.normal.z > 0.999, "counter-clockwise about +z");
}
