//! The state of one solve (`State`) and its three moves: `step` (the subproblem's answer and
//! its predicted decrease at the iterate), `accept` (move there) and `reject` (learn from the
//! refusal: a secant along the step or more damping). The loop that drives them is
//! `engine::solve_pinned`; the strategy switches between them are in `strategy`.

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};

use super::box_qp::box_qp;
use super::clarabel_glue::cone_step;
use super::damping::Damping;
use super::model::{
    add_residual_curvature, add_secant_curvature, model_cache_of, ModelCache, SECANTS_PER_MODEL,
};
use super::strategy::Strategy;
use super::subproblem::{linear_model_value, qp_step};
use super::{Iteration, Outcome, Settings, Status, Subproblem};
use crate::problem::{AtSolution, Objective, Problem};

/// Records in the objective history (the start, each accepted step, each jump taken) after
/// which a solve whose objective no longer falls has settled (see `Status::Settled`): a healthy
/// solve converges well within them.
const SETTLED_AFTER: usize = 100;

/// Everything one solve carries from iteration to iteration.
pub(super) struct State<'a> {
    pub problem: &'a Problem,
    pub settings: &'a Settings,
    /// Variables held where the start has them.
    pub pinned: &'a [bool],
    /// Whether valley jumps are tried (not inside a jump's own sub-solve).
    pub jumps: bool,
    /// The iterate, in bound units, and the objective there; `f0` at the start.
    pub x: Vec<f64>,
    pub f: f64,
    pub f0: f64,
    /// The subproblem solved now: `Quadratic` or `Cone` (never `Auto`).
    pub mode: Subproblem,
    /// Whether `Auto` may switch to `Cone` (not least squares, few enough points).
    pub cone_allowed: bool,
    /// The cone subproblem's trust radius, in bound units.
    pub radius: f64,
    pub damping: Damping,
    /// The quadratic model at `x`, once built; the residuals and Jacobian at `x` for `Cone`.
    pub model_cache: Option<ModelCache>,
    pub cone_cache: Option<(DVector<f64>, DMatrix<f64>)>,
    /// Far from the optimum (the first round, from nominal) the sum-norm model's missing radial
    /// curvature makes it promise more than the whole objective: the models majorise the norms
    /// until an accepted step gains less than a quarter.
    pub majorize: bool,
    /// Whether the models hold the points at their kink as exact cones (see `kink_cones`).
    pub use_kinks: bool,
    /// Whether the models carry the residuals' own curvature (see `model::CURVED_AFTER`).
    pub curved: bool,
    /// Secant corrections the current model may still take (see `model::add_secant_curvature`).
    pub secants_left: usize,
    /// The active set of the last quadratic step (-1 lower, +1 upper, 0 free), its warm start.
    pub guess: Vec<i8>,
    /// Clearly negative predictions in a row.
    pub negative_in_a_row: usize,
    /// The objective after each accepted step or jump (with the start's).
    pub history: Vec<f64>,
    /// The last accepted step, for the pattern move.
    pub last_step: Option<Vec<f64>>,
    /// The last accepted points (and the one the first of them stepped from) with their
    /// objective, and the bounds a jump failed at.
    pub trail: Vec<(Vec<f64>, f64)>,
    pub failed: Vec<(usize, f64)>,
    pub jumps_left: usize,
    /// The answers of the pinned sub-solves taken: (variable pinned, point, objective), points
    /// on the valley floor.
    pub floor: Vec<(usize, Vec<f64>, f64)>,
    /// The identifiability QR's factor and the distances at x, when a model build there formed
    /// them; and whether the next build is expected to be the last (the step before converged
    /// quadratically), so that it forms them too. A sub-solve's, when its answer is taken, is
    /// the solve's at that point.
    pub end_at_x: Option<AtSolution>,
    pub expect_last: bool,
    /// (Once per solve: a build that was not the last after all cost the factor's work for
    /// nothing, about what the pass it spares costs.)
    pub qr_tries: usize,
    pub last_predicted: f64,
    pub iterations: Vec<Iteration>,
    pub status: Status,
    pub message: String,
}

impl<'a> State<'a> {
    /// The state at `x0` (clamped into the box), with the quadratic engine's first model built:
    /// its value is the objective at x (to the bit), one pass over the points fewer than
    /// evaluating it apart.
    pub fn new(
        problem: &'a Problem,
        settings: &'a Settings,
        x0: Vec<f64>,
        pinned: &'a [bool],
        jumps: bool,
    ) -> Self {
        let p = problem.params.len();
        let x: Vec<f64> = x0.into_iter().map(|v| v.clamp(-1.0, 1.0)).collect();
        let majorize = settings.initial_damping > 1e-4;
        let mut model_cache: Option<ModelCache> = None;
        let f0 = if p > 0 && settings.subproblem != Subproblem::Cone {
            let (m, kinks) = problem.quad_model_split(&x, 0.0, majorize);
            let cache = model_cache_of(problem, settings, m, kinks);
            let v = cache.value;
            model_cache = Some(cache);
            v
        } else {
            problem.value(&x)
        };
        State {
            problem,
            settings,
            pinned,
            jumps,
            x,
            f: f0,
            f0,
            mode: match settings.subproblem {
                Subproblem::Cone => Subproblem::Cone,
                _ => Subproblem::Quadratic,
            },
            cone_allowed: problem.objective != Objective::LeastSquares
                && problem.len() <= settings.cone_max_points,
            radius: settings.initial_radius,
            damping: Damping::new(settings.initial_damping),
            model_cache,
            cone_cache: None,
            majorize,
            use_kinks: false,
            curved: false,
            secants_left: SECANTS_PER_MODEL,
            guess: Vec::new(),
            negative_in_a_row: 0,
            history: vec![f0],
            last_step: None,
            trail: Vec::new(),
            failed: Vec::new(),
            jumps_left: 10,
            floor: Vec::new(),
            end_at_x: None,
            expect_last: false,
            qr_tries: 1,
            last_predicted: f64::INFINITY,
            iterations: Vec::new(),
            status: Status::MaxIterations,
            message: format!("stopped after {} iterations", settings.max_iterations),
        }
    }

    /// The box of the step: the bounds less the iterate, pinned variables closed, and for the
    /// cone subproblem the trust region.
    pub fn step_box(&self) -> (Vec<f64>, Vec<f64>) {
        let region = if self.mode == Subproblem::Cone {
            self.radius
        } else {
            f64::INFINITY
        };
        let lo: Vec<f64> = self
            .x
            .iter()
            .zip(self.pinned)
            .map(|(xi, &pin)| if pin { 0.0 } else { (-1.0 - xi).max(-region) })
            .collect();
        let hi: Vec<f64> = self
            .x
            .iter()
            .zip(self.pinned)
            .map(|(xi, &pin)| if pin { 0.0 } else { (1.0 - xi).min(region) })
            .collect();
        (lo, hi)
    }

    /// Build the quadratic model at `x` (iteration `it`), forming the identifiability QR's
    /// factor too when this build is expected to be the last.
    fn build_model(&mut self, it: usize) {
        let problem = self.problem;
        let threshold = if self.use_kinks {
            problem.kink_threshold(&self.x)
        } else {
            0.0
        };
        let with_qr =
            self.expect_last && self.qr_tries > 0 && self.end_at_x.is_none() && problem.qr.is_some();
        let (m, kinks, r) = problem.quad_model_qr(&self.x, threshold, self.majorize, with_qr);
        if r.is_some() {
            self.qr_tries -= 1;
            if self.settings.trace {
                eprintln!("model build {it} forms the identifiability QR's factor too");
            }
            self.end_at_x = r;
        }
        let mut cache = model_cache_of(problem, self.settings, m, kinks);
        if self.curved {
            add_residual_curvature(&mut cache.hessian, &problem.residual_curvature(&self.x));
        }
        self.model_cache = Some(cache);
    }

    /// The step: the subproblem's answer in the box `lo..hi` and the decrease its model
    /// predicts; `Err` when clarabel fails on it.
    pub fn step(&mut self, it: usize, lo: &[f64], hi: &[f64]) -> Result<(Vec<f64>, f64), String> {
        let (problem, settings) = (self.problem, self.settings);
        match self.mode {
            Subproblem::Quadratic | Subproblem::Auto => {
                if self.model_cache.is_none() {
                    self.build_model(it);
                }
                let ModelCache {
                    gradient: g,
                    hessian: h,
                    kinks,
                    ..
                } = self.model_cache.as_ref().expect("model");
                let hd = self.damping.apply(h);
                let s = qp_step(&hd, g, kinks, lo, hi, &mut self.guess, settings.trace)?;
                let sv = DVector::from_column_slice(&s);
                let mut pred = -(g.dot(&sv) + 0.5 * sv.dot(&(h * &sv)));
                for (r, jk) in kinks {
                    pred += r.norm() - (r + jk * &sv).norm();
                }
                Ok((s, pred))
            }
            Subproblem::Cone => {
                if self.cone_cache.is_none() {
                    self.cone_cache = Some(problem.jacobian(&self.x));
                }
                let (r, J) = self.cone_cache.as_ref().expect("jacobian");
                let s = if problem.objective == Objective::LeastSquares {
                    // Least squares: the convex subproblem is the Gauss-Newton QP.
                    let g = 2.0 * J.tr_mul(r);
                    let h = 2.0 * J.tr_mul(J);
                    box_qp(&h, &g, lo, hi, settings.trace)
                } else {
                    cone_step(problem.objective, problem.delta, r, J, lo, hi)
                }?;
                let p = problem.params.len();
                let m0 = linear_model_value(problem.objective, problem.delta, r, J, &vec![0.0; p]);
                let m1 = linear_model_value(problem.objective, problem.delta, r, J, &s);
                Ok((s, m0 - m1))
            }
        }
    }

    /// Whether a point sits at its kink at x: known from the model built there, if any.
    pub fn has_kink(&self) -> bool {
        self.model_cache
            .as_ref()
            .map_or_else(|| self.problem.has_kink(&self.x), |m| m.kink_at)
    }

    /// The trace line of iteration `it`'s step.
    pub fn trace_step(&self, it: usize, predicted: f64, step_norm: f64) {
        let (mode, f, mu) = (self.mode, self.f, self.damping.mu);
        eprintln!(
            "it {it} mode {mode:?} f {f:.12e} pred {predicted:.3e} |s| {step_norm:.3e} mu {mu:.1e} x {:?} kinks {}",
            self.x.iter().map(|v| (v * 1e4).round() / 1e4).collect::<Vec<_>>(),
            self.model_cache.as_ref().map_or(0, |m| m.kinks.len())
        );
    }

    /// Whether the predicted decrease says the iterate is optimal (below `ftol` of the
    /// objective, or no step at all), if no strategy checkpoint says otherwise.
    pub fn small(&self, predicted: f64, step_norm: f64) -> bool {
        let enough = predicted > self.settings.ftol * self.f.abs().max(f64::MIN_POSITIVE);
        !enough || step_norm == 0.0
    }

    /// Record iteration `it`.
    pub fn record(&mut self, it: usize, objective: f64, predicted: f64, actual: f64, accepted: bool) {
        self.iterations.push(Iteration {
            iteration: it,
            round: 1,
            objective,
            predicted_decrease: predicted,
            actual_decrease: actual,
            accepted,
            radius: self.radius,
        });
    }

    /// Stop with `status`.
    pub fn stop(&mut self, status: Status, message: String) {
        self.status = status;
        self.message = message;
    }

    /// A rejected step of the quadratic subproblem (`f_trial` the objective at its end): the
    /// curvature the objective shows along it goes into the model, or the damping grows.
    /// Returns the strategy switch a failing quadratic model calls for.
    pub fn reject(&mut self, step: &[f64], f_trial: f64) -> Option<Strategy> {
        // (Newton's model has the curvature already: what rejects its steps is the valley's
        // higher orders, damping's business; a secant there only shortens the next step of
        // this model and leaves the damping low for the next, the same long step rejected
        // again.)
        let secant_allowed = self.secants_left > 0 && !self.curved;
        if let Some(cache) = self.model_cache.as_mut().filter(|_| secant_allowed) {
            // A rejected step along which the objective is more curved than the model says
            // (Gauss-Newton's model misses the residuals' second-order term, which dominates
            // the tiny curvature of a weak valley): the measured curvature along the step goes
            // into the model, and the next solve, at the same damping, lands near the minimum
            // along it. Only this model's: the next one is built afresh.
            if add_secant_curvature(cache, step, self.f, f_trial) {
                self.secants_left -= 1;
            } else {
                self.secants_left = 0;
                self.damping.rejected();
            }
            None
        } else {
            self.damping.rejected();
            Strategy::after_damping(self)
        }
    }

    /// Move to an accepted step's end `trial` (objective `f_trial`; `actual` the decrease,
    /// `rho` its ratio to the `predicted` one, `step_norm` the step's length), then try the
    /// pattern move along it. Returns whether the solve has settled (its status then set).
    #[allow(clippy::too_many_arguments)]
    pub fn accept(
        &mut self,
        trial: Vec<f64>,
        f_trial: f64,
        step: &[f64],
        actual: f64,
        rho: f64,
        predicted: f64,
        step_norm: f64,
    ) -> bool {
        self.secants_left = SECANTS_PER_MODEL;
        if self.majorize && actual < 0.25 * self.f {
            self.majorize = false;
        }
        if self.trail.is_empty() {
            self.trail.push((self.x.clone(), self.f));
        }
        self.x = trial;
        self.f = f_trial;
        self.model_cache = None;
        self.end_at_x = None;
        // A well-predicted step that promised less than sqrt(ftol) of the objective and a
        // thousandth of the step before puts the next prediction below ftol where the model
        // is Newton's (sum-norm's exact Hessian: quadratic convergence; Gauss-Newton's for
        // least squares and Huber converges only linearly with residuals left): the next
        // model is then expected to be the last.
        self.expect_last = self.problem.objective == Objective::SumNorm
            && !self.majorize
            && (0.9..=1.1).contains(&rho)
            && predicted <= self.settings.ftol.sqrt() * self.f.abs()
            && predicted <= 1e-3 * self.last_predicted;
        self.last_predicted = predicted;
        self.cone_cache = None;
        self.pattern_move(step);
        self.last_step = Some(step.to_vec());
        self.trail.push((self.x.clone(), self.f));
        if self.trail.len() > 4 {
            self.trail.remove(0);
        }
        let f = self.f;
        self.history.push(f);
        // A flat valley (a weak direction ending on a bound, or kinks) after 100 steps: the
        // objective is settled to 1e-8 of itself over ten accepted steps, even if the
        // parameters along the valley still creep. The weak directions in fit.json say which
        // they are. Only a long run counts as a crawl: a healthy solve converges well within
        // 100 steps.
        if self.history.len() > SETTLED_AFTER {
            let past = self.history[self.history.len() - 11];
            if past - f <= 1e-8 * f.abs() {
                self.stop(
                    Status::Settled,
                    format!(
                        "objective settled: it fell by {:.1e} (relative) over the last 10 steps; \
                         the parameters may still move along a weak direction",
                        (past - f) / f.abs().max(f64::MIN_POSITIVE)
                    ),
                );
                return true;
            }
        }
        if rho > 0.4 && step_norm > 0.9 * self.radius {
            self.radius = (2.0 * self.radius).min(2.0);
        }
        false
    }

    /// The outcome, with the last model and whether it holds kink points (a valley jump's
    /// caller takes them over with its answer).
    pub fn finish(mut self) -> (Outcome, Option<ModelCache>, bool) {
        if self.status == Status::MaxIterations {
            self.message =
                super::engine::max_iterations_message(self.settings.max_iterations, &self.iterations, self.f);
        }
        let (r_factor, distances) = self.end_at_x.map(|e| (e.r_factor, e.distances)).unzip();
        let outcome = Outcome {
            x: self.x,
            status: self.status,
            message: self.message,
            objective_initial: self.f0,
            objective_final: self.f,
            iterations: self.iterations,
            r_factor,
            distances,
        };
        (outcome, self.model_cache, self.use_kinks)
    }

    /// The outcome of a problem without free parameters.
    pub fn nothing_to_solve(self) -> (Outcome, Option<ModelCache>, bool) {
        let outcome = Outcome {
            x: self.x,
            status: Status::Converged,
            message: "no free parameter: nothing to solve".into(),
            objective_initial: self.f0,
            objective_final: self.f0,
            iterations: self.iterations,
            r_factor: None,
            distances: None,
        };
        (outcome, None, false)
    }
}
