//! dhcal-model's logic: forward kinematics of a model at one configuration, and `check`, which
//! validates a model and reports its structure: joints, consecutive joint axes that are
//! parallel or nearly so, and the parameter combinations that position-only data can never
//! identify for this model (the structural null space of the position Jacobian over random
//! configurations).

use dhcal_core::identifiability::{split_dependent, svd_summary, EXACT_TOL};
use dhcal_core::{JointKind, Kinematics, Observation, Robot};
use serde::Serialize;
use std::collections::BTreeMap;

/// `fk` output.
#[derive(Debug, Serialize)]
pub struct FkOut {
    pub joints_rad: Vec<f64>,
    /// Measured point in the base frame.
    pub position_m: [f64; 3],
    /// Last link frame with the tool offset applied, 4 rows of 4.
    pub matrix: [[f64; 4]; 4],
}

/// Forward kinematics at `q`.
pub fn fk(robot: &Robot, q: &[f64]) -> FkOut {
    let k = Kinematics::new(robot);
    let m = k.transform(q);
    let mut matrix = [[0.0; 4]; 4];
    for (r, row) in matrix.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    FkOut {
        joints_rad: q.to_vec(),
        position_m: [m[(0, 3)], m[(1, 3)], m[(2, 3)]],
        matrix,
    }
}

/// Two consecutive joints whose axes are parallel or nearly so.
#[derive(Debug, Serialize)]
pub struct ParallelAxes {
    pub joints: [String; 2],
    pub angle_deg: f64,
}

/// One structural null direction.
#[derive(Debug, Serialize)]
pub struct NullDirection {
    /// The parameter that can be held at nominal.
    pub parameter: String,
    /// Its effect equals this combination of identifiable parameters (units of each name);
    /// empty when it does not move the measured point at all.
    pub mimicked_by: BTreeMap<String, f64>,
}

/// `check` output.
#[derive(Debug, Serialize)]
pub struct CheckOut {
    pub name: String,
    pub convention: dhcal_core::Convention,
    pub links: usize,
    pub joints: usize,
    pub joint_names: Vec<String>,
    /// Consecutive joint axes closer than `parallel_tolerance_deg` to parallel.
    pub parallel_axes: Vec<ParallelAxes>,
    pub parallel_tolerance_deg: f64,
    /// Free parameters analysed (the default fit set plus --free, minus --fix).
    pub parameters: Vec<String>,
    /// Structural rank over random configurations.
    pub rank: usize,
    pub configurations: usize,
    /// What position-only data can never identify, each with what mimics it.
    pub unidentifiable: Vec<NullDirection>,
}

/// Validate and analyse `robot` with the fit's free set (`free`, `fix` patterns).
pub fn check(
    robot: &Robot,
    free: &[String],
    fix: &[String],
    configurations: usize,
) -> dhcal_core::Result<CheckOut> {
    let params = dhcal_core::params::resolve_free(robot, free, fix)?;
    let bounds: Vec<f64> = params
        .iter()
        .map(|p| dhcal_core::params::default_bound(*p))
        .collect();
    // Deterministic pseudo-random configurations over the full joint range.
    let mut state = 0x2545F4914F6CDD1Du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let movable: Vec<&dhcal_core::Link> = robot
        .links
        .iter()
        .filter(|l| l.joint != JointKind::Fixed)
        .collect();
    let points: Vec<Observation> = (0..configurations)
        .map(|i| Observation {
            id: format!("{i}"),
            joints_rad: movable
                .iter()
                .map(|l| match l.joint {
                    JointKind::Prismatic => (next() - 0.5) * 0.5,
                    _ => (next() * 2.0 - 1.0) * std::f64::consts::PI,
                })
                .collect(),
            position_m: [0.0; 3],
            sigma_m: None,
            extra: Default::default(),
        })
        .collect();
    let j = dhcal_core::identifiability::scaled_jacobian(robot, &params, &bounds, &points);
    let summary = svd_summary(&j, points.len());
    let split = split_dependent(&j, EXACT_TOL);
    let unidentifiable = split
        .held
        .iter()
        .map(|h| {
            let p = params[h.column];
            let mimicked_by =
                dhcal_core::identifiability::mimicked_by(robot, &params, &bounds, &split.kept, h);
            NullDirection {
                parameter: p.name(robot),
                mimicked_by,
            }
        })
        .collect();

    // Joint axes: axis of a movable link in world coordinates at q = 0 (the angle between
    // consecutive axes does not depend on the configuration of the joints between them).
    let frames = Kinematics::new(robot).frames(&vec![0.0; robot.dof()]);
    let base_r = robot.base_rotation();
    let mut axes = Vec::new();
    for (i, l) in robot.links.iter().enumerate() {
        if l.joint == JointKind::Fixed {
            continue;
        }
        let axis = match robot.convention {
            // DH: joint i turns about z_{i-1}.
            dhcal_core::Convention::Dh => {
                if i == 0 {
                    base_r.column(2).into_owned()
                } else {
                    frames[i - 1].0.column(2).into_owned()
                }
            }
            // MDH: joint i turns about z_i.
            dhcal_core::Convention::Mdh => frames[i].0.column(2).into_owned(),
        };
        axes.push((l.name.clone(), axis));
    }
    let tol = 2.0;
    let parallel_axes = axes
        .windows(2)
        .filter_map(|w| {
            let c = w[0].1.dot(&w[1].1).abs().min(1.0);
            let angle = c.acos().to_degrees();
            (angle < tol).then(|| ParallelAxes {
                joints: [w[0].0.clone(), w[1].0.clone()],
                angle_deg: angle,
            })
        })
        .collect();
    Ok(CheckOut {
        name: robot.name.clone(),
        convention: robot.convention,
        links: robot.links.len(),
        joints: robot.dof(),
        joint_names: movable.iter().map(|l| l.name.clone()).collect(),
        parallel_axes,
        parallel_tolerance_deg: tol,
        parameters: params.iter().map(|p| p.name(robot)).collect(),
        rank: summary.rank,
        configurations,
        unidentifiable,
    })
}
