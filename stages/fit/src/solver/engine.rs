//! The engine's outer loop, `solve_pinned`: from a start, model, subproblem step, accept or
//! reject, strategy switches and valley jumps until a stopping rule holds.

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};

use super::box_qp::box_qp;
use super::clarabel_glue::cone_step;
use super::model::{
    add_residual_curvature, add_secant_curvature, model_cache_of, ModelCache, CURVED_AFTER, SECANTS_PER_MODEL,
};
use super::subproblem::{linear_model_value, qp_step};
use super::valley_jumps::{cosine, floor_vertex, valley_jump, valley_step, VALLEY_PHASE};
use super::{Iteration, Outcome, Settings, Status, Subproblem, NEGLIGIBLE};
use crate::problem::{Objective, Problem};

/// Damping factor after a step the model predicted within 10 %.
const MU_FAST: f64 = 1e-3;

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
/// it is lower. The following iterations release it again, so the bound stays only where its
/// multiplier says it should.
pub(super) fn solve_pinned(
    problem: &Problem,
    settings: &Settings,
    x0: Vec<f64>,
    pinned: &[bool],
    jumps: bool,
) -> (Outcome, Option<ModelCache>, bool) {
    let p = problem.params.len();
    let mut x: Vec<f64> = x0.into_iter().map(|v| v.clamp(-1.0, 1.0)).collect();
    // Far from the optimum (the first round, from nominal) the sum-norm model's missing radial
    // curvature makes it promise more than the whole objective; start with the majorising
    // model and switch to the exact one once an accepted step gains less than a quarter.
    let mut majorize = settings.initial_damping > 1e-4;
    // The quadratic engine's first model, built now: its value is the objective at x (to the
    // bit), one pass over the points fewer than evaluating it apart.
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
    let mut f = f0;
    let mut radius = settings.initial_radius;
    let mut iterations = Vec::new();
    let mut status = Status::MaxIterations;
    let mut message = format!("stopped after {} iterations", settings.max_iterations);
    if p == 0 {
        let outcome = Outcome {
            x,
            status: Status::Converged,
            message: "no free parameter: nothing to solve".into(),
            objective_initial: f0,
            objective_final: f0,
            iterations,
            r_factor: None,
            distances: None,
        };
        return (outcome, None, false);
    }
    let mut cone_cache: Option<(DVector<f64>, DMatrix<f64>)> = None;
    let cone_allowed =
        problem.objective != Objective::LeastSquares && problem.len() <= settings.cone_max_points;
    let mut mode = match settings.subproblem {
        Subproblem::Cone => Subproblem::Cone,
        _ => Subproblem::Quadratic,
    };
    // Levenberg-Marquardt damping of the quadratic model (relative to its diagonal), updated by
    // the gain ratio as Nielsen does; the cone subproblem uses the box trust region instead.
    let mut mu = settings.initial_damping;
    let mut nu = 2.0;
    let mut undamp_resets = 0;
    let mut guess: Vec<i8> = Vec::new();
    let mut history: Vec<f64> = vec![f];
    let mut last_step: Option<Vec<f64>> = None;
    let mut negative_in_a_row = 0;
    let mut use_kinks = false;
    // The last accepted points (and the one the first of them stepped from) with their
    // objective, and the bounds a jump failed at.
    let mut trail: Vec<(Vec<f64>, f64)> = Vec::new();
    let mut failed: Vec<(usize, f64)> = Vec::new();
    let mut jumps_left = 10;
    // The answers of the pinned sub-solves taken: (variable pinned, point, objective), points on
    // the valley floor.
    let mut floor: Vec<(usize, Vec<f64>, f64)> = Vec::new();
    let mut secants_left = SECANTS_PER_MODEL;
    // The identifiability QR's factor and the distances at x, when a model build there formed
    // them; and whether the next build is expected to be the last (the step before converged
    // quadratically), so that it forms them too. A sub-solve's, when its answer is taken, is
    // the solve's at that point.
    let mut end_at_x: Option<crate::problem::AtSolution> = None;
    let mut expect_last = false;
    // (Once per solve: a build that was not the last after all cost the factor's work for
    // nothing, about what the pass it spares costs.)
    let mut qr_tries = 1;
    let mut last_predicted = f64::INFINITY;
    // Whether the models carry the residuals' own curvature (see `CURVED_AFTER`).
    let mut curved = false;
    for it in 1..=settings.max_iterations {
        if jumps && !curved && !majorize && it > CURVED_AFTER && mode != Subproblem::Cone {
            curved = true;
            model_cache = None;
            if settings.trace {
                eprintln!("it {it}: the models take the residuals' own curvature from now on");
            }
        }
        if f <= 1e-13 * f0 {
            status = Status::Converged;
            message = format!(
                "objective {f:.3e} is at rounding level (1e-13 of its start): the data are fitted exactly"
            );
            break;
        }
        let region = if mode == Subproblem::Cone {
            radius
        } else {
            f64::INFINITY
        };
        let lo: Vec<f64> = x
            .iter()
            .zip(pinned)
            .map(|(xi, &pin)| if pin { 0.0 } else { (-1.0 - xi).max(-region) })
            .collect();
        let hi: Vec<f64> = x
            .iter()
            .zip(pinned)
            .map(|(xi, &pin)| if pin { 0.0 } else { (1.0 - xi).min(region) })
            .collect();
        let (step, predicted) = match mode {
            Subproblem::Quadratic | Subproblem::Auto => {
                if model_cache.is_none() {
                    let threshold = if use_kinks {
                        problem.kink_threshold(&x)
                    } else {
                        0.0
                    };
                    let with_qr = expect_last && qr_tries > 0 && end_at_x.is_none() && problem.qr.is_some();
                    let (m, kinks, r) = problem.quad_model_qr(&x, threshold, majorize, with_qr);
                    if r.is_some() {
                        qr_tries -= 1;
                        if settings.trace {
                            eprintln!("model build {it} forms the identifiability QR's factor too");
                        }
                        end_at_x = r;
                    }
                    let mut cache = model_cache_of(problem, settings, m, kinks);
                    if curved {
                        add_residual_curvature(&mut cache.hessian, &problem.residual_curvature(&x));
                    }
                    model_cache = Some(cache);
                }
                let ModelCache {
                    gradient: g,
                    hessian: h,
                    kinks,
                    ..
                } = model_cache.as_ref().expect("model");
                let mut hd = h.clone();
                for i in 0..hd.ncols() {
                    hd[(i, i)] += mu * h[(i, i)].max(f64::MIN_POSITIVE);
                }
                match qp_step(&hd, g, kinks, &lo, &hi, &mut guess, settings.trace) {
                    Ok(s) => {
                        let sv = DVector::from_column_slice(&s);
                        let mut pred = -(g.dot(&sv) + 0.5 * sv.dot(&(h * &sv)));
                        for (r, jk) in kinks {
                            pred += r.norm() - (r + jk * &sv).norm();
                        }
                        (s, pred)
                    }
                    Err(e) => {
                        status = Status::SubproblemFailed;
                        message = e;
                        break;
                    }
                }
            }
            Subproblem::Cone => {
                if cone_cache.is_none() {
                    cone_cache = Some(problem.jacobian(&x));
                }
                let (r, J) = cone_cache.as_ref().expect("jacobian");
                let s = if problem.objective == Objective::LeastSquares {
                    // Least squares: the convex subproblem is the Gauss-Newton QP.
                    let g = 2.0 * J.tr_mul(r);
                    let h = 2.0 * J.tr_mul(J);
                    box_qp(&h, &g, &lo, &hi, settings.trace)
                } else {
                    cone_step(problem.objective, problem.delta, r, J, &lo, &hi)
                };
                match s {
                    Ok(s) => {
                        let m0 = linear_model_value(problem.objective, problem.delta, r, J, &vec![0.0; p]);
                        let m1 = linear_model_value(problem.objective, problem.delta, r, J, &s);
                        (s, m0 - m1)
                    }
                    Err(e) => {
                        status = Status::SubproblemFailed;
                        message = e;
                        break;
                    }
                }
            }
        };
        let step_norm = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // Whether a point sits at its kink at x: known from the model built there, if any.
        let has_kink =
            |cache: &Option<ModelCache>| cache.as_ref().map_or_else(|| problem.has_kink(&x), |m| m.kink_at);
        if settings.trace {
            eprintln!(
                "it {it} mode {mode:?} f {f:.12e} pred {predicted:.3e} |s| {step_norm:.3e} mu {mu:.1e} x {:?} kinks {}", x.iter().map(|v| (v * 1e4).round() / 1e4).collect::<Vec<_>>(),
                model_cache.as_ref().map_or(0, |m| m.kinks.len())
            );
        }
        // A clearly negative prediction means the subproblem solve was inaccurate (s = 0 is
        // feasible and better); damp harder and try again rather than call this optimal.
        if mode != Subproblem::Cone && predicted < -NEGLIGIBLE * f.abs() && step_norm > 0.0 {
            negative_in_a_row += 1;
            // Repeatedly wrong: finish with the exact cone subproblem where affordable.
            if negative_in_a_row >= 3 && settings.subproblem == Subproblem::Auto && cone_allowed {
                mode = Subproblem::Cone;
                cone_cache = None;
                radius = step_norm.max(1e-3);
                continue;
            }
            if mu < 1e12 {
                mu = (mu * nu).max(1e-6);
                nu *= 2.0;
                continue;
            }
        } else {
            negative_in_a_row = 0;
        }
        let enough = predicted > settings.ftol * f.abs().max(f64::MIN_POSITIVE);
        let small = !enough || step_norm == 0.0;
        // A small predicted decrease only means optimality when the trust region (or heavy
        // damping) did not cut the step short.
        let region_binding = mode == Subproblem::Cone && step_norm >= 0.999 * radius && radius < 1.0;
        if small && region_binding {
            radius *= 4.0;
            continue;
        }
        // Damping hides weak directions (curvature far below the diagonal): before calling a
        // point optimal, look again with the model all but undamped.
        if small && mode != Subproblem::Cone && mu > 1e-15 && undamp_resets < 3 {
            undamp_resets += 1;
            mu = 1e-16;
            nu = 2.0;
            continue;
        }
        // Auto: the smooth model first (fast); at its optimum, if a point sits (nearly) at its
        // kink |r| = 0, where that model is blind, finish with the kink points as exact cones.
        if small && settings.subproblem == Subproblem::Auto && !use_kinks && has_kink(&model_cache) {
            use_kinks = true;
            model_cache = None;
            undamp_resets = 0;
            continue;
        }
        if small {
            status = Status::Converged;
            message = format!(
                "predicted decrease {predicted:.3e} below ftol {:.1e} x objective: a KKT point of the bounded problem",
                settings.ftol
            );
            iterations.push(Iteration {
                iteration: it,
                round: 1,
                objective: f,
                predicted_decrease: predicted.max(0.0),
                actual_decrease: 0.0,
                accepted: false,
                radius,
            });
            break;
        }
        let trial: Vec<f64> = x
            .iter()
            .zip(&step)
            .map(|(xi, si)| (xi + si).clamp(-1.0, 1.0))
            .collect();
        let f_trial = problem.value(&trial);
        let actual = f - f_trial;
        let rho = actual / predicted;
        let accepted = rho > 1e-4 && actual > 0.0;
        iterations.push(Iteration {
            iteration: it,
            round: 1,
            objective: if accepted { f_trial } else { f },
            predicted_decrease: predicted,
            actual_decrease: actual,
            accepted,
            radius,
        });
        // A rejected smooth step next to a point at its kink: the 1/|r| curvature of that
        // point is what misleads the model; from now on treat such points exactly.
        if !accepted && !use_kinks && settings.subproblem == Subproblem::Auto && has_kink(&model_cache) {
            use_kinks = true;
            model_cache = None;
        }
        if mode != Subproblem::Cone {
            if accepted {
                // A model that predicts well is trusted fast (Nielsen's rule would take a
                // factor 3 per step, a crawl along weak directions); once the models are
                // Newton's (`curved`: a crawl already), a factor 10, so that one good step in
                // a bent valley does not undo the damping its rejected long steps built up.
                mu *= if rho > 0.9 && !curved {
                    MU_FAST
                } else if rho > 0.75 {
                    0.1
                } else {
                    (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))
                };
                mu = mu.max(1e-16);
                nu = 2.0;
            } else if let Some(cache) = model_cache
                .as_mut()
                // (Newton's model has the curvature already: what rejects its steps is the
                // valley's higher orders, damping's business; a secant there only shortens the
                // next step of this model and leaves the damping low for the next, the same long
                // step rejected again.)
                .filter(|_| secants_left > 0 && !curved)
            {
                // A rejected step along which the objective is more curved than the model says
                // (Gauss-Newton's model misses the residuals' second-order term, which dominates
                // the tiny curvature of a weak valley): the measured curvature along the step goes
                // into the model, and the next solve, at the same damping, lands near the
                // minimum along it. Only this model's: the next one is built afresh.
                if add_secant_curvature(cache, &step, f, f_trial) {
                    secants_left -= 1;
                } else {
                    secants_left = 0;
                    mu *= nu;
                    nu *= 2.0;
                }
            } else {
                mu *= nu;
                nu *= 2.0;
                // The quadratic model keeps failing (many points at their kink, e.g. exact
                // data): finish with the exact cone subproblem where affordable.
                if mu > 1e6 && settings.subproblem == Subproblem::Auto && cone_allowed {
                    mode = Subproblem::Cone;
                    cone_cache = None;
                    radius = step_norm.max(1e-6);
                }
            }
        }
        if accepted {
            secants_left = SECANTS_PER_MODEL;
            if majorize && actual < 0.25 * f {
                majorize = false;
            }
            if trail.is_empty() {
                trail.push((x.clone(), f));
            }
            x = trial;
            f = f_trial;
            model_cache = None;
            end_at_x = None;
            // A well-predicted step that promised less than sqrt(ftol) of the objective and a
            // thousandth of the step before puts the next prediction below ftol where the model
            // is Newton's (sum-norm's exact Hessian: quadratic convergence; Gauss-Newton's for
            // least squares and Huber converges only linearly with residuals left): the next
            // model is then expected to be the last.
            expect_last = problem.objective == Objective::SumNorm
                && !majorize
                && (0.9..=1.1).contains(&rho)
                && predicted <= settings.ftol.sqrt() * f.abs()
                && predicted <= 1e-3 * last_predicted;
            last_predicted = predicted;
            cone_cache = None;
            // Pattern move: when two accepted steps in a row point the same way, the iterate is
            // creeping along a curved valley the local model cannot see; try doubling the step
            // along it while the objective keeps falling (one evaluation per try).
            if let Some(prev) = &last_step {
                if cosine(prev, &step).is_some_and(|c| c > 0.95) {
                    let mut scale = 1.0;
                    loop {
                        scale *= 2.0;
                        let probe: Vec<f64> = x
                            .iter()
                            .zip(&step)
                            .map(|(xi, si)| (xi + scale * si).clamp(-1.0, 1.0))
                            .collect();
                        let fp = problem.value(&probe);
                        if fp < f && scale < 1e6 {
                            x = probe;
                            f = fp;
                            expect_last = false;
                        } else {
                            break;
                        }
                    }
                }
            }
            last_step = Some(step.clone());
            trail.push((x.clone(), f));
            if trail.len() > 4 {
                trail.remove(0);
            }
            history.push(f);
            // A flat valley (a weak direction ending on a bound, or kinks) after 100 steps: the objective is
            // settled to 1e-8 of itself over ten accepted steps, even if the parameters along
            // the valley still creep. The weak directions in fit.json say which they are.
            // Only a long run counts as a crawl: a healthy solve converges well within 100 steps.
            if history.len() > 100 {
                let past = history[history.len() - 11];
                if past - f <= 1e-8 * f.abs() {
                    status = Status::Settled;
                    message = format!(
                        "objective settled: it fell by {:.1e} (relative) over the last 10 steps; \
                         the parameters may still move along a weak direction",
                        (past - f) / f.abs().max(f64::MIN_POSITIVE)
                    );
                    break;
                }
            }
            if rho > 0.4 && step_norm > 0.9 * radius {
                radius = (2.0 * radius).min(2.0);
            }
        }
        // Valley jumps: after a steady crawl, or when a rejected step ran its leading variable
        // onto a bound (the valley leads there but curves away from the straight step).
        // Only once the strong directions have converged (the model promises little): earlier, a
        // rejected long step is ordinary, and a greedy jump can change basin.
        let jumps_to: Vec<(Vec<f64>, usize)> = if !jumps
            || jumps_left == 0
            || mode == Subproblem::Cone
            || majorize
            || predicted > VALLEY_PHASE * f.abs()
        {
            vec![]
        } else if accepted {
            valley_jump(&trail, pinned, &failed).into_iter().collect()
        } else {
            valley_step(&x, &step, pinned)
                .into_iter()
                .filter(|(xj, lead)| !failed.contains(&(*lead, xj[*lead])))
                .collect()
        };
        if !jumps_to.is_empty() {
            jumps_left -= 1;
            trail.clear();
        }
        let mut queue: std::collections::VecDeque<(Vec<f64>, usize, bool)> =
            jumps_to.into_iter().map(|(xj, lead)| (xj, lead, false)).collect();
        while let Some((xj, lead, from_floor)) = queue.pop_front() {
            let target = (lead, xj[lead]);
            let mut pin2 = pinned.to_vec();
            pin2[lead] = true;
            let sub_settings = Settings {
                max_iterations: 50,
                initial_damping: 1e-6,
                ..settings.clone()
            };
            let (sub, sub_model, sub_kinks) = solve_pinned(problem, &sub_settings, xj, &pin2, false);
            iterations.extend(sub.iterations.iter().cloned());
            if sub.objective_final < f {
                x = sub.x;
                f = sub.objective_final;
                // (At the sub-solve's answer, like its last model.)
                end_at_x = sub
                    .r_factor
                    .zip(sub.distances)
                    .map(|(r_factor, distances)| crate::problem::AtSolution { r_factor, distances });
                expect_last = false;
                // The sub-solve's last model is at its answer and covers every variable
                // (pinning only closes the box): no need to build it again.
                model_cache = if sub_kinks == use_kinks && !majorize && !curved {
                    sub_model
                } else {
                    None
                };
                cone_cache = None;
                last_step = None;
                mu = mu.min(1e-6);
                history.push(f);
                // Three such floor points along one variable: straight to the parabola's vertex.
                floor.push((lead, x.clone(), f));
                queue.clear();
                if !from_floor {
                    queue.extend(floor_vertex(&floor, lead).map(|xv| (xv, lead, true)));
                }
                continue;
            }
            if target.1.abs() == 1.0 && !from_floor {
                failed.push(target);
            }
        }
        if rho < 0.25 && mode == Subproblem::Cone {
            radius = 0.25 * step_norm;
        }
        if radius < settings.xtol || mu > 1e12 {
            status = Status::TrustRegionCollapsed;
            message = format!(
                "trust radius {radius:.1e} (xtol {:.1e}) / damping {mu:.1e}: no step decreases the objective further",
                settings.xtol
            );
            break;
        }
    }
    if status == Status::MaxIterations {
        message = max_iterations_message(settings.max_iterations, &iterations, f);
    }
    let (r_factor, distances) = end_at_x.map(|e| (e.r_factor, e.distances)).unzip();
    let outcome = Outcome {
        x,
        status,
        message,
        objective_initial: f0,
        objective_final: f,
        iterations,
        r_factor,
        distances,
    };
    (outcome, model_cache, use_kinks)
}
