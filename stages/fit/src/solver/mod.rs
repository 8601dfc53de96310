//! The sequential convex programming engine: minimise the problem's objective over the box
//! `x in [-1, 1]^P` (bound units). At each iterate the residuals are linearised with the
//! analytic Jacobian and a convex subproblem gives the step:
//! - the quadratic model (`Subproblem::Quadratic`; `Auto`, the default, starts with it): the
//!   loss's exact Hessian in `r` for sum-norm and Huber, Gauss–Newton's for least squares, with
//!   Levenberg–Marquardt damping, a P-variable box QP whatever the number of points; points
//!   sitting at their kink `|r| = 0`, where the norm is not smooth, held as exact cones;
//! - the exact linearised objective as a second-order cone program (`Subproblem::Cone`, or
//!   where `Auto` switches to it), with N cones, inside an infinity-norm trust region.
//!
//! Both subproblems have the same fixed points (the KKT points of the bounded problem), so they
//! reach the same optimum; the quadratic one does it in O(P^3) per iteration after an O(N P^2)
//! accumulation. A step is accepted by the ratio of actual to predicted decrease, and the solve
//! stops when the model predicts a decrease below `ftol` of the objective (a KKT point). The
//! outcome (status, iterations, history) is data; only the binary decides what is fatal.
//!
//! The files, in the order an iteration meets them:
//! - `engine` — the loop, `solve_pinned`: step, checkpoints, stop or accept / reject, jumps;
//! - `state` — `State`, everything a solve carries, and its moves `step`, `accept`, `reject`;
//! - `model` — `ModelCache`, the quadratic model at an iterate, and the curvature it takes
//!   beyond Gauss–Newton's (a secant along a rejected step; Newton's after `CURVED_AFTER`);
//! - `subproblem` — `qp_step`, the quadratic subproblem by its cheapest route first;
//! - `box_qp` — the box QP: Newton inside the box, a primal active-set method;
//! - `kink_cones` — points at their kink as exact cones: the KKT system of a face, Newton on it;
//! - `clarabel_glue` — every clarabel call (box QP, QP with kink cones, the cone subproblem)
//!   and the active-set polish of its answers;
//! - `damping` — `Damping`, the damping rule of the quadratic subproblem;
//! - `strategy` — `Strategy`, the named switches (Newton's models, the cone subproblem, harder
//!   damping, an undamped look, kinks as cones, a wider trust region) and their checkpoints;
//! - `valley_jumps` — cutting a crawl along a curved weak valley short (a weak direction such
//!   as the paper's d2 / alpha3 pair): the leading variable pinned where the valley bottoms
//!   out or on the bound ahead, the rest re-solved, kept only when lower; the pattern move.
//!
//! `Settings::trace` prints the iterations and the switches to stderr.

mod box_qp;
mod clarabel_glue;
mod damping;
mod engine;
mod kink_cones;
mod model;
mod state;
mod strategy;
mod subproblem;
mod valley_jumps;

use nalgebra::DMatrix;
use serde::Serialize;

use crate::problem::Problem;
use engine::solve_pinned;

/// Which convex subproblem each iteration solves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Subproblem {
    /// Quadratic steps while they make progress, then (sum-norm and Huber, up to
    /// `cone_max_points` points) cone steps to finish exactly at kinks where a point is fitted
    /// exactly and the loss is not smooth.
    Auto,
    /// Box-constrained QP on the quadratic model (P variables).
    Quadratic,
    /// Exact linearised objective as an SOCP (P + N or P + 2N variables).
    Cone,
}

/// Solver settings; every field has a default.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// Subproblem form.
    pub subproblem: Subproblem,
    /// Maximum outer (SCP) iterations.
    pub max_iterations: usize,
    /// Stop when the predicted decrease falls below `ftol` times the objective.
    pub ftol: f64,
    /// Stop when the trust radius (in bound units) falls below `xtol`.
    pub xtol: f64,
    /// Initial trust radius, in bound units (1 = a whole bound).
    pub initial_radius: f64,
    /// Largest number of points for which `Auto` finishes with cone steps.
    pub cone_max_points: usize,
    /// Levenberg damping of the quadratic model, relative to its largest curvature.
    pub damping: f64,
    /// Initial Levenberg–Marquardt damping, relative to each diagonal entry.
    pub initial_damping: f64,
    /// Trace the engine's progress on stderr (iterations, strategy switches, subproblem
    /// solves). The binary sets it from `DHCAL_DEBUG`; it shapes no result, so the report and
    /// the provenance leave it out.
    #[serde(skip)]
    pub trace: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            subproblem: Subproblem::Auto,
            max_iterations: 1000,
            ftol: 1e-13,
            xtol: 1e-13,
            initial_radius: 1.0,
            cone_max_points: 0,
            damping: 1e-15,
            initial_damping: 1e-2,
            trace: false,
        }
    }
}

/// Why the engine stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// The predicted decrease of the convex model fell below tolerance: a KKT point.
    Converged,
    /// After 100 accepted steps the objective fell by under 1e-8 of itself over the last ten:
    /// settled along a flat valley (a weak direction), not shown to be a KKT point; the
    /// parameters along that direction may still be moving. The model is usable; the weak
    /// directions in the report say which.
    Settled,
    /// The trust region shrank below `xtol` without further decrease.
    TrustRegionCollapsed,
    /// `max_iterations` reached.
    MaxIterations,
    /// clarabel failed on a subproblem (its status is in `message`).
    SubproblemFailed,
}

/// One accepted or rejected iteration.
#[derive(Debug, Clone, Serialize)]
pub struct Iteration {
    pub iteration: usize,
    /// Identifiability round (the free set is re-decided at each round's solution).
    pub round: usize,
    /// Objective after the iteration (m or m^2).
    pub objective: f64,
    pub predicted_decrease: f64,
    pub actual_decrease: f64,
    pub accepted: bool,
    /// Trust radius used, in bound units.
    pub radius: f64,
}

/// What the engine returns.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub x: Vec<f64>,
    pub status: Status,
    pub message: String,
    pub objective_initial: f64,
    pub objective_final: f64,
    pub iterations: Vec<Iteration>,
    /// The R factor of the problem's identifiability QR ([`Problem::qr`]) at `x` and every
    /// point's distance there, when the last model build (at `x`) formed them: passes over the
    /// points fewer for the caller.
    pub r_factor: Option<DMatrix<f64>>,
    pub distances: Option<Vec<f64>>,
}

/// A predicted change of the objective below this fraction of it (either sign) is rounding in
/// the subproblem's answer, not a sign that the model is wrong: the point is optimal to far
/// better than any use of the result needs (E is compared at 1e-9).
const NEGLIGIBLE: f64 = 1e-10;

/// Minimise the problem's objective over `x in [-1, 1]^P` from `x = 0`.
pub fn solve(problem: &Problem, settings: &Settings) -> Outcome {
    solve_from(problem, settings, vec![0.0; problem.params.len()])
}

/// Minimise from a given start `x0` (clamped into the box).
pub fn solve_from(problem: &Problem, settings: &Settings, x0: Vec<f64>) -> Outcome {
    let free = vec![false; problem.params.len()];
    solve_pinned(problem, settings, x0, &free, true).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trace_setting_stays_out_of_the_report() {
        // fit.json and the provenance serialise the settings: tracing must not change a byte.
        let traced = Settings {
            trace: true,
            ..Settings::default()
        };
        let a = serde_json::to_string(&traced).unwrap();
        assert_eq!(a, serde_json::to_string(&Settings::default()).unwrap());
        assert!(!a.contains("trace"), "{a}");
    }
}
