//! dhcal-fit: identify DH deviations from static poses. Given a nominal `dhcal.robot/1` model
//! and `dhcal.observations/1` points it minimises the sum-norm (the paper's Eq. 4), least-squares
//! or Huber objective under exact box bounds with the SCP engine in [`solver`], after holding at
//! nominal every parameter the data cannot see (see [`dhcal_core::identifiability`]), and writes
//! the calibrated model plus a `dhcal.fit/1` report: objective history, per-parameter deviation,
//! bound, standard error, per-point residuals, and the identifiability analysis at the solution.

pub mod fit_report;
pub mod frame;
pub mod problem;
pub mod solver;

use dhcal_core::identifiability::{
    scaled_jacobian_trig, select_columns, split_dependent_deferring, EXACT_TOL,
};
use dhcal_core::point_table::PointTable;
use dhcal_core::{Error, ParamId, Result, Robot};
use nalgebra::DMatrix;

pub use fit_report::FitReport;
pub use problem::{Objective, Problem};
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
    /// Above this many points the fit first solves an evenly spread subsample (see
    /// [`WARM_FROM`], the default); `usize::MAX` never does.
    pub warm_start_above: usize,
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
            warm_start_above: WARM_FROM,
        }
    }
}

/// The result of a fit: the calibrated model and the report.
#[derive(Debug, Clone)]
pub struct Fit<'a> {
    pub calibrated: Robot,
    /// Borrows the points (their ids) for its per-point residuals.
    pub report: FitReport<'a>,
    pub status: Status,
    /// Messages for stderr (held parameters, weak directions).
    pub notes: Vec<String>,
    /// Why the result cannot be trusted although the solver stopped well (a base pose piled on
    /// its bounds): the binary exits 1 with it.
    pub failure: Option<String>,
}

pub use dhcal_core::identifiability::scaled_jacobian;

/// Size (in bound units) of the deterministic offset from nominal at which the first
/// identifiability decision is taken.
const PROBE: f64 = 0.3;

/// Above twice this many points the first identifiability decision looks at about this many.
const PROBE_POINTS: usize = 256;

/// Above [`WARM_FROM`] points the fit starts on a subsample of about this many. (Smaller is
/// faster on the subsample but lands at a random end of the paper arm's nearly flat d2/d3
/// valley more often, which the full data then has to cross: slower overall.)
const SUBSAMPLE: usize = 4000;

/// Points above which the subsample's solve pays for itself. (At 10 000 points it costs about
/// what it saves, on the peer's two sets −1 and +2 ms of a 24 ms process; at 100 000 it halves
/// the fit.)
pub const WARM_FROM: usize = 4 * SUBSAMPLE;

/// The note for a parameter pinned at its bound.
fn pinned_note(name: &str) -> String {
    format!(
        "{name} pinned at its bound: the data sees it only together with other parameters, \
         which carry the rest of the combination"
    )
}

/// What a run of identifiability rounds ends with.
struct Rounds {
    problem: Problem,
    outcome: solver::Outcome,
    at: Robot,
    held: Vec<fit_report::HeldParam>,
    history: Vec<solver::Iteration>,
    /// R factor of the scaled Jacobian of every free parameter at `at`, when the last round
    /// computed it there.
    r_final: Option<DMatrix<f64>>,
    /// The decision the rounds settled on (its `pinned` are those of `at`).
    decision: Decision,
}

/// What a round decides: the free parameters solved for and those pinned at a bound (indices
/// into the free list, ascending).
#[derive(Debug, Clone, PartialEq)]
struct Decision {
    solve: Vec<usize>,
    pinned: Vec<usize>,
}

/// Identifiability rounds on `points` from `start` (nominal, or a solution on a subsample when
/// `warm`): decide the held set, solve, re-decide at the solution, until the set is stable.
#[allow(clippy::too_many_arguments)]
fn identify(
    nominal: &Robot,
    free: &[ParamId],
    bounds: &[f64],
    points: &PointTable,
    start: &Robot,
    prior: Option<&Decision>,
    opts: &FitOptions,
    notes: &mut Vec<String>,
) -> Rounds {
    let warm = prior.is_some();
    // The point data, shared (not copied) by every round's problem.
    let dof = nominal.dof();
    let joints = points.joints().clone();
    let trig = std::sync::Arc::new(dhcal_core::observations::trig_table(&joints));
    let targets = points.positions().clone();
    let at_bound =
        |r: &Robot, i: usize| (free[i].get(r) - free[i].get(nominal)).abs() >= (1.0 - 1e-3) * bounds[i];
    let mut at = start.clone();
    let mut held: Vec<fit_report::HeldParam>;
    let mut pinned: Vec<usize> = Vec::new();
    let mut previous: Option<Decision> = None;
    let mut rounds = 0;
    let mut history: Vec<solver::Iteration> = Vec::new();
    let mut last: Option<(Problem, solver::Outcome)> = None;
    let mut r_final: Option<DMatrix<f64>> = None;
    let qr_columns = std::sync::Arc::new(problem::QrColumns {
        params: free.to_vec(),
        scale: bounds.to_vec(),
    });
    // The last solve's factor at its solution, when its last model build formed it.
    let mut r_at_solution: Option<DMatrix<f64>> = None;
    let (problem, outcome) = loop {
        rounds += 1;
        // Candidate columns: not pinned; parameters on a bound last, and deferred in the column
        // selection, so that they are the ones found dependent (and pinned) when a group has a
        // member off its bound, whatever their column norms.
        let mut order: Vec<usize> = (0..free.len()).filter(|i| !pinned.contains(i)).collect();
        order.sort_by_key(|&i| (at_bound(&at, i), i));
        let params_o: Vec<ParamId> = order.iter().map(|&i| free[i]).collect();
        let bounds_o: Vec<f64> = order.iter().map(|&i| bounds[i]).collect();
        // The first decision is taken next to nominal rather than at it: a nominal model is
        // often a special point (parallel axes with alpha = 0) where a parameter is dependent
        // only by accident, and deciding there costs a whole extra round once it moves.
        let probe = if rounds == 1 && !warm {
            let mut r = nominal.clone();
            for (k, (pid, b)) in free.iter().zip(bounds).enumerate() {
                let sign = if (k * 7 + 3) % 5 < 2 { -1.0 } else { 1.0 };
                pid.set(&mut r, pid.get(nominal) + PROBE * sign * b);
            }
            r
        } else {
            at.clone()
        };
        // Warm (from a subsample's solution): the subsample's decision is taken over as it
        // stands and the next round checks it at the full solution, one pass over every point
        // fewer. The held parameters are at nominal there already.
        let (solve_idx, split) = if let (1, Some(d)) = (rounds, prior) {
            pinned = d.pinned.clone();
            for &i in &pinned {
                notes.push(pinned_note(&free[i].name(nominal)));
            }
            held = Vec::new();
            previous = Some(d.clone());
            (d.solve.clone(), None)
        } else {
            // One pass over the points for every free parameter; the candidates' R factor is that
            // of the selected columns of this one (J[:, o] = Q R[:, o]).
            // The first decision (at the probe, not at a solution) looks at an evenly spread
            // subset of the points: exact dependencies are geometric, not statistical, and the
            // next round checks the decision on every point at the solution anyway.
            let r_full = if rounds == 1 && !warm && points.len() > 2 * PROBE_POINTS {
                let stride = points.len().div_ceil(PROBE_POINTS);
                let mut j = Vec::new();
                let mut t = Vec::new();
                let mut s = Vec::new();
                for k in (0..points.len()).step_by(stride) {
                    j.extend_from_slice(&joints[k * dof..(k + 1) * dof]);
                    t.extend_from_slice(&trig[k * dof..(k + 1) * dof]);
                    if let Some(a) = points.approach_of(k) {
                        s.extend_from_slice(a);
                    }
                }
                let s = points.approach().map(|_| s.as_slice());
                scaled_jacobian_trig(&probe, free, bounds, &j, &t, s)
            } else {
                if opts.settings.trace {
                    eprintln!(
                        "identifiability QR at the solution: {}",
                        if r_at_solution.is_some() {
                            "from the last model build"
                        } else {
                            "a pass of its own"
                        }
                    );
                }
                r_at_solution.take().unwrap_or_else(|| {
                    let s = points.approach().map(|a| a.as_slice());
                    scaled_jacobian_trig(&probe, free, bounds, &joints, &trig, s)
                })
            };
            let j = select_columns(&r_full, &order);
            let deferred: Vec<bool> = order.iter().map(|&i| at_bound(&at, i)).collect();
            let split = split_dependent_deferring(&j, EXACT_TOL, &deferred);
            let mut solve_idx: Vec<usize>;
            if opts.hold_unidentifiable {
                solve_idx = split.kept.iter().map(|&k| order[k]).collect();
                held = Vec::new();
                for h in &split.held {
                    let i = order[h.column];
                    if !h.zero_effect && at_bound(&at, i) && (rounds > 1 || warm) {
                        pinned.push(i);
                        notes.push(pinned_note(&free[i].name(nominal)));
                    } else {
                        let kept_o: Vec<usize> = split.kept.clone();
                        held.push(fit_report::HeldParam::new(&at, &params_o, &bounds_o, &kept_o, h));
                    }
                }
            } else {
                solve_idx = split.kept.iter().map(|&k| order[k]).collect();
                held = Vec::new();
                for h in &split.held {
                    if h.zero_effect {
                        held.push(fit_report::HeldParam::new(
                            &at,
                            &params_o,
                            &bounds_o,
                            &split.kept,
                            h,
                        ));
                    } else {
                        solve_idx.push(order[h.column]);
                    }
                }
            }
            solve_idx.sort_unstable();
            pinned.sort_unstable();
            if opts.settings.trace {
                let nm = |v: &[usize]| {
                    v.iter()
                        .map(|&i| free[i].name(nominal))
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                eprintln!(
                    "round {rounds} decision: solve [{}] pinned [{}] held [{}]",
                    nm(&solve_idx),
                    nm(&pinned),
                    held.iter().map(|h| h.name.clone()).collect::<Vec<_>>().join(" ")
                );
            }
            // The same decision as the round before, taken at its solution: that solution stands,
            // and the analysis at it (`r_full`) goes to the report.
            let key = Decision {
                solve: solve_idx.clone(),
                pinned: pinned.clone(),
            };
            if previous.as_ref() == Some(&key) {
                if let Some((problem, outcome)) = last.take() {
                    r_final = Some(r_full);
                    break (problem, outcome);
                }
            }
            previous = Some(key);
            (solve_idx, Some(split))
        };
        // The anchor: nominal with pinned parameters on their bounds (exactly).
        let mut anchor = nominal.clone();
        for &i in &pinned {
            let dev = free[i].get(&at) - free[i].get(nominal);
            let nom = free[i].get(nominal);
            free[i].set(
                &mut anchor,
                free[i].within_bound(nom, bounds[i], nom + bounds[i].copysign(dev)),
            );
        }
        let problem = Problem {
            nominal: anchor,
            params: solve_idx.iter().map(|&i| free[i]).collect(),
            scale: solve_idx.iter().map(|&i| bounds[i]).collect(),
            joints: joints.clone(),
            trig: trig.clone(),
            targets: targets.clone(),
            approach: points.approach().cloned(),
            dof,
            objective: opts.objective,
            delta: opts.huber_delta_m,
            // The decision at this round's solution factors every free column there: the
            // solver may form that factor in its last model build (see `Outcome::r_factor`).
            qr: Some(qr_columns.clone()),
        };
        // Start from the current values of the solved parameters. A held parameter goes back
        // to nominal; its current deviation is handed to the kept parameters that mimic it
        // (J_h = sum_k c_k J_k in scaled columns), so the predicted points barely move and the
        // new round starts next to the optimum.
        let mut x0: Vec<f64> = solve_idx
            .iter()
            .map(|&i| (free[i].get(&at) - free[i].get(nominal)) / bounds[i])
            .collect();
        // (A warm first round has no split: the held parameters are at nominal already.)
        if let Some(split) = &split {
            for h in &split.held {
                let i = order[h.column];
                let xh = (free[i].get(&at) - free[i].get(nominal)) / bounds[i];
                if h.zero_effect || pinned.contains(&i) || xh == 0.0 || !opts.hold_unidentifiable {
                    continue;
                }
                for (k, c) in split.kept.iter().zip(&h.combination) {
                    if let Some(pos) = solve_idx.iter().position(|&s| s == order[*k]) {
                        x0[pos] += c * xh;
                    }
                }
            }
        }
        // Later rounds start next to the optimum: little damping.
        let mut settings = opts.settings.clone();
        if rounds > 1 || warm {
            settings.initial_damping = settings.initial_damping.min(1e-6);
        }
        let mut outcome = solver::solve_from(&problem, &settings, x0);
        r_at_solution = outcome.r_factor.take();
        for it in &outcome.iterations {
            let mut it = it.clone();
            it.iteration = history.len() + 1;
            it.round = rounds;
            history.push(it);
        }
        at = problem.robot_at(&outcome.x);
        if opts.settings.trace {
            eprintln!(
                "round {rounds} solved: E {:.10} at bound [{}]",
                outcome.objective_final,
                (0..free.len())
                    .filter(|&i| at_bound(&at, i))
                    .map(|i| free[i].name(nominal))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
        }
        if rounds >= 6 {
            break (problem, outcome);
        }
        last = Some((problem, outcome));
    };
    Rounds {
        problem,
        outcome,
        at,
        held,
        decision: previous.expect("every round decides"),
        history,
        r_final,
    }
}

/// Where the rounds on `points` start: nominal for a small set; for a large one the solution
/// (and decision) on an evenly spread subsample of about `SUBSAMPLE` points (every k-th), whose
/// optimum is next to the full one, so that the full data are passed over a few times only.
fn warm_start(
    nominal: &Robot,
    free: &[ParamId],
    bounds: &[f64],
    points: &PointTable,
    opts: &FitOptions,
) -> (Robot, Option<Decision>) {
    if points.len() <= opts.warm_start_above {
        return (nominal.clone(), None);
    }
    let stride = points.len().div_ceil(SUBSAMPLE);
    let sub = points.every(stride);
    let r = identify(nominal, free, bounds, &sub, nominal, None, opts, &mut Vec::new());
    (r.at, Some(r.decision))
}

/// Run the whole identification.
pub fn fit<'a>(nominal: &Robot, points: &'a PointTable, opts: &FitOptions) -> Result<Fit<'a>> {
    if points.is_empty() {
        return Err(Error::usage("no observation points to fit"));
    }
    if points.dof() != nominal.dof() {
        return Err(Error::usage(format!(
            "the points have {} joint values each, the model {} movable links",
            points.dof(),
            nominal.dof()
        )));
    }
    let free = problem::resolve_free(nominal, &opts.free, &opts.fix)?;
    if free.is_empty() {
        return Err(Error::usage(
            "--free and --fix leave no parameter to fit (see dhcal-fit --help for their precedence)",
        ));
    }
    let bounds = problem::resolve_bounds(nominal, &free, &opts.bounds)?;
    if !(opts.huber_delta_m.is_finite() && opts.huber_delta_m > 0.0) {
        return Err(Error::usage(
            "--huber-delta-m must be a positive number of metres",
        ));
    }
    let mut notes = Vec::new();
    // Joint parameters these points cannot see (a play approached from one side only, a
    // compliance under a constant torque) are held at nominal and named.
    let (free, bounds, unseen) = screen_joint_params(nominal, free, bounds, points);
    if free.is_empty() {
        return Err(Error::usage(format!(
            "no parameter left to fit: {}",
            unseen
                .iter()
                .map(|h| h.reason.as_str())
                .collect::<Vec<_>>()
                .join("; ")
        )));
    }
    for h in &unseen {
        notes.push(format!("held at nominal: {}", h.reason));
    }
    // A play or compliance cannot go below 0: its box `[max(0, v - b), v + b]` is solved about
    // its centre (the solver's boxes are symmetric), from a model with it there.
    let (centre, half) = joint_boxes(nominal, &free, &bounds);
    let (nominal_in, bounds_in) = (nominal, &bounds);
    let (nominal, bounds) = (&centre, half);

    // 1. Which free parameters can the data see? Decide at the start point (nominal), then
    // again at each solution, until the set is stable:
    // - a parameter exactly dependent at nominal (d3 of the paper's arm, whose axis is parallel
    //   to axis 2 only while alpha2 = 0) can become (weakly) identifiable once others moved;
    // - a solved parameter that ends on its bound while it belongs to a null group (its effect
    //   can also be produced by other parameters) is *pinned* at that bound and a group member
    //   off its bound is solved for instead. Without this, holding the group at nominal would
    //   cap the combination the data sees at one parameter's bound, and the bounded optimum of
    //   Eq. 4 would be missed; with it the problem stays non-degenerate.
    // Large sets start from a subsample's solution and decision (see `warm_start`).
    let (start, prior) = warm_start(nominal, &free, &bounds, points, opts);
    let Rounds {
        problem,
        mut outcome,
        at,
        held,
        decision,
        history,
        r_final,
    } = identify(
        nominal,
        &free,
        &bounds,
        points,
        &start,
        prior.as_ref(),
        opts,
        &mut notes,
    );
    for h in &held {
        notes.push(format!("held at nominal: {} ({})", h.name, h.reason));
    }
    // A joint parameter the rounds held goes back to its own nominal value, not its box's centre.
    let mut calibrated = at;
    for h in &held {
        if let Some(p) = free
            .iter()
            .find(|p| !p.is_geometric() && p.name(nominal) == h.name)
        {
            p.set(&mut calibrated, p.get(nominal_in));
        }
    }
    let mut held = held;
    held.extend(unseen);
    let nominal = nominal_in;
    outcome.iterations = history;
    // (`objective_initial`, at nominal, is the report's: it has the distances there anyway.)
    // 3. Analyse at the solution.
    let distances_at_solution = outcome.distances.take();
    let mut report = fit_report::build(
        nominal,
        &calibrated,
        points,
        &free,
        &bounds,
        &problem,
        &outcome,
        held,
        r_final,
        distances_at_solution,
        opts,
        &mut notes,
    );
    // A joint parameter's box is [max(0, v - b), v + b]: its bound as given, and on it only at
    // the top (at 0 a play or compliance is simply absent).
    for r in report.parameters.iter_mut() {
        if let Some(i) = free
            .iter()
            .position(|p| !p.is_geometric() && p.name(nominal) == r.name)
        {
            let p = free[i];
            let [_, hi] = p.range(p.get(nominal), bounds_in[i]);
            r.bound = p.display(bounds_in[i]);
            r.at_bound = r.status == "fitted" && p.get(&calibrated) >= hi * (1.0 - 1e-6);
        }
    }
    // A point too far off for floating point (a position of 1e308 m) makes the objective
    // overflow; nothing about such a fit means anything.
    if let Some(i) = report.residuals.before_m.iter().position(|d| !d.is_finite()) {
        return Err(Error::Input {
            file: String::new(),
            location: format!("field points[{i}].position_m (id {:?})", points.id(i)),
            message: format!(
                "its distance from the nominal model's prediction is not a finite number \
                 (position {:?} m for joints {:?}): expected a position in metres within reach",
                points.positions()[i].as_slice(),
                &points.joints()[i * points.dof()..(i + 1) * points.dof()]
            ),
        });
    }
    report.identifiability.pinned_at_bound = decision.pinned.iter().map(|&i| free[i].name(nominal)).collect();
    let (mut outliers, rule) = frame::outliers(&report.residuals.after_m, report.identifiability.rank);
    // Gross errors are a few points; when more than a tenth are beyond the scale, the residuals
    // have two levels, which is a systematic error the model does not describe (gear play, a
    // recording of another kind), not outliers to drop.
    let mut systematic = None;
    if outliers.len() > 1 && outliers.len() * 10 > points.len() {
        systematic = Some(format!(
            "{} of {} points have a residual above {:.3} mm (5 robust sigmas of {:.3} mm): too many \
             to be outliers; the residuals are not of one noise level, a systematic error the model \
             does not describe (joint backlash, compliance, a wrong pairing?)",
            outliers.len(),
            points.len(),
            rule.threshold_mm,
            rule.robust_sigma_mm
        ));
        outliers.clear();
    }
    if !outliers.is_empty() {
        let worst: Vec<String> = outliers
            .iter()
            .map(|&i| format!("{} ({:.1} mm)", points.id(i), report.residuals.after_m[i] * 1e3))
            .collect();
        notes.push(format!(
            "outliers: {} of {} points have a residual above {:.3} mm (5 x the robust sigma {:.3} mm): {}; \
             --reject-outliers refits without them",
            outliers.len(),
            points.len(),
            rule.threshold_mm,
            rule.robust_sigma_mm,
            worst.join(", ")
        ));
    }
    report.outliers = outliers.iter().map(|&i| points.id(i)).collect();
    report.outlier_rule = rule;
    let failure = bound_failure(&report, points.frame());
    report.warnings = warnings(nominal, &report);
    report.warnings.extend(beyond_limits(nominal, points));
    report.warnings.extend(systematic);
    for w in &report.warnings {
        notes.push(format!("warning: {w}"));
    }
    Ok(Fit {
        calibrated,
        status: outcome.status,
        report,
        notes,
        failure,
    })
}

/// The free parameters without the joint parameters these points cannot identify (see
/// [`dhcal_core::joint_errors::unidentifiable`]), their bounds, and those held, with why.
fn screen_joint_params(
    nominal: &Robot,
    free: Vec<ParamId>,
    bounds: Vec<f64>,
    points: &PointTable,
) -> (Vec<ParamId>, Vec<f64>, Vec<fit_report::HeldParam>) {
    let mut kept = (Vec::new(), Vec::new());
    let mut held = Vec::new();
    let approach = points.approach().map(|a| a.as_slice());
    for (p, b) in free.into_iter().zip(bounds) {
        match dhcal_core::joint_errors::unidentifiable(nominal, p, points.joints(), approach) {
            Some(reason) => held.push(fit_report::HeldParam {
                name: p.name(nominal),
                reason,
                mimicked_by: Default::default(),
            }),
            None => {
                kept.0.push(p);
                kept.1.push(b);
            }
        }
    }
    (kept.0, kept.1, held)
}

/// The model with every free joint parameter whose box is cut at 0 at that box's centre, and
/// the half-widths the solver sees (the bounds as given for every other parameter).
fn joint_boxes(nominal: &Robot, free: &[ParamId], bounds: &[f64]) -> (Robot, Vec<f64>) {
    let mut centre = nominal.clone();
    let mut half = bounds.to_vec();
    for (k, p) in free.iter().enumerate() {
        let v = p.get(nominal);
        let [lo, hi] = p.range(v, bounds[k]);
        if !p.is_geometric() && lo > v - bounds[k] {
            p.set(&mut centre, 0.5 * (lo + hi));
            half[k] = 0.5 * (hi - lo);
        }
    }
    (centre, half)
}

/// A base-frame fit whose base pose ends on a bound: the data put the robot farther from its
/// nominal base than the bounds allow, so every other parameter was bent to make up for it.
fn bound_failure(report: &FitReport, frame: dhcal_core::observations::Frame) -> Option<String> {
    let on: Vec<&str> = report
        .parameters
        .iter()
        .filter(|p| p.at_bound && p.status != "held" && p.name.starts_with("base."))
        .map(|p| p.name.as_str())
        .collect();
    if on.is_empty() || frame == dhcal_core::observations::Frame::Measurement {
        return None;
    }
    Some(format!(
        "{} ended on {} bound: the base pose the data need lies beyond the box, and the other \
         parameters were bent to make up for it (the result is not a calibration). If the positions \
         are in a tracker's frame, give the observations \"frame\": \"measurement\" (dhcal-fit then \
         registers the base in closed form, unbounded); else widen the box (--bound 'base.*_m=0.5' \
         --bound 'base.*_deg=30')",
        on.join(", "),
        if on.len() == 1 { "its" } else { "their" }
    ))
}

/// What looks wrong without being certainly wrong: most fitted parameters on their bounds, and
/// angles of the model that look like radians written as degrees.
fn warnings(nominal: &Robot, report: &FitReport) -> Vec<String> {
    let mut out = Vec::new();
    let fitted: Vec<&fit_report::ParamReport> = report
        .parameters
        .iter()
        .filter(|p| p.status == "fitted")
        .collect();
    let on = fitted.iter().filter(|p| p.at_bound).count();
    if fitted.len() >= 4 && 2 * on > fitted.len() {
        out.push(format!(
            "{on} of {} fitted parameters ended on their bounds: the nominal model is far from the \
             data (a wrong unit or a wrong nominal value?) or the bounds are too tight",
            fitted.len()
        ));
    }
    let radians = [
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::PI,
        std::f64::consts::FRAC_PI_4,
    ];
    for l in &nominal.links {
        for (field, v) in [("alpha_deg", l.alpha), ("theta_deg", l.theta)] {
            let deg = v.to_degrees().abs();
            if radians.iter().any(|r| deg > 0.5 && (deg - r).abs() < 1e-3) {
                out.push(format!(
                    "{}.{field} is {:.4} degrees, which is {} in radians: is it an angle in \
                     radians written as degrees?",
                    l.name,
                    v.to_degrees(),
                    if (deg - std::f64::consts::PI).abs() < 1e-3 {
                        "pi"
                    } else if (deg - std::f64::consts::FRAC_PI_2).abs() < 1e-3 {
                        "pi/2"
                    } else {
                        "pi/4"
                    }
                ));
            }
        }
    }
    out
}

/// Points whose joint values lie outside the model's joint limits (a reading of another joint,
/// a wrong zero, or a unit), named (the first five) in one warning.
fn beyond_limits(nominal: &Robot, points: &PointTable) -> Option<String> {
    let limits: Vec<(usize, &str, [f64; 2])> = nominal
        .links
        .iter()
        .filter(|l| l.joint != dhcal_core::JointKind::Fixed)
        .enumerate()
        .filter_map(|(k, l)| l.limits.map(|lim| (k, l.name.as_str(), lim)))
        .collect();
    if limits.is_empty() {
        return None;
    }
    let dof = points.dof();
    let mut named = Vec::new();
    let mut count = 0;
    for i in 0..points.len() {
        let q = &points.joints()[i * dof..(i + 1) * dof];
        // (A reading a hair beyond a limit is the encoder's, not a mistake.)
        if let Some(&(k, name, [lo, hi])) = limits.iter().find(|(k, _, [lo, hi])| {
            let slack = 1e-6 * (hi - lo).abs().max(1.0);
            q[*k] < lo - slack || q[*k] > hi + slack
        }) {
            count += 1;
            if named.len() < 5 {
                named.push(format!(
                    "{} ({name} = {} outside [{lo}, {hi}])",
                    points.id(i),
                    q[k]
                ));
            }
        }
    }
    (count > 0).then(|| {
        format!(
            "{count} of {} points have a joint value outside the model's limits (rad, m): {}{}",
            points.len(),
            named.join(", "),
            if count > named.len() { ", ..." } else { "" }
        )
    })
}
