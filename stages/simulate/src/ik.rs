//! Position inverse kinematics by damped least squares on the analytic joint Jacobian of
//! `dhcal-core`. It serves any model (nominal or a perturbed truth, DH or MDH) because it needs
//! nothing but forward kinematics; the branch is chosen by the seed, so the simulator keeps a
//! trajectory on one branch by seeding each solve with the previous solution.

use dhcal_core::{JointKind, Kinematics, PointJacobian, Robot};
use nalgebra::{Matrix3, Vector3};

/// Indices of the joint columns (theta for revolute, d for prismatic) in the full Jacobian.
pub fn joint_columns(robot: &Robot) -> Vec<usize> {
    robot
        .links
        .iter()
        .enumerate()
        .filter_map(|(i, l)| match l.joint {
            JointKind::Revolute => Some(4 * i + 1),
            JointKind::Prismatic => Some(4 * i),
            JointKind::Fixed => None,
        })
        .collect()
}

/// Solves `FK(q) = target` for one model.
pub struct Ik {
    kin: Kinematics,
    cols: Vec<usize>,
    buf: PointJacobian,
}

impl Ik {
    /// Prepare `robot`.
    pub fn new(robot: &Robot) -> Self {
        Ik {
            kin: Kinematics::new(robot),
            cols: joint_columns(robot),
            buf: PointJacobian::new(robot.links.len()),
        }
    }

    /// Forward kinematics.
    pub fn fk(&self, q: &[f64]) -> Vector3<f64> {
        self.kin.position(q)
    }

    /// Solve from `seed`; returns the joints and the remaining position error (m).
    pub fn solve(&mut self, target: &Vector3<f64>, seed: &[f64]) -> (Vec<f64>, f64) {
        let mut q = seed.to_vec();
        for _ in 0..100 {
            self.kin.jacobian_into(&q, &mut self.buf);
            let r = target - self.buf.position;
            if r.norm() < 1e-11 {
                break;
            }
            // dq = J^T (J J^T + lambda I)^-1 r, which works for any number of joints.
            let mut jjt = Matrix3::<f64>::identity() * 1e-8;
            for &c in &self.cols {
                let col = self.buf.columns[c];
                jjt += col * col.transpose();
            }
            let Some(inv) = jjt.try_inverse() else { break };
            let w = inv * r;
            let mut step = 0.0f64;
            for (qk, &c) in q.iter_mut().zip(&self.cols) {
                let dq = self.buf.columns[c].dot(&w);
                step = step.max(dq.abs());
                *qk += dq.clamp(-0.3, 0.3);
            }
            if step < 1e-14 {
                break;
            }
        }
        let err = (self.kin.position(&q) - target).norm();
        (q, err)
    }
}
