//! The non-geometric joint parameters in an identification: joint play (`<link>.backlash_deg`)
//! and gravity compliance (`<link>.compliance_deg_per_nm`) act on the joint angle, so the
//! measured point moves with each of them exactly as it moves with the joint itself, times a
//! per-point factor. With `q_link = q_b + c tau(q_b)`, `q_b = q_encoder - s b / 2`:
//! `dp/db_k = -s_k / 2 dp/dq_k` and `dp/dc_k = tau_k(q_b) dp/dq_k`, and `dp/dq_k` of a revolute
//! joint is its link's `theta` column. So a point set is walked at its *link* angles
//! ([`LinkTables`]), and a joint parameter's Jacobian column is its joint's `theta` column
//! scaled per point ([`ColumnPlan`]). The torque's own dependence on the parameters is left
//! out of the columns (it is of the order of the compliance times the torque's slope: a
//! fraction of a percent of a column), while every value the objective sees is exact.

use std::borrow::Cow;

use crate::kinematics::{joint_trig_into, Lane3, LANES};
use crate::params::{ParamField, ParamId};
use crate::{JointKind, Kinematics, Robot};

/// Whether a model and a parameter list need the joint model: the model has play or
/// compliance, or a joint parameter is being identified.
pub fn active(robot: &Robot, params: &[ParamId]) -> bool {
    params.iter().any(|p| !p.is_geometric())
        || robot
            .links
            .iter()
            .any(|l| l.backlash.is_some_and(|b| b != 0.0) || l.compliance.is_some_and(|c| c != 0.0))
}

/// Joint values of a point set at the links, with their `[sin, cos]` and the gravity torques
/// at the backlash-corrected angles (`dof` values per point, row-major as the encoder table).
#[derive(Debug, Clone, Default)]
pub struct LinkTables {
    pub joints: Vec<f64>,
    pub trig: Vec<[f64; 2]>,
    pub tau: Vec<f64>,
}

impl LinkTables {
    /// The tables of `kin` for encoder values `joints` (`dof` per point) approached as
    /// `approach` (same layout; `None` for no approach information).
    pub fn new(kin: &Kinematics, joints: &[f64], approach: Option<&[i8]>) -> Self {
        let dof = kin.dof().max(1);
        let n = joints.len() / dof;
        let chunks = crate::par::chunk_ranges(n, 4096);
        let parts = crate::par::par_map(&chunks, |&(a, b)| {
            let mut t = LinkTables {
                joints: vec![0.0; (b - a) * dof],
                trig: vec![[0.0; 2]; (b - a) * dof],
                tau: vec![0.0; (b - a) * dof],
            };
            for j in a..b {
                let (lo, hi) = ((j - a) * dof, (j - a + 1) * dof);
                kin.link_angles_into(
                    &joints[j * dof..(j + 1) * dof],
                    approach.map(|s| &s[j * dof..(j + 1) * dof]),
                    &mut t.joints[lo..hi],
                    &mut t.tau[lo..hi],
                );
                joint_trig_into(&t.joints[lo..hi], &mut t.trig[lo..hi]);
            }
            t
        });
        let mut out = LinkTables::default();
        for p in parts {
            out.joints.extend(p.joints);
            out.trig.extend(p.trig);
            out.tau.extend(p.tau);
        }
        out
    }
}

/// The joint tables a model walks a point set at (see [`tables`]).
#[derive(Debug, Clone)]
pub struct Walked<'a> {
    pub joints: Cow<'a, [f64]>,
    pub trig: Cow<'a, [[f64; 2]]>,
    /// Gravity torques at the backlash-corrected angles, when the joint model is active.
    pub tau: Option<Vec<f64>>,
}

impl Walked<'_> {
    /// The torques (empty when the joint model is not active).
    pub fn tau(&self) -> &[f64] {
        self.tau.as_deref().unwrap_or(&[])
    }
}

/// The joint tables a model and parameter list walk: the encoder tables themselves when the
/// joint model is not [`active`] (borrowed, nothing computed), else the [`LinkTables`].
pub fn tables<'a>(
    robot: &Robot,
    kin: &Kinematics,
    params: &[ParamId],
    joints: &'a [f64],
    trig: &'a [[f64; 2]],
    approach: Option<&[i8]>,
) -> Walked<'a> {
    if !active(robot, params) {
        return Walked {
            joints: Cow::Borrowed(joints),
            trig: Cow::Borrowed(trig),
            tau: None,
        };
    }
    let t = LinkTables::new(kin, joints, approach);
    Walked {
        joints: Cow::Owned(t.joints),
        trig: Cow::Owned(t.trig),
        tau: Some(t.tau),
    }
}

/// How a joint parameter's column is scaled per point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Factor {
    /// `-s_k / 2` (joint `k` of the joint vector).
    Backlash(usize),
    /// `tau_k`.
    Compliance(usize),
}

/// The Jacobian columns of a parameter list: the geometric column each is formed from (a
/// joint parameter's is its joint's `theta` column) and the per-point factors of the joint
/// parameters.
#[derive(Debug, Clone)]
pub struct ColumnPlan {
    /// Geometric column ([`ParamId::index`]) per parameter.
    pub cols: Vec<usize>,
    factors: Vec<(usize, Factor)>,
}

impl ColumnPlan {
    /// The plan of `params` of `robot`.
    pub fn new(robot: &Robot, params: &[ParamId]) -> Self {
        let nl = robot.links.len();
        let joint_of = |l: usize| {
            robot.links[..l]
                .iter()
                .filter(|k| k.joint != JointKind::Fixed)
                .count()
        };
        let mut factors = Vec::new();
        let cols = params
            .iter()
            .enumerate()
            .map(|(c, p)| match *p {
                ParamId::Backlash(l) | ParamId::Compliance(l) => {
                    factors.push((
                        c,
                        if matches!(p, ParamId::Backlash(_)) {
                            Factor::Backlash(joint_of(l))
                        } else {
                            Factor::Compliance(joint_of(l))
                        },
                    ));
                    ParamId::Link {
                        link: l,
                        field: ParamField::Theta,
                    }
                    .index(nl)
                }
                _ => p.index(nl),
            })
            .collect();
        ColumnPlan { cols, factors }
    }

    /// Whether any column needs a per-point factor.
    pub fn has_factors(&self) -> bool {
        !self.factors.is_empty()
    }

    /// Scale the joint parameters' columns of the `used` lane points starting at point `j`
    /// (`out[c]` as [`Kinematics::columns_lanes`] wrote them) by their factors: the approach
    /// signs and torques are those of the whole point set, `dof` per point.
    pub fn apply_lanes(
        &self,
        out: &mut [Lane3],
        approach: Option<&[i8]>,
        tau: &[f64],
        dof: usize,
        j: usize,
        used: usize,
    ) {
        for &(c, f) in &self.factors {
            let w: [f64; LANES] = std::array::from_fn(|ln| {
                if ln >= used {
                    0.0
                } else {
                    self.factor(f, approach, tau, dof, j + ln)
                }
            });
            for axis in out[c].iter_mut() {
                for (v, w) in axis.iter_mut().zip(&w) {
                    *v *= w;
                }
            }
        }
    }

    /// [`ColumnPlan::apply_lanes`] for one point's columns.
    pub fn apply(
        &self,
        out: &mut [nalgebra::Vector3<f64>],
        approach: Option<&[i8]>,
        tau: &[f64],
        dof: usize,
        j: usize,
    ) {
        for &(c, f) in &self.factors {
            out[c] *= self.factor(f, approach, tau, dof, j);
        }
    }

    fn factor(&self, f: Factor, approach: Option<&[i8]>, tau: &[f64], dof: usize, j: usize) -> f64 {
        match f {
            Factor::Backlash(k) => approach.map_or(0.0, |s| -0.5 * f64::from(s[j * dof + k])),
            Factor::Compliance(k) => tau.get(j * dof + k).copied().unwrap_or(0.0),
        }
    }
}

/// Why a joint parameter cannot be identified from these points, if it cannot: play needs
/// the joint approached from both sides (from one side only it is the same as an offset of
/// the joint angle, `theta`), compliance a gravity torque that changes over the points (a
/// constant torque is an offset too; none, as about a vertical axis, is nothing to see).
pub fn unidentifiable(robot: &Robot, p: ParamId, joints: &[f64], approach: Option<&[i8]>) -> Option<String> {
    let l = p.joint_link()?;
    let dof = robot.dof().max(1);
    let k = robot.links[..l]
        .iter()
        .filter(|x| x.joint != JointKind::Fixed)
        .count();
    let name = &robot.links[l].name;
    match p {
        ParamId::Backlash(_) => {
            let signs: Vec<i8> =
                approach.map_or(Vec::new(), |s| s.iter().skip(k).step_by(dof).copied().collect());
            let (plus, minus) = (
                signs.iter().filter(|s| **s > 0).count(),
                signs.iter().filter(|s| **s < 0).count(),
            );
            if plus == 0 || minus == 0 {
                return Some(format!(
                    "{name}.backlash_deg: every point approached joint {name} from the same side ({} from +, {} \
                     from -, {} without a motion), so its play cannot be told from its offset {name}.theta_deg: \
                     record poses approached from both sides (see the README's protocol)",
                    plus,
                    minus,
                    signs.len() - plus - minus
                ));
            }
            None
        }
        ParamId::Compliance(_) => {
            let kin = Kinematics::new(robot);
            if !kin.has_masses() {
                return Some(format!(
                    "{name}.compliance_deg_per_nm: the model has no masses (mass_kg, com_m) for gravity to act on"
                ));
            }
            let taus: Vec<f64> = joints.chunks(dof).map(|q| kin.gravity_torques(q)[k]).collect();
            let (lo, hi) = taus.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                (a.min(*t), b.max(*t))
            });
            // A spread below a thousandth of the torque (or a micro-N m) is no spread.
            if hi - lo <= 1e-3 * hi.abs().max(lo.abs()) || hi - lo < 1e-6 || hi.is_nan() {
                return Some(format!(
                    "{name}.compliance_deg_per_nm: the gravity torque about joint {name} is the same at every \
                     point ({lo:.4} to {hi:.4} N m), so its compliance cannot be told from its offset \
                     {name}.theta_deg"
                ));
            }
            None
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{Convention, Link};
    use nalgebra::Vector3;

    fn arm(compliance: f64) -> Robot {
        let l = |name: &str, d: f64, a: f64, al: f64, m: f64| Link {
            name: name.into(),
            joint: JointKind::Revolute,
            d,
            theta: 0.1,
            a,
            alpha: al.to_radians(),
            limits: None,
            mass: Some(m),
            com: Some(Vector3::new(-a / 2.0, 0.01, 0.02)),
            backlash: Some(0.006),
            compliance: Some(compliance),
            extra: Default::default(),
        };
        Robot {
            name: "t".into(),
            convention: Convention::Dh,
            links: vec![
                l("j1", 0.3, 0.05, 90.0, 2.0),
                l("j2", 0.0, 0.4, 0.0, 3.0),
                l("j3", 0.02, 0.3, 0.0, 1.0),
            ],
            base_xyz: Vector3::zeros(),
            base_rpy: Vector3::new(0.1, -0.2, 0.3),
            tool: Vector3::new(0.0, 0.0, 0.05),
            has_base: true,
            has_tool: true,
            extra: Default::default(),
        }
    }

    /// The analytic columns of play and compliance against central differences of the measured
    /// point: exact for the play without compliance and for the compliance; within the torque's
    /// own slope (a fraction of a percent) for the play with it.
    #[test]
    fn joint_parameter_columns_match_central_differences() {
        for (compliance, tol) in [(0.0, 1e-7), (3e-4, 1e-2)] {
            let robot = arm(compliance);
            let params: Vec<ParamId> = ParamId::all(&robot)
                .into_iter()
                .filter(|p| !p.is_geometric())
                .collect();
            let plan = ColumnPlan::new(&robot, &params);
            let q = [0.3, -0.7, 0.9];
            let s: [i8; 3] = [1, -1, 1];
            let kin = Kinematics::new(&robot);
            let t = LinkTables::new(&kin, &q, Some(&s));
            let mut buf = crate::PointJacobian::new(robot.links.len());
            kin.jacobian_into_trig(&t.joints, Some(&t.trig), &mut buf);
            let mut cols: Vec<Vector3<f64>> = plan.cols.iter().map(|&c| buf.columns[c]).collect();
            plan.apply(&mut cols, Some(&s), &t.tau, 3, 0);
            for (p, col) in params.iter().zip(&cols) {
                let h = 1e-6;
                let at = |d: f64| {
                    let mut r = robot.clone();
                    p.set(&mut r, p.get(&robot) + d);
                    Kinematics::new(&r).position_measured(&q, Some(&s))
                };
                let fd = (at(h) - at(-h)) / (2.0 * h);
                let scale = fd.norm().max(col.norm()).max(1e-12);
                let tol = if matches!(p, ParamId::Compliance(_)) {
                    1e-6
                } else {
                    tol
                };
                assert!(
                    (fd - col).norm() <= tol * scale + 1e-9,
                    "{}: analytic {col:?}, differences {fd:?}",
                    p.name(&robot)
                );
            }
        }
    }

    #[test]
    fn gravity_torques_are_the_virtual_work_of_the_masses() {
        // tau_k = -dV/dq_k with V = sum m g z_com: central differences of the potential.
        let robot = arm(0.0);
        let kin = Kinematics::new(&robot);
        let q = [0.4, -0.3, 1.1];
        let potential = |q: &[f64]| -> f64 {
            let frames = kin.frames(q);
            robot
                .links
                .iter()
                .zip(&frames)
                .map(|(l, (r, o))| {
                    let p = robot.base_rotation().transpose() * (o + r * l.com.unwrap() - robot.base_xyz);
                    l.mass.unwrap() * crate::kinematics::GRAVITY * p.z
                })
                .sum()
        };
        let tau = kin.gravity_torques(&q);
        for k in 0..3 {
            let h = 1e-6;
            let (mut a, mut b) = (q, q);
            a[k] += h;
            b[k] -= h;
            let fd = -(potential(&a) - potential(&b)) / (2.0 * h);
            assert!(
                (fd - tau[k]).abs() <= 1e-6 * fd.abs().max(1.0),
                "joint {k}: {} vs {fd}",
                tau[k]
            );
        }
    }
}
