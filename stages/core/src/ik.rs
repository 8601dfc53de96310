//! Inverse kinematics of the measured point: given a target position, find joint values whose
//! forward kinematics reaches it. The solver is damped least squares (Levenberg–Marquardt) on
//! the position residual `r(q) = FK(q) - x` with the analytic joint Jacobian `J`; each step solves
//! `(J Jᵀ + μ I) y = -r`, `Δq = Jᵀ y` (the 3x3 form of `(JᵀJ + μI) Δq = -Jᵀ r`, the same step for
//! any number of joints), is projected into the joint limits, and is accepted or rejected by the
//! ratio of actual to predicted decrease, which also adapts `μ` (Nielsen's rule). Joint limits
//! therefore hold exactly. Arms with more than three joints are redundant for a position target;
//! the solver returns the solution its start leads to, and [`IkSolver::solve`] picks, among the
//! solutions from several deterministic starts, the one nearest a reference configuration.
//!
//! The outcome is data ([`IkStatus`]); a caller decides whether a target out of reach is fatal.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::kinematics::Kinematics;
use crate::robot::{JointKind, Robot};

/// Settings of the solver.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSettings {
    /// A solution reaches the target to within this distance, m.
    pub tolerance_m: f64,
    /// Iteration cap for one start.
    pub max_iterations: usize,
    /// Initial damping relative to the largest diagonal entry of `J Jᵀ` (Marquardt's τ).
    pub initial_damping: f64,
    /// Number of quasi-random starts tried besides the reference (see [`IkSolver::seeds`]).
    pub seeds: usize,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            tolerance_m: 1e-9,
            max_iterations: 200,
            initial_damping: 1e-3,
            seeds: 16,
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IkStatus {
    /// The target is reached within the tolerance.
    Converged,
    /// No step decreases the residual any more: a local minimum (the target is out of reach,
    /// or blocked by a joint limit, from this start).
    Stalled,
    /// The iteration cap was hit before either.
    MaxIterations,
}

/// The result of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint values, rad (m for prismatic joints), in link order.
    pub joints: Vec<f64>,
    /// Forward kinematics of `joints`, m.
    pub position: Vector3<f64>,
    /// `|position - target|`, m.
    pub error_m: f64,
    /// Iterations taken (of the start that produced this solution).
    pub iterations: usize,
    pub status: IkStatus,
}

/// A model prepared for inverse kinematics: its kinematics, the limits of each movable joint
/// and the settings.
#[derive(Debug, Clone)]
pub struct IkSolver {
    kin: Kinematics,
    /// Per movable joint: `[lower, upper]` if limited.
    limits: Vec<Option<[f64; 2]>>,
    /// Per movable joint: revolute?
    revolute: Vec<bool>,
    settings: IkSettings,
}

/// The `i`-th element (from 1) of the van der Corput sequence in base `b`, in [0, 1).
fn radical_inverse(mut i: usize, b: usize) -> f64 {
    let (mut f, mut x) = (1.0, 0.0);
    while i > 0 {
        f /= b as f64;
        x += f * (i % b) as f64;
        i /= b;
    }
    x
}

/// Iterations over which [`IkSolver::solve_from`] requires progress.
const STALL_WINDOW: usize = 10;

const PRIMES: [usize; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];

/// Wrap an angle into (-π, π].
fn wrap(a: f64) -> f64 {
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

impl IkSolver {
    /// Prepare `robot` (its joint limits come from the model).
    pub fn new(robot: &Robot, settings: IkSettings) -> Self {
        let movable = robot.links.iter().filter(|l| l.joint != JointKind::Fixed);
        IkSolver {
            kin: Kinematics::new(robot),
            limits: movable.clone().map(|l| l.limits).collect(),
            revolute: movable.map(|l| l.joint == JointKind::Revolute).collect(),
            settings,
        }
    }

    /// The kinematics solved.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// The settings in use.
    pub fn settings(&self) -> &IkSettings {
        &self.settings
    }

    /// Shift every unlimited revolute joint of `q` by whole turns to lie within π of `near`
    /// (forward kinematics is unchanged), so consecutive setpoints of a trajectory never jump by 2π.
    pub fn nearest_turn(&self, q: &mut [f64], near: &[f64]) {
        for (k, v) in q.iter_mut().enumerate() {
            if self.revolute[k] && self.limits[k].is_none() {
                *v = near[k] + wrap(*v - near[k]);
            }
        }
    }

    /// Joint `k`'s value `v` brought into its limits: a revolute joint first by whole turns when
    /// that lands inside (limits wider than a turn, or a step across ±π), then by clamping.
    fn project(&self, k: usize, v: f64) -> f64 {
        let Some([lo, hi]) = self.limits[k] else { return v };
        if self.revolute[k] && !(lo..=hi).contains(&v) {
            let turned = lo + (v - lo).rem_euclid(std::f64::consts::TAU);
            if turned <= hi {
                return turned;
            }
        }
        v.clamp(lo, hi)
    }

    /// Project `q` into the joint limits.
    fn clamp(&self, q: &mut [f64]) {
        for (k, v) in q.iter_mut().enumerate() {
            *v = self.project(k, *v);
        }
    }

    /// The reference configuration: every joint at zero, or at the middle of its limits when
    /// zero lies outside them.
    pub fn reference(&self) -> Vec<f64> {
        self.limits
            .iter()
            .map(|lim| match lim {
                Some([lo, hi]) if !(*lo..=*hi).contains(&0.0) => 0.5 * (lo + hi),
                _ => 0.0,
            })
            .collect()
    }

    /// Deterministic starts: the reference, then `settings.seeds` points of a Halton sequence
    /// spread over the joint ranges (the limits; [-π, π] for an unlimited revolute joint,
    /// [-0.5, 0.5] m for an unlimited prismatic one).
    pub fn seeds(&self) -> Vec<Vec<f64>> {
        let mut out = vec![self.reference()];
        out.extend(self.halton(1..=self.settings.seeds));
        out
    }

    /// Points `range` of the Halton sequence over the joint ranges.
    fn halton(&self, range: std::ops::RangeInclusive<usize>) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        for i in range {
            let q = (0..self.limits.len())
                .map(|k| {
                    let [lo, hi] = self.limits[k].unwrap_or(if self.revolute[k] {
                        [-std::f64::consts::PI, std::f64::consts::PI]
                    } else {
                        [-0.5, 0.5]
                    });
                    lo + (hi - lo) * radical_inverse(i, PRIMES[k % PRIMES.len()])
                })
                .collect();
            out.push(q);
        }
        out
    }

    /// Solve for `target` from the single start `start` (projected into the limits first).
    pub fn solve_from(&self, target: &Vector3<f64>, start: &[f64]) -> IkSolution {
        let s = &self.settings;
        let mut q = start.to_vec();
        self.clamp(&mut q);
        let (p0, mut jac) = self.kin.joint_jacobian(&q);
        let mut r = p0 - target;
        let mut cost = r.norm_squared();
        let jjt = &jac * jac.transpose();
        let scale = (0..3).map(|i| jjt[(i, i)]).fold(0.0, f64::max).max(1e-12);
        let mut mu = s.initial_damping * scale;
        let mut nu = 2.0;
        let mut status = IkStatus::MaxIterations;
        let mut iterations = 0;
        let mut q_new = q.clone();
        let mut cost_mark = cost;
        while iterations < s.max_iterations {
            if cost.sqrt() <= s.tolerance_m {
                status = IkStatus::Converged;
                break;
            }
            iterations += 1;
            let a = &jac * jac.transpose() + Matrix3::identity() * mu;
            let Some(chol) = a.cholesky() else {
                mu *= nu;
                nu *= 2.0;
                continue;
            };
            let mut dq = jac.transpose() * chol.solve(&-r);
            for (k, v) in q_new.iter_mut().enumerate() {
                *v = self.project(k, q[k] + dq[k]);
                // The model's step in joint space: the whole step when only whole turns were
                // taken off, else what the limit left of it.
                if wrap(*v - q[k] - dq[k]).abs() > 1e-12 {
                    dq[k] = *v - q[k];
                }
            }
            let predicted = cost - (r + &jac * &dq).norm_squared();
            let (p_new, jac_new) = self.kin.joint_jacobian(&q_new);
            let r_new = p_new - target;
            let cost_new = r_new.norm_squared();
            let rho = if predicted > 0.0 {
                (cost - cost_new) / predicted
            } else {
                -1.0
            };
            if rho > 0.0 {
                let shrink = 1.0 - (2.0 * rho - 1.0).powi(3);
                mu *= shrink.max(1.0 / 3.0);
                mu = mu.max(1e-15 * scale);
                nu = 2.0;
                std::mem::swap(&mut q, &mut q_new);
                (jac, r, cost) = (jac_new, r_new, cost_new);
            } else {
                mu *= nu;
                nu *= 2.0;
                if mu > 1e20 * scale || dq.norm() == 0.0 {
                    status = IkStatus::Stalled;
                    break;
                }
            }
            // Less than 1 % progress in a window of iterations: a local minimum above the
            // tolerance (out of reach, or against a limit, from this start). Converging runs,
            // even linearly near a singular configuration, do far better.
            if iterations % STALL_WINDOW == 0 {
                if cost > 0.99 * cost_mark && cost.sqrt() > s.tolerance_m {
                    status = IkStatus::Stalled;
                    break;
                }
                cost_mark = cost;
            }
        }
        // Unlimited revolute joints come back in (-π, π]; FK is unchanged by whole turns.
        for (k, v) in q.iter_mut().enumerate() {
            if self.revolute[k] && self.limits[k].is_none() {
                *v = wrap(*v);
            }
        }
        let position = self.kin.position(&q);
        let error_m = (position - target).norm();
        let status = match status {
            _ if error_m <= s.tolerance_m => IkStatus::Converged,
            IkStatus::Converged => IkStatus::MaxIterations,
            other => other,
        };
        IkSolution {
            joints: q,
            position,
            error_m,
            iterations,
            status,
        }
    }

    /// Solve for `target` from `starts` in order; of the converged solutions the one nearest
    /// `reference` (Euclidean in joint space; differences of unlimited revolute joints wrapped to
    /// (-π, π], since those joints may take the short way round) wins, and
    /// the first start wins ties. If none converges, the solution with the smallest error is
    /// returned with its status.
    pub fn solve_multi(&self, target: &Vector3<f64>, starts: &[Vec<f64>], reference: &[f64]) -> IkSolution {
        let dist = |q: &[f64]| -> f64 {
            q.iter()
                .zip(reference)
                .enumerate()
                .map(|(k, (a, b))| {
                    let d = if self.revolute[k] && self.limits[k].is_none() {
                        wrap(a - b)
                    } else {
                        a - b
                    };
                    d * d
                })
                .sum()
        };
        let mut best: Option<(f64, IkSolution)> = None;
        for start in starts {
            let sol = self.solve_from(target, start);
            let key = match sol.status {
                IkStatus::Converged => dist(&sol.joints),
                _ => f64::INFINITY,
            };
            let better = match &best {
                None => true,
                Some((k, b)) => key < *k || (key.is_infinite() && k.is_infinite() && sol.error_m < b.error_m),
            };
            if better {
                best = Some((key, sol));
            }
        }
        best.expect("at least one start").1
    }

    /// Solve for `target` from `start` (if given) and then every seed of [`IkSolver::seeds`],
    /// choosing as [`IkSolver::solve_multi`] does with `reference` (default: [`IkSolver::reference`]).
    /// When no start converges, four times as many further Halton starts are tried before the
    /// target is given up as out of reach.
    pub fn solve(
        &self,
        target: &Vector3<f64>,
        start: Option<&[f64]>,
        reference: Option<&[f64]>,
    ) -> IkSolution {
        let mut starts = Vec::with_capacity(self.settings.seeds + 2);
        if let Some(s) = start {
            starts.push(s.to_vec());
        }
        starts.extend(self.seeds());
        let reference = reference.map(<[f64]>::to_vec).unwrap_or_else(|| self.reference());
        let sol = self.solve_multi(target, &starts, &reference);
        if sol.status == IkStatus::Converged {
            return sol;
        }
        let n = self.settings.seeds;
        let more = self.solve_multi(target, &self.halton(n + 1..=5 * n), &reference);
        if more.status == IkStatus::Converged || more.error_m < sol.error_m {
            more
        } else {
            sol
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_joint(limits_deg: &str) -> IkSolver {
        let text = format!(
            r#"{{"schema": "dhcal.robot/1", "name": "r", "convention": "dh", "links": [
            {{"name": "j1", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 1, "alpha_deg": 0,
              "limits_deg": {limits_deg}}}]}}"#
        );
        let robot = Robot::from_doc(serde_json::from_str(&text).unwrap(), "r").unwrap();
        IkSolver::new(&robot, IkSettings::default())
    }

    #[test]
    fn wide_limits_take_whole_turns_before_clamping() {
        use std::f64::consts::{PI, TAU};
        // [-180, 180] deg: π + 0.1 is -π + 0.1 a turn later.
        let s = one_joint("[-180, 180]");
        assert!((s.project(0, PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        // [-266, 266] deg: 5 rad is 5 - 2π = -1.283 rad; -5 rad is 2π - 5 = 1.283 rad.
        let s = one_joint("[-266, 266]");
        assert!((s.project(0, 5.0) - (5.0 - TAU)).abs() < 1e-12);
        assert!((s.project(0, -5.0) - (TAU - 5.0)).abs() < 1e-12);
        // [0, 90] deg: no turn lands inside, so clamp.
        let s = one_joint("[0, 90]");
        assert_eq!(s.project(0, 2.0), PI / 2.0);
        assert_eq!(s.project(0, -3.0), 0.0);
        // A one-link arm with limits [-180, 180] reaches (-1, -0.01) from q = 3 rad across ±π.
        let s = one_joint("[-180, 180]");
        let sol = s.solve_from(&Vector3::new(-1.0, -0.01, 0.0).normalize(), &[3.0]);
        assert_eq!(sol.status, IkStatus::Converged);
        assert!(sol.joints[0] < -3.0);
    }

    #[test]
    fn halton_and_wrap() {
        // Base 2: 1/2, 1/4, 3/4; base 3: 1/3, 2/3, 1/9.
        assert_eq!(radical_inverse(1, 2), 0.5);
        assert_eq!(radical_inverse(3, 2), 0.75);
        assert!((radical_inverse(3, 3) - 1.0 / 9.0).abs() < 1e-15);
        assert!((wrap(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap(-0.5) + 0.5).abs() < 1e-15);
    }
}
