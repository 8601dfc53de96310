//! dhcal-fit: identify DH deviations from static poses. Given a nominal `dhcal.robot/1` model
//! and `dhcal.observations/1` points it minimises the sum-norm (the paper's Eq. 4), least-squares
//! or Huber objective under exact box bounds with the SCP engine in [`solver`], after holding at
//! nominal every parameter the data cannot see (see [`dhcal_core::identifiability`]), and writes
//! the calibrated model plus a `dhcal.fit/1` report: objective history, per-parameter deviation,
//! bound, standard error, per-point residuals, and the identifiability analysis at the solution.

pub mod problem;
pub mod report;
pub mod solver;

use dhcal_core::identifiability::{split_dependent, EXACT_TOL};
use dhcal_core::{Error, Observation, ParamId, Result, Robot};
use nalgebra::{DMatrix, Vector3};

pub use problem::{Objective, Problem};
pub use report::FitReport;
pub use solver::{Settings, Status, Subproblem};

/// Everything that shapes a fit; the binary fills it from flags.
#[derive(Debug, Clone)]
pub struct FitOptions {
    pub objective: Objective,
    /// Huber threshold (m).
    pub huber_delta_m: f64,
    /// `--free` patterns.
    pub free: Vec<String>,
    /// `--fix` patterns.
    pub fix: Vec<String>,
    /// `--bound KEY=VALUE` flags.
    pub bounds: Vec<String>,
    /// Hold unidentifiable parameters at nominal (default true).
    pub hold_unidentifiable: bool,
    /// `--target-mean-error-m`.
    pub target_mean_error_m: Option<f64>,
    pub settings: Settings,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            objective: Objective::SumNorm,
            huber_delta_m: 0.001,
            free: vec![],
            fix: vec![],
            bounds: vec![],
            hold_unidentifiable: true,
            target_mean_error_m: None,
            settings: Settings::default(),
        }
    }
}

/// The result of a fit: the calibrated model and the report.
#[derive(Debug, Clone)]
pub struct Fit {
    pub calibrated: Robot,
    pub report: FitReport,
    pub status: Status,
    /// Messages for stderr (held parameters, weak directions).
    pub notes: Vec<String>,
}

/// Scaled Jacobian (3N x P) of `params` (scales `scale`) for `robot` at the observed joints.
pub fn scaled_jacobian(
    robot: &Robot,
    params: &[ParamId],
    scale: &[f64],
    points: &[Observation],
) -> DMatrix<f64> {
    let k = dhcal_core::Kinematics::new(robot);
    let nl = robot.links.len();
    let mut buf = dhcal_core::PointJacobian::new(nl);
    let mut j = DMatrix::zeros(3 * points.len(), params.len());
    for (r, o) in points.iter().enumerate() {
        k.jacobian_into(&o.joints_rad, &mut buf);
        for (c, (p, s)) in params.iter().zip(scale).enumerate() {
            let col = buf.columns[p.index(nl)] * *s;
            for a in 0..3 {
                j[(3 * r + a, c)] = col[a];
            }
        }
    }
    j
}

/// Run the whole identification.
pub fn fit(nominal: &Robot, points: &[Observation], opts: &FitOptions) -> Result<Fit> {
    if points.is_empty() {
        return Err(Error::usage("no observation points to fit"));
    }
    let free = problem::resolve_free(nominal, &opts.free, &opts.fix)?;
    let bounds = problem::resolve_bounds(nominal, &free, &opts.bounds)?;
    if !(opts.huber_delta_m.is_finite() && opts.huber_delta_m > 0.0) {
        return Err(Error::usage(
            "--huber-delta-m must be a positive number of metres",
        ));
    }
    let mut notes = Vec::new();

    // 1. Which free parameters can the data see? Decide at the start point (nominal), then
    // again at the solution: a parameter that is exactly dependent at nominal (d3 of the paper's
    // arm, whose axis is parallel to axis 2 only while alpha2 = 0) can become (weakly)
    // identifiable once other parameters moved. Re-solve with the set of the solution until the
    // set no longer changes; exact null directions never move the objective, so this only ever
    // adds parameters the data does see.
    let joints: Vec<f64> = points.iter().flat_map(|o| o.joints_rad.iter().copied()).collect();
    let targets: Vec<Vector3<f64>> = points.iter().map(|o| Vector3::from(o.position_m)).collect();
    let mut at = nominal.clone();
    let mut held: Vec<report::HeldParam>;
    let mut solve_idx: Vec<usize>;
    let mut previous: Option<Vec<usize>> = None;
    let mut rounds = 0;
    let mut history: Vec<solver::Iteration> = Vec::new();
    let mut released: Vec<String> = Vec::new();
    let mut release_all = false;
    let mut phase_a: Option<(Problem, solver::Outcome, Vec<report::HeldParam>, Robot)> = None;
    let (problem, mut outcome) = loop {
        rounds += 1;
        let j = scaled_jacobian(&at, &free, &bounds, points);
        let split = split_dependent(&j, EXACT_TOL);
        if opts.hold_unidentifiable && !release_all {
            solve_idx = split.kept.clone();
            held = split
                .held
                .iter()
                .map(|h| report::HeldParam::new(&at, &free, &bounds, &split.kept, h))
                .collect();
        } else {
            // Everything that moves the point at all.
            let zero: Vec<usize> = split
                .held
                .iter()
                .filter(|h| h.zero_effect)
                .map(|h| h.column)
                .collect();
            solve_idx = (0..free.len()).filter(|i| !zero.contains(i)).collect();
            held = split
                .held
                .iter()
                .filter(|h| h.zero_effect)
                .map(|h| report::HeldParam::new(&at, &free, &bounds, &split.kept, h))
                .collect();
        }
        // Start from the current model: held parameters go back to nominal, which leaves the
        // predicted points unchanged because they only moved along null directions.
        let mut start = nominal.clone();
        for &i in &solve_idx {
            free[i].set(&mut start, free[i].get(&at));
        }
        let problem = Problem {
            nominal: nominal.clone(),
            params: solve_idx.iter().map(|&i| free[i]).collect(),
            scale: solve_idx.iter().map(|&i| bounds[i]).collect(),
            joints: joints.clone(),
            targets: targets.clone(),
            dof: nominal.dof(),
            objective: opts.objective,
            delta: opts.huber_delta_m,
        };
        let x0: Vec<f64> = solve_idx
            .iter()
            .map(|&i| (free[i].get(&start) - free[i].get(nominal)) / bounds[i])
            .collect();
        let outcome = solver::solve_from(&problem, &opts.settings, x0);
        for it in &outcome.iterations {
            let mut it = it.clone();
            it.iteration = history.len() + 1;
            it.round = rounds;
            history.push(it);
        }
        at = problem.robot_at(&outcome.x);
        let stable = previous.as_ref() == Some(&solve_idx);
        previous = Some(solve_idx.clone());
        if release_all {
            if let Some((pa, oa, ha, ra)) = phase_a.take() {
                let converged = matches!(outcome.status, Status::Converged | Status::TrustRegionCollapsed);
                if !converged || outcome.objective_final >= oa.objective_final {
                    notes.push(format!(
                        "the released round ended {:?} at objective {:.9e} (held: {:.9e}); kept the held solution",
                        outcome.status, outcome.objective_final, oa.objective_final
                    ));
                    released.clear();
                    held = ha;
                    at = ra;
                    break (pa, oa);
                }
            }
            break (problem, outcome);
        }
        if rounds >= 5 {
            break (problem, outcome);
        }
        if stable {
            // The held parameters cost nothing unless a bound is active: then moving along a
            // null direction can relieve it, and the true optimum of Eq. 4 needs them.
            let active: Vec<String> = problem
                .params
                .iter()
                .zip(&outcome.x)
                .filter(|(_, x)| x.abs() >= 1.0 - 1e-6)
                .map(|(p, _)| p.name(nominal))
                .collect();
            let movable_held = held.iter().any(|h| !h.mimicked_by.is_empty());
            if active.is_empty() || !movable_held || !opts.hold_unidentifiable {
                break (problem, outcome);
            }
            released = held
                .iter()
                .filter(|h| !h.mimicked_by.is_empty())
                .map(|h| h.name.clone())
                .collect();
            notes.push(format!(
                "bounds active on {}: released {} along their null directions to reach the bounded optimum",
                active.join(", "),
                released.join(", ")
            ));
            release_all = true;
            phase_a = Some((problem, outcome, held.clone(), at.clone()));
        }
    };
    for h in &held {
        notes.push(format!("held at nominal: {} ({})", h.name, h.reason));
    }
    let calibrated = at;
    outcome.iterations = history;
    outcome.objective_initial = problem.value(&vec![0.0; problem.params.len()]);

    // 3. Analyse at the solution.
    let mut report = report::build(
        nominal,
        &calibrated,
        points,
        &free,
        &bounds,
        &problem,
        &outcome,
        held,
        opts,
        &mut notes,
    );
    report.identifiability.released = released;
    Ok(Fit {
        calibrated,
        status: outcome.status,
        report,
        notes,
    })
}
