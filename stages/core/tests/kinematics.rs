//! Kinematics tests: the analytic parameter Jacobian against central finite differences for DH
//! and MDH arms of 3 to 7 joints (with base and tool), and the paper's arm against its
//! appendix Eqs. (10)-(13) multiplied out as plain 4x4 matrices; the four-lane kernel against
//! the scalar walk, bit for bit.

use dhcal_core::robot::{Convention, JointKind, Link, Robot};
use dhcal_core::{Kinematics, ParamId, PointJacobian};
use dhcal_testkit::{paper_arm, Arm, Rng};
use nalgebra::{Matrix4, Vector3};

mod common;

fn random_robot(rng: &mut Rng, n: usize, convention: Convention) -> Robot {
    let mut links = Vec::new();
    for i in 0..n {
        let joint = match i % 5 {
            3 => JointKind::Prismatic,
            _ => JointKind::Revolute,
        };
        links.push(Link {
            name: format!("j{}", i + 1),
            joint,
            d: rng.unit_range(-0.3, 0.3),
            theta: rng.unit_range(-3.0, 3.0),
            a: rng.unit_range(-0.4, 0.4),
            alpha: rng.unit_range(-3.0, 3.0),
            limits: None,
            mass: None,
            com: None,
            backlash: None,
            compliance: None,
            extra: Default::default(),
        });
    }
    links.push(Link {
        name: "flange".into(),
        joint: JointKind::Fixed,
        d: 0.1,
        theta: 0.3,
        a: 0.05,
        alpha: 0.7,
        limits: None,
        mass: None,
        com: None,
        backlash: None,
        compliance: None,
        extra: Default::default(),
    });
    common::random_placed("random", convention, links)
}

#[test]
fn analytic_jacobian_matches_central_differences() {
    let mut rng = Rng(7);
    for convention in [Convention::Dh, Convention::Mdh] {
        for n in 3..=7 {
            let robot = random_robot(&mut rng, n, convention);
            let params = ParamId::all_geometric(&robot);
            for _ in 0..5 {
                let q: Vec<f64> = (0..robot.dof()).map(|_| rng.unit_range(-2.5, 2.5)).collect();
                let mut jac = PointJacobian::new(robot.links.len());
                Kinematics::new(&robot).jacobian_into(&q, &mut jac);
                assert!((jac.position - Kinematics::new(&robot).position(&q)).norm() < 1e-15);
                for p in &params {
                    let h = 1e-6;
                    let mut plus = robot.clone();
                    p.set(&mut plus, p.get(&robot) + h);
                    let mut minus = robot.clone();
                    p.set(&mut minus, p.get(&robot) - h);
                    let fd = (Kinematics::new(&plus).position(&q) - Kinematics::new(&minus).position(&q))
                        / (2.0 * h);
                    let an = jac.columns[p.index(robot.links.len())];
                    assert!(
                        (fd - an).norm() < 1e-8,
                        "{convention:?} n={n} {}: analytic {an:?} vs central difference {fd:?}",
                        p.name(&robot)
                    );
                }
            }
        }
    }
}

#[test]
fn joint_jacobian_matches_central_differences() {
    let mut rng = Rng(11);
    for convention in [Convention::Dh, Convention::Mdh] {
        for n in 3..=7 {
            let robot = random_robot(&mut rng, n, convention);
            let kin = Kinematics::new(&robot);
            for _ in 0..5 {
                let q: Vec<f64> = (0..robot.dof()).map(|_| rng.unit_range(-2.5, 2.5)).collect();
                let (p, jac) = kin.joint_jacobian(&q);
                assert!((p - kin.position(&q)).norm() < 1e-15);
                assert_eq!(jac.ncols(), robot.dof());
                for k in 0..robot.dof() {
                    let h = 1e-6;
                    let (mut plus, mut minus) = (q.clone(), q.clone());
                    plus[k] += h;
                    minus[k] -= h;
                    let fd = (kin.position(&plus) - kin.position(&minus)) / (2.0 * h);
                    let an = jac.column(k).into_owned();
                    assert!(
                        (fd - an).norm() < 1e-8,
                        "{convention:?} n={n} joint {k}: analytic {an:?} vs central difference {fd:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn link_limits_and_extra_fields_round_trip() {
    let text = r#"{"schema": "dhcal.robot/1", "name": "r", "convention": "dh", "links": [
        {"name": "j1", "joint": "revolute", "d_m": 0.1, "theta_deg": 0, "a_m": 0, "alpha_deg": 90,
         "limits_deg": [-90, 45], "encoder": {"counts_per_rev": 4096}},
        {"name": "j2", "joint": "prismatic", "d_m": 0, "theta_deg": 0, "a_m": 0.2, "alpha_deg": 0,
         "limits_m": [0, 0.3]}]}"#;
    let doc: dhcal_core::robot::RobotDoc = serde_json::from_str(text).unwrap();
    let robot = Robot::from_doc(doc.clone(), "r.json").unwrap();
    let [lo, hi] = robot.links[0].limits.unwrap();
    assert!(
        (lo + std::f64::consts::FRAC_PI_2).abs() < 1e-15 && (hi - std::f64::consts::FRAC_PI_4).abs() < 1e-15
    );
    assert_eq!(robot.links[1].limits, Some([0.0, 0.3]));
    assert_eq!(robot.links[0].extra["encoder"]["counts_per_rev"], 4096);
    let back = robot.to_doc();
    assert_eq!(back.links[0].extra, doc.links[0].extra);
    assert_eq!(back.links[1].limits_m, Some([0.0, 0.3]));
    assert!((back.links[0].limits_deg.unwrap()[0] + 90.0).abs() < 1e-12);
    // Degrees on a prismatic link, limits on a fixed one, or lower > upper are input errors.
    for bad in [
        text.replace(r#""limits_m": [0, 0.3]"#, r#""limits_deg": [0, 3]"#),
        text.replace(r#""limits_deg": [-90, 45]"#, r#""limits_deg": [45, -90]"#),
        text.replace(r#""joint": "prismatic""#, r#""joint": "fixed""#),
    ] {
        let doc: dhcal_core::robot::RobotDoc = serde_json::from_str(&bad).unwrap();
        let e = Robot::from_doc(doc, "r.json").unwrap_err();
        assert_eq!(e.exit_code(), 2, "{e}");
    }
}

/// Eq. (10) of the paper: the DH link matrix written out element by element.
fn eq10(d: f64, th: f64, l: f64, al: f64) -> Matrix4<f64> {
    let (st, ct) = th.sin_cos();
    let (sa, ca) = al.sin_cos();
    Matrix4::new(
        ct,
        -ca * st,
        sa * st,
        l * ct, //
        st,
        ca * ct,
        -sa * ct,
        l * st, //
        0.0,
        sa,
        ca,
        d, //
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

#[test]
fn paper_arm_matches_appendix_matrices() {
    let robot = paper_arm(Arm::Nominal);
    let k = Kinematics::new(&robot);
    let r90 = 90f64.to_radians();
    for q in [
        [0.0, 0.0, 0.0],
        [0.3, -0.5, 1.1],
        [-1.2, 0.7, -0.4],
        [2.0, 1.5, 0.2],
    ] {
        // Eqs. (11)-(13) and the fixed fourth link, multiplied in order.
        let a1 = eq10(0.076, q[0], 0.0, r90);
        let a2 = eq10(0.0, r90 + q[1], 0.4, 0.0);
        let a3 = eq10(-0.012, q[2], 0.0, r90);
        let a4 = eq10(0.3543, 0.0, 0.0, r90);
        let t = a1 * a2 * a3 * a4;
        let m = k.transform(&q);
        assert!((t - m).abs().max() < 1e-14, "q={q:?}\n{t}\n{m}");
        // Eq. (11) itself, as printed: cos t1, 0, sin t1, 0 / sin t1, 0, -cos t1, 0 / 0 1 0 0.076.
        let (s1, c1) = q[0].sin_cos();
        let printed = Matrix4::new(
            c1, 0.0, s1, 0.0, s1, 0.0, -c1, 0.0, 0.0, 1.0, 0.0, 0.076, 0.0, 0.0, 0.0, 1.0,
        );
        assert!((a1 - printed).abs().max() < 1e-15);
    }
    // q = 0 by hand: frame 1 sits 0.076 up with z1 = -y0; link 2 (theta 90) puts x2 = z0 and
    // lifts 0.4; d3 = -0.012 runs along z2 = -y0, so +0.012 in y; z3 = x0 carries the 0.3543.
    let p = k.position(&[0.0, 0.0, 0.0]);
    assert!((p - Vector3::new(0.3543, 0.012, 0.476)).norm() < 1e-12, "{p:?}");
}

#[test]
fn base_rpy_is_rz_ry_rx() {
    let mut robot = random_robot(&mut Rng(3), 3, Convention::Dh);
    robot.base_rpy = Vector3::new(0.3, 0.0, 0.0);
    let r = robot.base_rotation();
    assert!((r * Vector3::y() - Vector3::new(0.0, 0.3f64.cos(), 0.3f64.sin())).norm() < 1e-15);
    robot.base_rpy = Vector3::new(0.0, 0.0, 0.4);
    let r = robot.base_rotation();
    assert!((r * Vector3::x() - Vector3::new(0.4f64.cos(), 0.4f64.sin(), 0.0)).norm() < 1e-15);
    robot.base_rpy = Vector3::new(0.1, 0.2, 0.3);
    let rx = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 0.1);
    let ry = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), 0.2);
    let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
    assert!((robot.base_rotation() - (rz * ry * rx).matrix()).abs().max() < 1e-15);
}

/// The selected, scaled columns equal the full Jacobian's; and the four-lane kernel gives the
/// scalar walk's values bit for bit.
#[test]
fn selected_columns_equal_the_full_jacobian_scaled() {
    use dhcal_core::kinematics::{joint_trig, lane, LaneBuf, LANES};
    let mut rng = Rng(23);
    for convention in [Convention::Dh, Convention::Mdh] {
        for n in 3..=7 {
            let robot = random_robot(&mut rng, n, convention);
            let nl = robot.links.len();
            let dof = robot.dof();
            let k = Kinematics::new(&robot);
            // Every parameter, in a scrambled order, each with its own scale.
            let cols: Vec<usize> = (0..ParamId::geometric_count(nl)).rev().collect();
            let scale: Vec<f64> = cols.iter().map(|&c| 0.5 + c as f64).collect();
            let qs: Vec<f64> = (0..LANES * dof).map(|_| rng.unit_range(-2.5, 2.5)).collect();
            let trigs = joint_trig(&qs);
            let mut lanes = LaneBuf::new(nl);
            let mut lane_out = vec![[[0.0; LANES]; 3]; cols.len()];
            let lane_p = k.columns_lanes(&qs, &trigs, &cols, &scale, &mut lanes, &mut lane_out);
            let lane_pos = k.position_lanes(&qs, &trigs);
            for ln in 0..LANES {
                let (q, trig) = (&qs[ln * dof..(ln + 1) * dof], &trigs[ln * dof..(ln + 1) * dof]);
                let mut full = PointJacobian::new(nl);
                k.jacobian_into(q, &mut full);
                let mut buf = PointJacobian::new(nl);
                let mut out = vec![Vector3::zeros(); cols.len()];
                let p = k.columns_trig(q, trig, &cols, &scale, &mut buf, &mut out);
                assert!((p - full.position).norm() < 1e-12);
                for ((&c, s), got) in cols.iter().zip(&scale).zip(&out) {
                    let want = full.columns[c] * *s;
                    assert!(
                        (got - want).norm() < 1e-12 * want.norm().max(1.0),
                        "{convention:?} n={n} column {c}"
                    );
                }
                let bits = |v: Vector3<f64>| v.map(f64::to_bits);
                assert_eq!(bits(lane(&lane_p, ln)), bits(p), "{convention:?} n={n} lane {ln}");
                assert_eq!(
                    bits(lane(&lane_pos, ln)),
                    bits(p),
                    "{convention:?} n={n} lane {ln}"
                );
                for (c, (got, want)) in lane_out.iter().zip(&out).enumerate() {
                    assert_eq!(
                        bits(lane(got, ln)),
                        bits(*want),
                        "{convention:?} n={n} column {c}"
                    );
                }
            }
        }
    }
}

#[test]
fn streaming_r_factor_matches_the_stacked_jacobian() {
    // More points than one parallel chunk (2048) and not a multiple of the 64-point block, so
    // block, chunk and merge boundaries are all crossed; a 6-DOF arm with base and tool free.
    let mut rng = Rng(41);
    let robot = random_robot(&mut rng, 6, Convention::Mdh);
    let params = ParamId::all_geometric(&robot);
    let scale: Vec<f64> = (0..params.len()).map(|i| 0.01 * (1.0 + i as f64)).collect();
    let n = 2048 + 777;
    let points: Vec<dhcal_core::Observation> = (0..n)
        .map(|i| dhcal_core::Observation {
            id: format!("p{i}"),
            joints_rad: (0..robot.dof()).map(|_| rng.unit_range(-2.5, 2.5)).collect(),
            position_m: [0.0; 3],
            sigma_m: None,
            extra: Default::default(),
        })
        .collect();
    let r = dhcal_core::identifiability::scaled_jacobian(&robot, &params, &scale, &points);
    let p = params.len();
    assert_eq!(r.shape(), (p, p));
    for i in 0..p {
        for j in 0..i {
            assert_eq!(r[(i, j)], 0.0, "R is upper triangular");
        }
    }
    // The dense stacked J S.
    let k = Kinematics::new(&robot);
    let nl = robot.links.len();
    let mut jac = PointJacobian::new(nl);
    let mut j = nalgebra::DMatrix::<f64>::zeros(3 * n, p);
    for (row, o) in points.iter().enumerate() {
        k.jacobian_into(&o.joints_rad, &mut jac);
        for (c, (q, s)) in params.iter().zip(&scale).enumerate() {
            let col = jac.columns[q.index(nl)] * *s;
            for a in 0..3 {
                j[(3 * row + a, c)] = col[a];
            }
        }
    }
    // R^T R = J^T J, and the singular values agree, to rounding.
    let gram = j.tr_mul(&j);
    let rtr = r.tr_mul(&r);
    let big = gram.abs().max();
    assert!((rtr - &gram).abs().max() < 1e-12 * big);
    let mut sv_r: Vec<f64> = r.singular_values().iter().copied().collect();
    let mut sv_j: Vec<f64> = j.singular_values().iter().copied().collect();
    sv_r.sort_by(f64::total_cmp);
    sv_j.sort_by(f64::total_cmp);
    let smax = sv_j[p - 1];
    for (a, b) in sv_r.iter().zip(&sv_j) {
        assert!((a - b).abs() < 1e-12 * smax, "{a} vs {b}");
    }
    // Exact null directions stay at rounding level: the base and first-link parameters of
    // this arm include dependent ones, which must not look identifiable.
    assert!(
        sv_r[0] < 1e-10 * smax,
        "smallest singular value {:e}",
        sv_r[0] / smax
    );
}
