//! The paper's own forward kinematics, typed in: the link matrices of its appendix, Eqs.
//! (11)-(14), written entry by entry as functions of the joint angles with the numbers of
//! Table 2 in them, multiplied as Eq. (15) says, and the position taken as Eq. (16) takes it
//! (the last column of `0A4`). They must equal dhcal's forward kinematics of the ideal model —
//! the 4x4 transform and the measured point — at configurations that turn every joint, to
//! 1e-12. The position is also checked against the product multiplied out by hand (the paper
//! prints no closed form for it). The ideal models the repository ships (the core test fixture
//! and the demo's nominal robot) are checked against Table 2 as `shared/data/paper/tables.json`
//! holds it when that file is present.
//!
//! The printed matrices were checked entry by entry against Eq. (10) with Table 2's rows; no
//! entry is in error. In the text extraction of the paper the label "(14)" of `3A4` is lost
//! (it runs on after Eq. (13)); the matrix itself is intact.

use std::path::{Path, PathBuf};

use dhcal_core::{Kinematics, Robot};
use nalgebra::{Matrix4, Vector3};

/// Row-major 4x4 from the rows as printed.
fn rows(r: [[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| r[i][j])
}

/// Eq. (11): `0A1`, joint 1 (d = 0.076 m, theta = theta1, L = 0, alpha = 90 deg).
fn a1(t1: f64) -> Matrix4<f64> {
    let (s1, c1) = t1.sin_cos();
    rows([
        [c1, 0.0, s1, 0.0],
        [s1, 0.0, -c1, 0.0],
        [0.0, 1.0, 0.0, 0.076],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

/// Eq. (12): `1A2`, joint 2 (d = 0, theta = 90 deg + theta2, L = 0.4 m, alpha = 0).
fn a2(t2: f64) -> Matrix4<f64> {
    let (s, c) = (90f64.to_radians() + t2).sin_cos();
    rows([
        [c, -s, 0.0, 0.4 * c],
        [s, c, 0.0, 0.4 * s],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

/// Eq. (13): `2A3`, joint 3 (d = -0.012 m, theta = theta3, L = 0, alpha = 90 deg).
fn a3(t3: f64) -> Matrix4<f64> {
    let (s3, c3) = t3.sin_cos();
    rows([
        [c3, 0.0, s3, 0.0],
        [s3, 0.0, -c3, 0.0],
        [0.0, 1.0, 0.0, -0.012],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

/// Eq. (14): `3A4`, the fixed fourth link (d = 0.3543 m, theta = 0, L = 0, alpha = 90 deg).
fn a4() -> Matrix4<f64> {
    rows([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0, 0.3543],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

/// Eq. (15): `0A4 = 0A1 1A2 2A3 3A4`.
fn a04(q: [f64; 3]) -> Matrix4<f64> {
    a1(q[0]) * a2(q[1]) * a3(q[2]) * a4()
}

/// The product of Eq. (15) applied to the origin (Eq. 16) multiplied out by hand, with
/// cos(90 deg + t2) = -sin t2 and sin(90 deg + t2) = cos t2: the arm reaches out by
/// `r = d4 cos(t2 + t3) - L2 sin t2` in the plane of joint 1, d3 sideways, and up by
/// `d1 + L2 cos t2 + d4 sin(t2 + t3)`.
fn closed_form(q: [f64; 3]) -> Vector3<f64> {
    let (d1, l2, d3, d4) = (0.076, 0.4, -0.012, 0.3543);
    let (s1, c1) = q[0].sin_cos();
    let (s2, c2) = q[1].sin_cos();
    let (s23, c23) = (q[1] + q[2]).sin_cos();
    let r = d4 * c23 - l2 * s2;
    Vector3::new(c1 * r + s1 * d3, s1 * r - c1 * d3, d1 + l2 * c2 + d4 * s23)
}

/// Configurations: the zero pose, then poses that turn every joint (both signs, past 90 deg).
const CONFIGS: [[f64; 3]; 7] = [
    [0.0, 0.0, 0.0],
    [0.3, -0.5, 1.1],
    [-1.2, 0.7, -0.4],
    [2.0, 1.5, 0.2],
    [-2.7, -1.9, 2.6],
    [0.9, 2.8, -3.0],
    [-0.45, -1.05, 0.85],
];

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The ideal models the repository holds: the core fixture and the demo's nominal robot.
fn ideal_models() -> Vec<(PathBuf, Robot)> {
    [
        "tests/fixtures/paper.robot.json",
        "../../pipelines/demo/nominal.robot.json",
    ]
    .into_iter()
    .map(|rel| {
        let path = repo(rel);
        let robot =
            dhcal_core::artefact::read_robot(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        (path, robot)
    })
    .collect()
}

#[test]
fn fk_of_the_ideal_model_equals_the_papers_equations_11_to_16() {
    for (path, robot) in ideal_models() {
        let k = Kinematics::new(&robot);
        for q in CONFIGS {
            let paper = a04(q);
            let ours = k.transform(&q);
            let worst = (paper - ours).abs().max();
            assert!(
                worst < 1e-12,
                "{}: q = {q:?}: transform differs by {worst:e}\npaper {paper}\ndhcal {ours}",
                path.display()
            );
            // Eq. (16): the measured point is 0A4 applied to the origin of frame 4.
            let origin = paper * nalgebra::Vector4::new(0.0, 0.0, 0.0, 1.0);
            assert_eq!(origin[3], 1.0);
            let eq16 = origin.xyz();
            let p = k.position(&q);
            assert!(
                (p - eq16).norm() < 1e-12,
                "{}: q = {q:?}: position {p:?} vs Eq. (16) {eq16:?}",
                path.display()
            );
            let by_hand = closed_form(q);
            assert!(
                (p - by_hand).norm() < 1e-12,
                "{}: q = {q:?}: position {p:?} vs hand-multiplied {by_hand:?}",
                path.display()
            );
        }
    }
}

#[test]
fn the_printed_matrices_are_rigid_motions() {
    // A typo in a rotation entry (a wrong sign, sin for cos) would break orthonormality or the
    // determinant; this guards the transcription above as much as the paper.
    for q in CONFIGS {
        for (name, m) in [
            ("0A1", a1(q[0])),
            ("1A2", a2(q[1])),
            ("2A3", a3(q[2])),
            ("3A4", a4()),
        ] {
            let r = m.fixed_view::<3, 3>(0, 0).into_owned();
            let off = (r.transpose() * r - nalgebra::Matrix3::identity()).abs().max();
            assert!(off < 1e-15, "{name} at {q:?}: R^T R - I = {off:e}");
            assert!((r.determinant() - 1.0).abs() < 1e-15, "{name} at {q:?}: det R");
            assert_eq!(
                m.fixed_view::<1, 4>(3, 0),
                nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0)
            );
        }
    }
    // At q = 0 the point by hand: 0.3543 out along x0, 0.012 along +y0 (d3 = -0.012 along
    // z2 = -y0), 0.076 + 0.4 up.
    let p = a04([0.0; 3]).fixed_view::<3, 1>(0, 3).into_owned();
    assert!((p - Vector3::new(0.3543, 0.012, 0.476)).norm() < 1e-15, "{p:?}");
}

#[test]
fn the_ideal_models_are_table_2() {
    // The paper's tables, kept outside the repository.
    let Some(path) = dhcal_testkit::external("data/paper/tables.json") else {
        return;
    };
    let text = std::fs::read_to_string(path).unwrap();
    let tables: serde_json::Value = serde_json::from_str(&text).unwrap();
    let table2 = tables["table2_ideal_dh"]
        .as_array()
        .expect("table2_ideal_dh rows");
    assert_eq!(table2.len(), 4);
    for (model_path, robot) in ideal_models() {
        assert_eq!(robot.links.len(), table2.len(), "{}", model_path.display());
        assert_eq!(robot.dof(), 3);
        assert!(robot.base_xyz == Vector3::zeros() && robot.base_rpy == Vector3::zeros());
        assert!(robot.tool == Vector3::zeros());
        for (link, row) in robot.links.iter().zip(table2) {
            let f = |key: &str| row[key].as_f64().unwrap_or_else(|| panic!("{key} in {row}"));
            let what = format!("{} link {}", model_path.display(), link.name);
            assert!((link.d - f("d_m")).abs() < 1e-15, "{what}: d");
            assert!(
                (link.theta - f("theta_offset_deg").to_radians()).abs() < 1e-15,
                "{what}: theta"
            );
            assert!((link.a - f("a_m")).abs() < 1e-15, "{what}: a (the paper's L)");
            assert!(
                (link.alpha - f("alpha_deg").to_radians()).abs() < 1e-15,
                "{what}: alpha"
            );
            let movable = link.joint != dhcal_core::JointKind::Fixed;
            assert_eq!(movable, row["variable"].as_bool().unwrap(), "{what}: joint");
        }
    }
}
