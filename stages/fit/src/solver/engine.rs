//! The engine's loop, `solve_pinned`: each iteration steps (`State::step`), passes the
//! strategy checkpoints (`strategy`), stops at a KKT point or takes the trial point
//! (`State::accept`) or learns from its refusal (`State::reject`, the damping rule), then tries
//! valley jumps, until a stopping rule holds.

use super::model::ModelCache;
use super::state::State;
use super::strategy::Strategy;
use super::{Iteration, Outcome, Settings, Status, Subproblem};
use crate::problem::Problem;

/// Why a solve that ran out of iterations is not at a KKT point, from its last 100 iterations:
/// how much the objective still fell over them and how many of their steps the objective
/// refused, which is what a crawl along a curved weak valley looks like.
pub(super) fn max_iterations_message(max: usize, iterations: &[Iteration], f: f64) -> String {
    let window = iterations.len().min(100);
    let recent = &iterations[iterations.len() - window..];
    let Some(first) = recent.first() else {
        return format!("stopped after {max} iterations");
    };
    let before = first.objective
        + if first.accepted {
            first.actual_decrease
        } else {
            0.0
        };
    let fell = (before - f) / f.abs().max(f64::MIN_POSITIVE);
    let rejected = recent.iter().filter(|i| !i.accepted).count();
    let why = if 4 * rejected > window {
        "long steps refused by the bend of a curved weak valley"
    } else {
        "short accepted steps, the model curving more than the objective along its descent"
    };
    format!(
        "stopped after {max} iterations, not at a KKT point: the objective still fell by {fell:.1e} \
         (relative) over the last {window} iterations, {rejected} of whose steps it refused — a \
         crawl along a weak direction ({why}; see the weak directions); more iterations \
         (--max-iterations) or tighter bounds on the parameters along it would finish"
    )
}

/// The engine, with the variables marked in `pinned` held where `x0` has them. With `jumps`,
/// a crawl along a curved valley towards a bound (three accepted steps in nearly the same
/// direction, the bound still more than four such steps away) is cut short: the leading
/// variable is put on that bound, the rest re-solved with it pinned, and the result kept when
/// it is lower (see `valley_jumps`). The following iterations release it again, so the bound
/// stays only where its multiplier says it should. Returns the outcome, the last model (at the
/// answer) and whether it holds kink points.
pub(super) fn solve_pinned(
    problem: &Problem,
    settings: &Settings,
    x0: Vec<f64>,
    pinned: &[bool],
    jumps: bool,
) -> (Outcome, Option<ModelCache>, bool) {
    let mut s = State::new(problem, settings, x0, pinned, jumps);
    if problem.params.is_empty() {
        return s.nothing_to_solve();
    }
    for it in 1..=settings.max_iterations {
        if let Some(strategy) = Strategy::at_start(&s, it) {
            s.switch(strategy, it, 0.0);
        }
        if s.f <= 1e-13 * s.f0 {
            let f = s.f;
            s.stop(
                Status::Converged,
                format!("objective {f:.3e} is at rounding level (1e-13 of its start): the data are fitted exactly"),
            );
            break;
        }
        let (lo, hi) = s.step_box();
        let (step, predicted) = match s.step(it, &lo, &hi) {
            Ok(v) => v,
            Err(e) => {
                s.stop(Status::SubproblemFailed, e);
                break;
            }
        };
        let step_norm = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if settings.trace {
            s.trace_step(it, predicted, step_norm);
        }
        let small = s.small(predicted, step_norm);
        if let Some(strategy) = Strategy::at_prediction(&mut s, predicted, step_norm, small) {
            s.switch(strategy, it, step_norm);
            continue;
        }
        // The stopping rule: the model promises (next to) nothing.
        if small {
            s.stop(
                Status::Converged,
                format!(
                    "predicted decrease {predicted:.3e} below ftol {:.1e} x objective: a KKT point of the bounded problem",
                    settings.ftol
                ),
            );
            s.record(it, s.f, predicted.max(0.0), 0.0, false);
            break;
        }
        let trial: Vec<f64> =
            s.x.iter()
                .zip(&step)
                .map(|(xi, si)| (xi + si).clamp(-1.0, 1.0))
                .collect();
        let f_trial = problem.value(&trial);
        let actual = s.f - f_trial;
        let rho = actual / predicted;
        let accepted = rho > 1e-4 && actual > 0.0;
        s.record(
            it,
            if accepted { f_trial } else { s.f },
            predicted,
            actual,
            accepted,
        );
        if !accepted {
            if let Some(strategy) = Strategy::after_rejection(&s) {
                s.switch(strategy, it, step_norm);
            }
        }
        if s.mode != Subproblem::Cone {
            if accepted {
                s.damping.accepted(rho, s.curved);
            } else if let Some(strategy) = s.reject(&step, f_trial) {
                s.switch(strategy, it, step_norm);
            }
        }
        if accepted && s.accept(trial, f_trial, &step, actual, rho, predicted, step_norm) {
            break;
        }
        s.valley_jumps(accepted, &step, predicted);
        if rho < 0.25 && s.mode == Subproblem::Cone {
            s.radius = 0.25 * step_norm;
        }
        if s.radius < settings.xtol || s.damping.collapsed() {
            let (radius, mu) = (s.radius, s.damping.mu);
            s.stop(
                Status::TrustRegionCollapsed,
                format!(
                    "trust radius {radius:.1e} (xtol {:.1e}) / damping {mu:.1e}: no step decreases the objective further",
                    settings.xtol
                ),
            );
            break;
        }
    }
    s.finish()
}
