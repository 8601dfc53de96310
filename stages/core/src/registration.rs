//! Rigid registration in closed form: the rotation and translation that best carry one point set
//! onto another (Kabsch/Horn, [`rigid_fit`]), and the registration of a kinematic chain onto
//! positions measured in an instrument's own frame ([`register_chain`]): the robot's base pose in
//! that frame together with the measured point on the last link, from nothing but the joint
//! readings, the nominal chain and the measured positions. The board and base registration of
//! `dhcal-table` and the tracker-frame start of `dhcal-fit` both use them. Pure maths, no I/O.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// The rotation `r` and translation `t` minimising `sum_i |r a_i + t - b_i|^2` (Kabsch/Horn, by
/// the SVD of the cross-covariance, with the reflection case turned into a proper rotation).
/// `None` for fewer than three pairs, sets of different lengths, or points (nearly) collinear,
/// about whose line the rotation is undefined.
pub fn rigid_fit(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let n = a.len() as f64;
    if a.len() < 3 || a.len() != b.len() {
        return None;
    }
    let ca = a.iter().sum::<Vector3<f64>>() / n;
    let cb = b.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    // The second singular value vanishes for collinear points: the rotation is then undefined.
    if svd.singular_values[1] < 1e-12 * svd.singular_values[0].max(1e-300) {
        return None;
    }
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    Some((r, cb - r * ca))
}

/// The pose of a chain in a measuring instrument's frame, with the measured point on its last
/// link, as [`register_chain`] finds them.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainRegistration {
    /// Rotation of the model's frame (the frame its `base` places link 0 in) in the instrument's.
    pub rotation: Matrix3<f64>,
    /// Translation of the model's frame in the instrument's (m).
    pub translation: Vector3<f64>,
    /// The measured point in the last link's frame (m).
    pub tool: Vector3<f64>,
    /// Alternations run.
    pub iterations: usize,
    /// Root mean square of the distances left (m).
    pub rms_m: f64,
}

impl ChainRegistration {
    /// A position in the instrument's frame, expressed in the model's frame.
    pub fn to_model(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (x - self.translation)
    }
}

/// Most alternations [`register_chain`] runs.
const MAX_ALTERNATIONS: usize = 500;

/// Register a chain onto measured positions: find the rigid transform `(R, t)` of the model's
/// frame in the instrument's frame and the measured point `p` on the last link that minimise
/// `sum_j |R (o_j + R_j p) + t - x_j|^2`, where `(R_j, o_j)` is the last link's frame at pose `j`
/// in the model's frame (nominal kinematics) and `x_j` the measured position.
///
/// Block coordinate descent from `tool`, each block in closed form: for fixed `p`, `(R, t)` is
/// the Kabsch solution ([`rigid_fit`]), global over all rotations, so no starting rotation is
/// needed and a data set turned any way is registered alike; for fixed `R`, `(p, t)` solve a
/// linear least-squares problem of six unknowns (by SVD: a component of `p` the poses do not
/// reveal, because the last link never turns about it, keeps its value). Each block lowers the
/// sum, so it converges; it stops when `p` moves less than a picometre. `None` when the
/// positions are too few or collinear for a rotation.
pub fn register_chain(
    frames: &[(Matrix3<f64>, Vector3<f64>)],
    measured: &[Vector3<f64>],
    tool: Vector3<f64>,
) -> Option<ChainRegistration> {
    if frames.len() != measured.len() || frames.len() < 3 {
        return None;
    }
    let n = frames.len() as f64;
    let mut p = tool;
    // The normal matrix of the (p, u = R^T t) block does not depend on R:
    // [[N I, S^T], [S, N I]] with S = sum R_j.
    let s: Matrix3<f64> = frames.iter().map(|(r, _)| r).sum();
    let mut a = Matrix6::zeros();
    a.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * n));
    a.fixed_view_mut::<3, 3>(0, 3).copy_from(&s.transpose());
    a.fixed_view_mut::<3, 3>(3, 0).copy_from(&s);
    a.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * n));
    let svd = a.svd(true, true);
    let top = svd.singular_values.max();
    let model_points =
        |p: &Vector3<f64>| -> Vec<Vector3<f64>> { frames.iter().map(|(r, o)| o + r * p).collect() };
    let (mut rot, mut t) = rigid_fit(&model_points(&p), measured)?;
    let mut iterations = 0;
    for _ in 0..MAX_ALTERNATIONS {
        iterations += 1;
        // Fixed R: R_j p + u = R^T x_j - o_j =: z_j, solved for the change from (p, u) of least norm.
        let u = rot.transpose() * t;
        let mut rhs = Vector6::zeros();
        for ((r, o), x) in frames.iter().zip(measured) {
            let z = rot.transpose() * x - o;
            let e = z - (r * p + u);
            let top3 = r.transpose() * e;
            rhs[0] += top3[0];
            rhs[1] += top3[1];
            rhs[2] += top3[2];
            rhs[3] += e[0];
            rhs[4] += e[1];
            rhs[5] += e[2];
        }
        let step = svd.solve(&rhs, 1e-10 * top).ok()?;
        let dp = Vector3::new(step[0], step[1], step[2]);
        p += dp;
        let (r2, t2) = rigid_fit(&model_points(&p), measured)?;
        rot = r2;
        t = t2;
        if dp.norm() < 1e-12 {
            break;
        }
    }
    let ss: f64 = model_points(&p)
        .iter()
        .zip(measured)
        .map(|(y, x)| (rot * y + t - x).norm_squared())
        .sum();
    Some(ChainRegistration {
        rotation: rot,
        translation: t,
        tool: p,
        iterations,
        rms_m: (ss / n).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn kabsch_recovers_a_transform() {
        let a: Vec<Vector3<f64>> = (0..6)
            .map(|i| Vector3::new(i as f64 * 0.1, (i * i) as f64 * 0.03, (i % 3) as f64 * 0.2))
            .collect();
        let r = *Rotation3::from_euler_angles(0.3, -1.2, 2.9).matrix();
        let t = Vector3::new(1.0, -2.0, 0.5);
        let b: Vec<Vector3<f64>> = a.iter().map(|p| r * p + t).collect();
        let (r2, t2) = rigid_fit(&a, &b).expect("a fit");
        assert!((r2 - r).norm() < 1e-12 && (t2 - t).norm() < 1e-12);
        let line: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::x() * i as f64).collect();
        assert!(rigid_fit(&line, &line).is_none());
    }

    #[test]
    fn a_chain_and_its_tool_point_are_found_from_any_rotation() {
        // Last-link frames of a wrist turning about all three axes, placed along a path.
        let frames: Vec<(Matrix3<f64>, Vector3<f64>)> = (0..40)
            .map(|j| {
                let f = j as f64;
                let r =
                    *Rotation3::from_euler_angles(0.7 * f.sin(), 0.5 * (1.3 * f).cos(), 0.37 * f).matrix();
                (
                    r,
                    Vector3::new(0.3 + 0.1 * f.cos(), 0.2 * (0.5 * f).sin(), 0.05 * f),
                )
            })
            .collect();
        let tool = Vector3::new(0.05, -0.02, 0.11);
        for rpy in [[0.0, 0.0, 3.1], [2.0, -1.4, 0.3], [-3.0, 1.56, 1.0]] {
            let r = *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix();
            let t = Vector3::new(2.5, -1.0, 0.8);
            let x: Vec<Vector3<f64>> = frames.iter().map(|(rj, o)| r * (o + rj * tool) + t).collect();
            let reg = register_chain(&frames, &x, Vector3::zeros()).expect("registered");
            assert!((reg.tool - tool).norm() < 1e-9, "tool {:?}", reg.tool);
            assert!((reg.rotation - r).norm() < 1e-9);
            assert!((reg.translation - t).norm() < 1e-9);
            assert!(reg.rms_m < 1e-9);
            assert!((reg.to_model(&x[3]) - (frames[3].1 + frames[3].0 * tool)).norm() < 1e-9);
        }
    }
}
