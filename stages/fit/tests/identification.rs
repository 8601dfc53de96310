//! Identification tests on synthetic data with known truth. The paper's arm with Table 5
//! "normal" as the truth (checked against `shared/data/paper/tables.json` when present),
//! calibrated on the cavities of a tilted board measured with 0.28 mm Vicon noise, must predict
//! the cavities of a second board pose at the noise floor, whatever the objective, while the
//! nominal model is about 13 mm off; bounds hold exactly. The other tests draw joints from
//! boxes: the identifiability analysis finds the three exact null directions of links 3-4 and
//! the weak d2/d3 direction; a 6-DOF arm with a tool offset and 7-DOF DH and modified-DH arms
//! with the base pose free calibrate to the noise floor too, with the base/first-link null
//! directions named, and so do arms with a prismatic joint (a SCARA, whose parallel axes couple
//! the z offsets, and a Stanford-type arm); the sum-norm optimum is a local minimum; cone and
//! quadratic subproblems agree; the quadratic model equals its dense definition.

mod common;

use common::{assert_converged, link};
use dhcal_core::point_table::PointTable;
use dhcal_core::robot::{Convention, JointKind, Link, Robot};
use dhcal_core::{Kinematics, Observation};
use dhcal_fit::{fit, FitOptions, Objective, Settings, Subproblem};
use dhcal_testkit::Rng;
use nalgebra::Vector3;

/// The sum-norm problem over `params` (scaled by `scale`) on `pts`, no QR columns.
fn problem_of(
    nominal: &Robot,
    pts: &[Observation],
    params: Vec<dhcal_core::ParamId>,
    scale: Vec<f64>,
) -> dhcal_fit::Problem {
    use std::sync::Arc;
    let joints: Vec<f64> = pts.iter().flat_map(|o| o.joints_rad.clone()).collect();
    dhcal_fit::Problem {
        nominal: nominal.clone(),
        params,
        scale,
        trig: Arc::new(dhcal_core::kinematics::joint_trig(&joints)),
        joints: Arc::new(joints),
        targets: Arc::new(pts.iter().map(|o| Vector3::from(o.position_m)).collect()),
        approach: None,
        dof: nominal.dof(),
        objective: Objective::SumNorm,
        delta: 0.0,
        qr: None,
    }
}

/// The points as the fit takes them.
fn table(points: &[Observation]) -> PointTable {
    PointTable::from_points(points, points[0].joints_rad.len()).expect("sampled points make a table")
}

fn robot(name: &str, convention: Convention, links: Vec<Link>, tool: Vector3<f64>) -> Robot {
    Robot {
        name: name.into(),
        convention,
        links,
        base_xyz: Vector3::zeros(),
        base_rpy: Vector3::zeros(),
        tool,
        has_base: false,
        has_tool: false,
        extra: Default::default(),
    }
}

/// Table 2 of the paper (nominal).
fn paper_nominal() -> Robot {
    use JointKind::*;
    robot(
        "paper",
        Convention::Dh,
        vec![
            link("j1", Revolute, 0.076, 0.0, 0.0, 90.0),
            link("j2", Revolute, 0.0, 90.0, 0.4, 0.0),
            link("j3", Revolute, -0.012, 0.0, 0.0, 90.0),
            link("tool", Fixed, 0.3543, 0.0, 0.0, 90.0),
        ],
        Vector3::zeros(),
    )
}

/// Table 5 "normal" of the paper (shared/data/paper/tables.json), used as the geometric truth.
fn paper_truth() -> Robot {
    use JointKind::*;
    robot(
        "truth",
        Convention::Dh,
        vec![
            link("j1", Revolute, 0.0755, -0.6036, 0.0003, 90.0783),
            link("j2", Revolute, -0.0004, 90.0704, 0.4002, -1.0250),
            link("j3", Revolute, -0.0124, -0.1320, -0.0001, 89.4740),
            link("tool", Fixed, 0.3545, 0.0, -0.0001, 90.0),
        ],
        Vector3::zeros(),
    )
}

const SIGMA: f64 = 0.28e-3;

/// `n` points at joint values drawn uniformly from `ranges` (one per joint), positions from
/// `truth` plus Gaussian noise of [`SIGMA`] per axis.
fn sample(truth: &Robot, n: usize, rng: &mut Rng, ranges: &[(f64, f64)]) -> Vec<Observation> {
    let k = Kinematics::new(truth);
    (0..n)
        .map(|i| {
            let q: Vec<f64> = ranges.iter().map(|&(a, b)| rng.range(a, b)).collect();
            let p = k.position(&q) + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * SIGMA;
            Observation {
                id: format!("p{i:04}"),
                joints_rad: q,
                position_m: p.into(),
                sigma_m: Some(SIGMA),
                extra: Default::default(),
            }
        })
        .collect()
}

/// `nominal` with every default-free parameter moved by up to 0.6 of its bound.
fn perturbed(nominal: &Robot, rng: &mut Rng) -> Robot {
    let mut truth = nominal.clone();
    for p in dhcal_fit::problem::default_free(nominal) {
        let b = dhcal_fit::problem::default_bound(p);
        p.set(&mut truth, p.get(nominal) + b * rng.range(-0.6, 0.6));
    }
    truth
}

fn mean_error_mm(robot: &Robot, pts: &[Observation]) -> f64 {
    let k = Kinematics::new(robot);
    pts.iter()
        .map(|o| (k.position(&o.joints_rad) - Vector3::from(o.position_m)).norm())
        .sum::<f64>()
        / pts.len() as f64
        * 1e3
}

fn noise_floor_mm() -> f64 {
    1.15 * SIGMA * 1e3 * (8.0 / std::f64::consts::PI).sqrt()
}

const PAPER_RANGES: [(f64, f64); 3] = [(-1.2, 0.2), (-1.4, -0.2), (0.3, 1.6)];

/// A board of `nx` x `ny` cavities `pitch_m` apart, centred on `centre` and turned by
/// `Rz(yaw) Ry(pitch) Rx(roll)` (`rpy_deg = [roll, pitch, yaw]`), as the cavity positions in the
/// base frame.
fn board(centre: Vector3<f64>, rpy_deg: [f64; 3], nx: usize, ny: usize, pitch_m: f64) -> Vec<Vector3<f64>> {
    use nalgebra::Rotation3;
    let [roll, pitch, yaw] = rpy_deg.map(f64::to_radians);
    let r = Rotation3::from_euler_angles(roll, pitch, yaw);
    let mut out = Vec::with_capacity(nx * ny);
    for i in 0..nx {
        for j in 0..ny {
            let u = (i as f64 - 0.5 * (nx - 1) as f64) * pitch_m;
            let v = (j as f64 - 0.5 * (ny - 1) as f64) * pitch_m;
            out.push(centre + r * Vector3::new(u, v, 0.0));
        }
    }
    out
}

/// The arm placed on every cavity of `cavities` as the truth model's IK finds it (each solve
/// started from the last, so the whole board is on one elbow branch), observed by a Vicon with
/// Gaussian noise of [`SIGMA`] per axis.
fn visit(truth: &Robot, cavities: &[Vector3<f64>], start: &[f64], rng: &mut Rng) -> Vec<Observation> {
    use dhcal_core::ik::{IkSettings, IkSolver, IkStatus};
    let ik = IkSolver::new(
        truth,
        IkSettings {
            tolerance_m: 1e-10,
            ..IkSettings::default()
        },
    );
    let mut q = start.to_vec();
    cavities
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let sol = ik.solve_from(c, &q);
            assert_eq!(
                sol.status,
                IkStatus::Converged,
                "cavity {i} at {c:?} out of reach"
            );
            q = sol.joints;
            let p = c + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * SIGMA;
            Observation {
                id: format!("c{i:03}"),
                joints_rad: q.clone(),
                position_m: p.into(),
                sigma_m: Some(SIGMA),
                extra: Default::default(),
            }
        })
        .collect()
}

/// The accuracy test: the paper's arm with Table 5 "normal" as the truth, calibrated on
/// the cavities of a tilted board measured with 0.28 mm Vicon noise, judged on a second board
/// pose it never saw.
#[test]
fn paper_arm_reaches_the_noise_floor_on_held_out_points() {
    // The calibration board: 20 x 16 cavities 16 mm apart (0.30 m x 0.24 m), in front of the
    // arm where the paper's table stands, rolled by 15 degrees.
    let cal_board = board(Vector3::new(0.355, -0.255, 0.03), [15.0, 0.0, 0.0], 20, 16, 0.016);
    // The verification board: 14 x 10 cavities 22 mm apart (0.29 m x 0.20 m), pitched by
    // -12 degrees and raised 9 cm, so no held-out point lies on the calibration plane.
    let held_board = board(
        Vector3::new(0.355, -0.275, 0.12),
        [0.0, -12.0, 0.0],
        14,
        10,
        0.022,
    );
    let truth = paper_truth();
    let mut rng = Rng(2024);
    let start = [-0.65, -0.8, -0.3];
    let cal = visit(&truth, &cal_board, &start, &mut rng);
    let held_out = visit(&truth, &held_board, &start, &mut rng);
    assert_eq!((cal.len(), held_out.len()), (320, 140));
    let nominal = paper_nominal();
    let before = mean_error_mm(&nominal, &held_out);
    assert!(
        before > 8.0 && before < 20.0,
        "nominal held-out error {before} mm"
    );
    let cal_table = table(&cal);
    for objective in [Objective::SumNorm, Objective::LeastSquares, Objective::Huber] {
        let opts = FitOptions {
            objective,
            huber_delta_m: 0.5e-3,
            ..FitOptions::default()
        };
        let f = fit(&nominal, &cal_table, &opts).unwrap();
        assert_converged(&f, &format!("{objective:?}"));
        let after = mean_error_mm(&f.calibrated, &held_out);
        assert!(
            after <= noise_floor_mm(),
            "{objective:?}: held-out mean {after} mm > {} mm",
            noise_floor_mm()
        );
        // Bounds hold exactly: in the report and in the calibrated model itself.
        assert!(!f.report.parameters.is_empty());
        for p in &f.report.parameters {
            assert!(
                p.deviation.abs() <= p.bound,
                "{} deviation {} beyond {}",
                p.name,
                p.deviation,
                p.bound
            );
        }
        for p in dhcal_fit::problem::default_free(&nominal) {
            let dev = p.get(&f.calibrated) - p.get(&nominal);
            let bound = dhcal_fit::problem::default_bound(p);
            assert!(
                dev.abs() <= bound,
                "{}: model deviation {dev} beyond {bound}",
                p.name(&nominal)
            );
        }
    }
}

#[test]
fn the_truth_is_table_5_normal() {
    // The paper's tables, kept outside the repository.
    let Some(path) = dhcal_testkit::external("data/paper/tables.json") else {
        return;
    };
    let tables: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let rows = tables["table5_fitted_dh"]["normal"]
        .as_array()
        .expect("Table 5 normal rows");
    let truth = paper_truth();
    assert_eq!(rows.len(), truth.links.len());
    for (link, row) in truth.links.iter().zip(rows) {
        let f = |key: &str| row[key].as_f64().unwrap_or_else(|| panic!("{key} in {row}"));
        assert!((link.d - f("d_m")).abs() < 1e-15, "{}: d", link.name);
        assert!(
            (link.theta - f("theta_offset_deg").to_radians()).abs() < 1e-15,
            "{}: theta",
            link.name
        );
        assert!((link.a - f("a_m")).abs() < 1e-15, "{}: a", link.name);
        assert!(
            (link.alpha - f("alpha_deg").to_radians()).abs() < 1e-15,
            "{}: alpha",
            link.name
        );
    }
    let sigma_mm = tables["vicon_sigma_mm"].as_f64().expect("vicon_sigma_mm");
    assert!(
        (sigma_mm * 1e-3 - SIGMA).abs() < 1e-15,
        "Vicon sigma {sigma_mm} mm"
    );
}

#[test]
fn identifiability_of_the_papers_fourteen_parameters() {
    let mut rng = Rng(99);
    let cal = sample(&paper_truth(), 300, &mut rng, &PAPER_RANGES);
    let cal_table = table(&cal);
    let f = fit(&paper_nominal(), &cal_table, &FitOptions::default()).unwrap();
    assert_converged(&f, "paper arm");
    let id = &f.report.identifiability;
    assert_eq!(id.parameters, 15);
    // tool.alpha_deg moves nothing; links 3 and 4 reach the tool point only through its
    // radius, angle and height about axis 3, so three more exact null directions.
    assert_eq!(id.rank, 11, "singular values {:?}", id.singular_values);
    let zero: Vec<&str> = id
        .held
        .iter()
        .filter(|h| h.mimicked_by.is_empty())
        .map(|h| h.name.as_str())
        .collect();
    assert_eq!(zero, ["tool.alpha_deg"]);
    let exact: Vec<_> = id.null_space.iter().filter(|d| d.len() > 1).collect();
    assert_eq!(exact.len(), 3, "{:?}", id.null_space);
    for d in &exact {
        assert!(
            d.keys()
                .all(|k| k.starts_with("j3.") || k.starts_with("tool.") || k == "j2.d_m"),
            "null direction outside links 3-4: {d:?}"
        );
    }
    // The near-parallel axes 2 and 3: a weak direction with d2 against d3.
    let weak_d = id.weak.iter().any(|w| {
        let d2 = w.direction.get("j2.d_m").copied().unwrap_or(0.0);
        let d3 = w.direction.get("j3.d_m").copied().unwrap_or(0.0);
        d2.abs() > 1e-3 && d3.abs() > 1e-3 && d2.signum() != d3.signum()
    });
    assert!(weak_d, "no weak d2-vs-d3 direction in {:?}", id.weak);
    assert!(id.observability_o1 > 0.0);
}

#[test]
fn sum_norm_optimum_is_a_local_minimum() {
    let mut rng = Rng(5);
    let cal = sample(&paper_truth(), 60, &mut rng, &PAPER_RANGES);
    let cal_table = table(&cal);
    let f = fit(&paper_nominal(), &cal_table, &FitOptions::default()).unwrap();
    assert_converged(&f, "paper arm");
    let e = |r: &Robot| mean_error_mm(r, &cal) * cal.len() as f64;
    let e0 = e(&f.calibrated);
    let params = dhcal_fit::problem::resolve_free(&paper_nominal(), &[], &[]).unwrap();
    let nominal = paper_nominal();
    for trial in 0..200 {
        let mut r = f.calibrated.clone();
        for p in &params {
            let b = dhcal_fit::problem::default_bound(*p);
            let v =
                (p.get(&r) + b * 1e-4 * rng.range(-1.0, 1.0)).clamp(p.get(&nominal) - b, p.get(&nominal) + b);
            p.set(&mut r, v);
        }
        let e1 = e(&r);
        assert!(
            e1 >= e0 * (1.0 - 1e-12),
            "trial {trial}: perturbed E {e1} < fitted E {e0}"
        );
    }
}

#[test]
fn a_large_set_started_on_a_subsample_reaches_the_full_datas_optimum() {
    // Above WARM_FROM points the fit starts from a subsample's solution and decision; the
    // optimum must be the one a solve from nominal on every point finds.
    let mut rng = Rng(31);
    let n = dhcal_fit::WARM_FROM + 4000;
    let cal = sample(&paper_truth(), n, &mut rng, &PAPER_RANGES);
    let held_out = sample(&paper_truth(), 500, &mut rng, &PAPER_RANGES);
    for objective in [Objective::SumNorm, Objective::LeastSquares] {
        let cal_table = table(&cal);
        let warm = fit(
            &paper_nominal(),
            &cal_table,
            &FitOptions {
                objective,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let cold_opts = FitOptions {
            objective,
            warm_start_above: usize::MAX,
            ..FitOptions::default()
        };
        let cal_table = table(&cal);
        let cold = fit(&paper_nominal(), &cal_table, &cold_opts).unwrap();
        assert_converged(&warm, &format!("{objective:?} warm"));
        assert_converged(&cold, &format!("{objective:?} cold"));
        let (w, c) = (warm.report.objective_after, cold.report.objective_after);
        assert!(w <= c * (1.0 + 1e-9), "{objective:?}: warm {w} vs cold {c}");
        assert!(mean_error_mm(&warm.calibrated, &held_out) <= noise_floor_mm());
        let names = |f: &dhcal_fit::Fit| f.report.identifiability.held_at_nominal.clone();
        assert_eq!(names(&warm), names(&cold));
    }
}

#[test]
fn quadratic_model_equals_the_dense_sum_over_points() {
    // The model is built four points at a time and folded into the Hessian every 64 points: it
    // must equal the plain sum of J_j^T W_j J_j over the points, whatever the objective, with the
    // kink points split off. 70 points: 17 four-point groups and 2 alone, across one fold.
    use dhcal_fit::problem::{default_bound, default_free};
    use nalgebra::{DMatrix, DVector, Matrix3};
    let mut rng = Rng(41);
    let nominal = paper_nominal();
    let pts = sample(&paper_truth(), 70, &mut rng, &PAPER_RANGES);
    let params = default_free(&nominal);
    let scale = params.iter().map(|&p| default_bound(p)).collect();
    let base = problem_of(&nominal, &pts, params, scale);
    let p = base.params.len();
    let x: Vec<f64> = (0..p).map(|i| 0.3 * (i as f64 * 0.7).sin()).collect();
    let (r, jm) = base.jacobian(&x);
    let mut norms: Vec<f64> = (0..pts.len()).map(|j| r.fixed_rows::<3>(3 * j).norm()).collect();
    let residual = |j: usize| r.fixed_rows::<3>(3 * j).into_owned();
    let block = |j: usize| jm.rows(3 * j, 3).into_owned();
    let raw = norms.clone();
    norms.sort_by(f64::total_cmp);
    let median = norms[norms.len() / 2];
    let threshold = 0.5 * (norms[4] + norms[5]);
    for objective in [Objective::SumNorm, Objective::LeastSquares, Objective::Huber] {
        let problem = dhcal_fit::Problem {
            objective,
            delta: median,
            ..base.clone()
        };
        let cut = if objective == Objective::SumNorm {
            threshold
        } else {
            0.0
        };
        for majorize in [false, true] {
            let (m, kinks) = problem.quad_model_split(&x, cut, majorize);
            let mut value = 0.0;
            let mut g = DVector::zeros(p);
            let mut h = DMatrix::zeros(p, p);
            let mut kink_count = 0;
            for (j, &n) in raw.iter().enumerate() {
                value += objective.loss(n, median);
                if n < cut {
                    kink_count += 1;
                    continue;
                }
                let (rj, jj) = (residual(j), block(j));
                let u = rj / n;
                let projector = Matrix3::identity() - u * u.transpose();
                let (w, gr) = match objective {
                    Objective::LeastSquares => (Matrix3::identity() * 2.0, rj * 2.0),
                    Objective::SumNorm if majorize => (Matrix3::identity() / n, u),
                    Objective::SumNorm => (projector / n, u),
                    Objective::Huber if n <= median => (Matrix3::identity(), rj),
                    Objective::Huber if majorize => (Matrix3::identity() * (median / n), u * median),
                    Objective::Huber => (projector * (median / n), u * median),
                };
                g += jj.transpose() * gr;
                h += jj.transpose() * w * &jj;
            }
            let what = format!("{objective:?} majorize {majorize}");
            assert!(
                (m.value - value).abs() <= 1e-13 * value,
                "{what}: value {} vs {value}",
                m.value
            );
            assert!((&m.gradient - &g).norm() <= 1e-11 * g.norm(), "{what}: gradient");
            assert!((&m.hessian - &h).norm() <= 1e-11 * h.norm(), "{what}: Hessian");
            assert_eq!(kinks.len(), kink_count, "{what}: kink points");
            for (rk, jk) in &kinks {
                let j = (0..pts.len())
                    .find(|&j| residual(j) == *rk)
                    .expect("a kink is a point");
                assert_eq!(jk, &block(j), "{what}: kink Jacobian");
            }
        }
    }
}

#[test]
fn cone_and_quadratic_subproblems_reach_the_same_optimum() {
    let mut rng = Rng(17);
    let cal = sample(&paper_truth(), 80, &mut rng, &PAPER_RANGES);
    let mut es = Vec::new();
    for sub in [Subproblem::Auto, Subproblem::Cone] {
        let opts = FitOptions {
            settings: Settings {
                subproblem: sub,
                ..Settings::default()
            },
            ..FitOptions::default()
        };
        let cal_table = table(&cal);
        let f = fit(&paper_nominal(), &cal_table, &opts).unwrap();
        assert_converged(&f, &format!("{sub:?}"));
        es.push(f.report.e_after_m);
    }
    assert!((es[0] - es[1]).abs() <= 1e-6 * es[1], "{es:?}");
}

#[test]
fn six_dof_arm_with_tool_offset() {
    use JointKind::*;
    // PUMA 560 (Craig's modified DH table), with a tool point off the flange axis.
    let nominal = robot(
        "puma560",
        Convention::Mdh,
        vec![
            link("j1", Revolute, 0.0, 0.0, 0.0, 0.0),
            link("j2", Revolute, 0.0, 0.0, 0.0, -90.0),
            link("j3", Revolute, 0.15, 0.0, 0.4318, 0.0),
            link("j4", Revolute, 0.4318, 0.0, 0.0203, -90.0),
            link("j5", Revolute, 0.0, 0.0, 0.0, 90.0),
            link("j6", Revolute, 0.0, 0.0, 0.0, -90.0),
        ],
        Vector3::new(0.03, 0.01, 0.1),
    );
    let mut rng = Rng(31);
    let truth = perturbed(&nominal, &mut rng);
    let ranges = [
        (-1.5, 1.5),
        (-1.2, 0.3),
        (-0.8, 0.8),
        (-2.0, 2.0),
        (-1.5, 1.5),
        (-2.5, 2.5),
    ];
    let cal = sample(&truth, 400, &mut rng, &ranges);
    let held_out = sample(&truth, 400, &mut rng, &ranges);
    let opts = FitOptions {
        free: vec!["tool.*".into()],
        ..FitOptions::default()
    };
    let cal_table = table(&cal);
    let f = fit(&nominal, &cal_table, &opts).unwrap();
    assert_converged(&f, "6-DOF");
    let after = mean_error_mm(&f.calibrated, &held_out);
    assert!(mean_error_mm(&nominal, &held_out) > 3.0);
    assert!(after <= noise_floor_mm(), "6-DOF held-out mean {after} mm");
    assert!(!f.report.identifiability.null_space.is_empty());
}

#[test]
fn seven_dof_arms_with_the_base_free() {
    use JointKind::*;
    // A KUKA LBR iiwa-like 7-DOF arm, standard DH, and a 7-DOF modified-DH arm; the base pose is
    // free as well (a user who does not trust the base registration), the tool offset held.
    let iiwa = robot(
        "iiwa-like",
        Convention::Dh,
        vec![
            link("j1", Revolute, 0.36, 0.0, 0.0, -90.0),
            link("j2", Revolute, 0.0, 0.0, 0.0, 90.0),
            link("j3", Revolute, 0.42, 0.0, 0.0, 90.0),
            link("j4", Revolute, 0.0, 0.0, 0.0, -90.0),
            link("j5", Revolute, 0.4, 0.0, 0.0, -90.0),
            link("j6", Revolute, 0.0, 0.0, 0.0, 90.0),
            link("j7", Revolute, 0.126, 0.0, 0.0, 0.0),
        ],
        Vector3::new(0.02, 0.0, 0.05),
    );
    let mdh = robot(
        "mdh-7",
        Convention::Mdh,
        vec![
            link("j1", Revolute, 0.3, 0.0, 0.0, 0.0),
            link("j2", Revolute, 0.0, 0.0, 0.05, -90.0),
            link("j3", Revolute, 0.35, 0.0, 0.0, 90.0),
            link("j4", Revolute, 0.0, 0.0, 0.04, 90.0),
            link("j5", Revolute, 0.3, 0.0, -0.04, -90.0),
            link("j6", Revolute, 0.0, 0.0, 0.0, 90.0),
            link("j7", Revolute, 0.1, 0.0, 0.0, -90.0),
        ],
        Vector3::new(0.0, 0.03, 0.08),
    );
    for (k, nominal) in [iiwa, mdh].into_iter().enumerate() {
        let mut nominal = nominal;
        nominal.has_base = true;
        let mut rng = Rng(70 + k as u64);
        let mut truth = perturbed(&nominal, &mut rng);
        truth.base_xyz = Vector3::new(0.004, -0.003, 0.002);
        truth.base_rpy = Vector3::new(0.3f64, -0.4, 0.5).map(f64::to_radians);
        let ranges = [
            (-2.0, 2.0),
            (-1.2, 1.2),
            (-2.0, 2.0),
            (-1.8, 1.8),
            (-2.0, 2.0),
            (-1.8, 1.8),
            (-2.5, 2.5),
        ];
        let cal = sample(&truth, 600, &mut rng, &ranges);
        let held_out = sample(&truth, 400, &mut rng, &ranges);
        let opts = FitOptions {
            free: vec!["base.*".into()],
            ..FitOptions::default()
        };
        let cal_table = table(&cal);
        let f = fit(&nominal, &cal_table, &opts).unwrap();
        assert_converged(&f, &nominal.name);
        let before = mean_error_mm(&nominal, &held_out);
        let after = mean_error_mm(&f.calibrated, &held_out);
        assert!(before > 3.0, "{}: nominal error {before} mm", nominal.name);
        assert!(
            after <= noise_floor_mm(),
            "{}: held-out mean {after} mm > {} mm",
            nominal.name,
            noise_floor_mm()
        );
        // What position data cannot see is named: the base height trades with the first
        // link's offset along the first axis, the base yaw with the first joint's zero.
        let null = &f.report.identifiability.null_space;
        let named = |a: &str, b: &str| null.iter().any(|d| d.contains_key(a) && d.contains_key(b));
        assert!(named("base.z_m", "j1.d_m"), "{}: {null:?}", nominal.name);
        assert!(
            named("base.yaw_deg", "j1.theta_deg"),
            "{}: {null:?}",
            nominal.name
        );
        for p in &f.report.parameters {
            assert!(p.deviation.abs() <= p.bound, "{} beyond its bound", p.name);
        }
    }
}

#[test]
fn arms_with_a_prismatic_joint() {
    use JointKind::*;
    // A SCARA (modified DH, R R P R, every axis vertical) and a Stanford-type arm (standard DH,
    // R R P with a wrist), tool points off the last axis. With every SCARA axis parallel, the d of
    // each link and the prismatic offset all move the point along z alone: position-only data see
    // only their sum, so at least two d_m parameters must share a null direction.
    let scara = robot(
        "scara",
        Convention::Mdh,
        vec![
            link("j1", Revolute, 0.4, 0.0, 0.0, 0.0),
            link("j2", Revolute, 0.0, 0.0, 0.35, 0.0),
            link("j3", Prismatic, 0.0, 0.0, 0.3, 0.0),
            link("j4", Revolute, 0.05, 0.0, 0.0, 0.0),
        ],
        Vector3::new(0.04, 0.02, -0.06),
    );
    let stanford = robot(
        "stanford-like",
        Convention::Dh,
        vec![
            link("j1", Revolute, 0.41, 0.0, 0.0, -90.0),
            link("j2", Revolute, 0.15, 0.0, 0.0, 90.0),
            link("j3", Prismatic, 0.3, -90.0, 0.0, 0.0),
            link("j4", Revolute, 0.0, 0.0, 0.0, -90.0),
            link("j5", Revolute, 0.0, 0.0, 0.0, 90.0),
        ],
        Vector3::new(0.03, 0.0, 0.12),
    );
    let scara_ranges = [(-2.0, 2.0), (-2.2, 2.2), (-0.15, 0.0), (-3.0, 3.0)];
    let stanford_ranges = [(-2.0, 2.0), (-1.5, 1.5), (0.0, 0.4), (-2.5, 2.5), (-1.5, 1.5)];
    for (k, (nominal, ranges)) in [(scara, &scara_ranges[..]), (stanford, &stanford_ranges[..])]
        .into_iter()
        .enumerate()
    {
        let mut rng = Rng(90 + k as u64);
        let truth = perturbed(&nominal, &mut rng);
        let cal = sample(&truth, 500, &mut rng, ranges);
        let held_out = sample(&truth, 400, &mut rng, ranges);
        let cal_table = table(&cal);
        let f = fit(&nominal, &cal_table, &FitOptions::default()).unwrap();
        assert_converged(&f, &nominal.name);
        let before = mean_error_mm(&nominal, &held_out);
        let after = mean_error_mm(&f.calibrated, &held_out);
        assert!(before > 2.0, "{}: nominal error {before} mm", nominal.name);
        assert!(
            after <= noise_floor_mm(),
            "{}: held-out mean {after} mm (floor {} mm)",
            nominal.name,
            noise_floor_mm()
        );
        let id = &f.report.identifiability;
        assert!(
            id.rank < id.parameters,
            "{}: rank {} of {}",
            nominal.name,
            id.rank,
            id.parameters
        );
        assert!(
            !id.null_space.is_empty(),
            "{}: no null direction named",
            nominal.name
        );
        // Bounds hold exactly in the result.
        for p in &f.report.parameters {
            assert!(
                p.deviation.abs() <= p.bound * (1.0 + 1e-12),
                "{}: {} out of bounds",
                nominal.name,
                p.name
            );
        }
        if k == 0 {
            let z_offsets = id
                .null_space
                .iter()
                .any(|dir| dir.keys().filter(|name| name.ends_with(".d_m")).count() >= 2);
            assert!(
                z_offsets,
                "SCARA: no null direction couples the z offsets: {:?}",
                id.null_space
            );
        }
    }
}

#[test]
fn a_model_build_forms_the_identifiability_qrs_factor_and_the_distances_bit_for_bit() {
    // 4200 points: two full chunks of 2048 and a short one, each ending in a partial block.
    // The model solves for a subset of the QR's columns (two free parameters left out, as held
    // ones are), so the model's columns are picked out of the QR's.
    use dhcal_fit::problem::{default_bound, default_free};
    use std::sync::Arc;
    let mut rng = Rng(20261212);
    let nominal = paper_nominal();
    let pts = sample(&paper_truth(), 4200, &mut rng, &PAPER_RANGES);
    let free = default_free(&nominal);
    let bounds: Vec<f64> = free.iter().map(|&p| default_bound(p)).collect();
    let solved: Vec<usize> = (0..free.len()).filter(|&i| i != 2 && i != 7).collect();
    let problem = dhcal_fit::Problem {
        qr: Some(Arc::new(dhcal_fit::problem::QrColumns {
            params: free.clone(),
            scale: bounds.clone(),
        })),
        ..problem_of(
            &nominal,
            &pts,
            solved.iter().map(|&i| free[i]).collect(),
            solved.iter().map(|&i| bounds[i]).collect(),
        )
    };
    let (joints, trig) = (problem.joints.to_vec(), problem.trig.to_vec());
    let x: Vec<f64> = (0..solved.len()).map(|i| 0.4 * (i as f64 * 1.3).cos()).collect();
    let (plain, _) = problem.quad_model_split(&x, 0.0, false);
    let (fused, _, end) = problem.quad_model_qr(&x, 0.0, false, true);
    let end = end.expect("asked for the factor");
    let (r, distances) = (end.r_factor, end.distances);
    let bits_of = |v: &[f64]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits_of(&distances),
        bits_of(&problem.distances(&x)),
        "the distances differ"
    );
    let alone = dhcal_core::identifiability::scaled_jacobian_trig(
        &problem.robot_at(&x),
        &free,
        &bounds,
        &joints,
        &trig,
        None,
    );
    let bits = |m: &nalgebra::DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&r), bits(&alone), "the fused factor differs from the QR's");
    // The model itself is the same with the factor formed alongside or not.
    assert_eq!(fused.value.to_bits(), plain.value.to_bits());
    assert_eq!(bits(&fused.hessian), bits(&plain.hessian));
    assert_eq!(
        fused.gradient.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        plain.gradient.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    // Not asked, or no columns given: no factor.
    assert!(problem.quad_model_qr(&x, 0.0, false, false).2.is_none());
    let none = dhcal_fit::Problem {
        qr: None,
        ..problem.clone()
    };
    assert!(none.quad_model_qr(&x, 0.0, false, true).2.is_none());
}
