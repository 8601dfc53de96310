//! Exactly dependent parameter groups whose combination needs more than one member's bound.
//! A four-joint arm with a prismatic joint and a fixed link between moving ones has groups of
//! three parameters that move the measured point the same way (j1's `a`, the fixed link's `d`
//! and j3's `d` all shift it along one line); the truth puts 6.1 mm on that line, more than any
//! one member's 5 mm bound. The fit must reach the optimum of the bounded problem anyway (its
//! objective no higher than the truth's on the same points, and equal to the fit that lets
//! every parameter move), pin the member that ends on its bound rather than hold it, and
//! predict held-out points at the noise floor. Before members on a bound were deferred in the
//! column selection, such a member was kept, the others held at nominal, and the fit stopped
//! about 25 % above the optimum (30 of 39 seeds of this very test), off the noise floor on
//! held-out points.

mod common;

use common::{assert_converged, link};
use dhcal_core::point_table::PointTable;
use dhcal_core::robot::{Convention, JointKind, Robot};
use dhcal_core::{Kinematics, Observation};
use dhcal_fit::{fit, FitOptions, Status};
use dhcal_testkit::Rng;
use nalgebra::Vector3;

const SIGMA: f64 = 0.28e-3;

/// The arm, nominal or with the truth's deviations (d, theta, a, alpha per link, m and deg).
fn arm(dev: [[f64; 4]; 5]) -> Robot {
    use JointKind::*;
    let base = [
        ("j1", Revolute, [0.2, 0.0, 0.1, 90.0]),
        ("j2", Prismatic, [0.1, 90.0, 0.0, -90.0]),
        ("mid", Fixed, [0.05, 10.0, 0.02, 0.0]),
        ("j3", Revolute, [0.0, 0.0, 0.3, 90.0]),
        ("j4", Revolute, [0.1, 0.0, 0.15, 0.0]),
    ];
    let links = base
        .iter()
        .zip(dev)
        .map(|((name, kind, v), e)| link(name, *kind, v[0] + e[0], v[1] + e[1], v[2] + e[2], v[3] + e[3]))
        .collect();
    Robot {
        name: "four".into(),
        convention: Convention::Dh,
        links,
        base_xyz: Vector3::zeros(),
        base_rpy: Vector3::zeros(),
        tool: Vector3::new(0.05, 0.0, 0.02),
        has_base: false,
        has_tool: true,
        extra: Default::default(),
    }
}

fn nominal() -> Robot {
    arm([[0.0; 4]; 5])
}

/// Within every bound (5 mm, 2 deg); j1.a - mid.d - j3.d = 6.15 mm.
fn truth() -> Robot {
    arm([
        [0.00183, -0.514, 0.001848, 0.0368],
        [-0.002676, -1.0913, -0.0007, -0.2197],
        [-0.002707, 0.0, 0.002995, 0.3657],
        [-0.001593, 0.9544, -0.00039, 1.1380],
        [0.002065, 0.4241, -0.000646, -0.0167],
    ])
}

/// Points spread over the joint space (revolute +-2.5 rad, the prismatic joint 0-0.3 m), their
/// positions from the truth plus Gaussian noise of SIGMA per axis.
fn sample(truth: &Robot, n: usize, rng: &mut Rng, prefix: &str) -> Vec<Observation> {
    let k = Kinematics::new(truth);
    (0..n)
        .map(|i| {
            let q = vec![
                rng.range(-2.5, 2.5),
                rng.range(0.0, 0.3),
                rng.range(-2.5, 2.5),
                rng.range(-2.5, 2.5),
            ];
            let p = k.position(&q) + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * SIGMA;
            Observation {
                id: format!("{prefix}{i:04}"),
                joints_rad: q,
                position_m: p.into(),
                sigma_m: Some(SIGMA),
                extra: Default::default(),
            }
        })
        .collect()
}

fn mean_error(robot: &Robot, pts: &[Observation]) -> f64 {
    let k = Kinematics::new(robot);
    pts.iter()
        .map(|o| (k.position(&o.joints_rad) - Vector3::from(o.position_m)).norm())
        .sum::<f64>()
        / pts.len() as f64
}

#[test]
fn a_group_beyond_one_bound_is_fitted_to_the_bounded_optimum() {
    let (nominal, truth) = (nominal(), truth());
    let mut rng = Rng(1);
    let cal = sample(&truth, 400, &mut rng, "c");
    let ver = sample(&truth, 300, &mut rng, "v");
    let table = PointTable::from_points(&cal, 4).expect("sampled points make a table");

    let held = fit(&nominal, &table, &FitOptions::default()).expect("fit");
    assert_eq!(held.status, Status::Converged, "{}", held.report.message);
    let free_all = fit(
        &nominal,
        &table,
        &FitOptions {
            hold_unidentifiable: false,
            ..FitOptions::default()
        },
    )
    .expect("fit with every parameter free");
    assert_converged(&free_all, "every parameter free");
    let e = held.report.objective_after;
    let e_truth = cal.len() as f64 * mean_error(&truth, &cal);
    let e_free = free_all.report.objective_after;
    // The truth is feasible, so the bounded optimum is at or below it; holding the null
    // directions at nominal must not cost anything the free fit gets.
    assert!(e <= e_truth, "E {e} above the truth's {e_truth}");
    assert!(
        e <= e_free * (1.0 + 1e-9),
        "E {e} above the all-free fit's {e_free}"
    );

    // The group's member on its bound is pinned there, not held at nominal.
    let pinned = &held.report.identifiability.pinned_at_bound;
    assert!(
        pinned
            .iter()
            .any(|p| ["j1.a_m", "mid.d_m", "j3.d_m"].contains(&p.as_str())),
        "pinned {pinned:?}"
    );

    let floor = 1.15 * SIGMA * (8.0 / std::f64::consts::PI).sqrt();
    let (before, after) = (mean_error(&nominal, &ver), mean_error(&held.calibrated, &ver));
    assert!(
        after <= floor,
        "held-out mean {:.4} mm above the floor {:.4} mm",
        after * 1e3,
        floor * 1e3
    );
    assert!(
        before > 5.0 * floor,
        "the nominal model is only {:.3} mm off",
        before * 1e3
    );
}
