//! The step of one iteration: the quadratic-model subproblem by its cheapest route
//! (`qp_step`), and the value of the linearised objective that `Subproblem::Cone` minimises.

#![allow(non_snake_case)]

use nalgebra::{DMatrix, DVector};

use super::box_qp::{active_set_qp, box_qp, newton_inside, sides};
use super::clarabel_glue::hybrid_step;
use super::kink_cones::{add_norm_expansion, exact_model, kkt_attempt, newton_on_face};
use crate::problem::{Kink, Objective};

/// The quadratic-model subproblem, cheapest route first: the previous iteration's active set
/// (bounds held, kink points fitted exactly) solved as a KKT system and verified; then no active
/// set; only when both fail an interior-point solve with clarabel, polished. Near the optimum
/// the active set stops changing and clarabel is not called at all.
pub(super) fn qp_step(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    lo: &[f64],
    hi: &[f64],
    guess: &mut Vec<i8>,
    trace: bool,
) -> Result<Vec<f64>, String> {
    let p = g.len();
    if guess.len() != p {
        *guess = vec![0; p];
    }
    if kinks.is_empty() {
        if let Some(s) = active_set_qp(h, g, lo, hi, guess) {
            *guess = sides(&s, lo, hi, 0.0);
            return Ok(s);
        }
    }
    let none = vec![0i8; p];
    // Faces to try: the last step's, the one the iterate is on (bounds it touches, and pinned
    // variables), and none.
    let here: Vec<i8> = (0..p)
        .map(|i| {
            if lo[i] == 0.0 {
                -1
            } else if hi[i] == 0.0 {
                1
            } else {
                0
            }
        })
        .collect();
    let mut candidates: Vec<Vec<i8>> = Vec::new();
    for c in [guess.clone(), here, none.clone()] {
        if !candidates.contains(&c) {
            candidates.push(c);
        }
    }
    for cand in &candidates {
        if cand.iter().all(|&v| v == 0) && kinks.is_empty() {
            if let Some(s) = newton_inside(h, g, lo, hi) {
                *guess = none.clone();
                return Ok(s);
            }
            continue;
        }
        // Kink points the KKT multipliers say should leave zero get their smooth quadratic
        // model instead; a few rounds settle which points sit at their kink.
        let mut at_zero: Vec<bool> = vec![true; kinks.len()];
        for _ in 0..(4 + kinks.len()) {
            let mut h2 = h.clone();
            let mut g2 = g.clone();
            let mut zero = Vec::new();
            for (k, (r, jk)) in kinks.iter().enumerate() {
                if at_zero[k] {
                    zero.push((*r, jk.clone()));
                } else {
                    add_norm_expansion(&mut h2, &mut g2, jk, r, r.norm().max(1e-15), None, false);
                }
            }
            match kkt_attempt(&h2, &g2, &zero, cand, lo, hi, true) {
                // The smooth stand-ins for kinks that left zero are approximations: keep the
                // step only if the exact subproblem objective agrees that it decreases.
                Ok(s) if exact_model(h, g, kinks, &s) <= exact_model(h, g, kinks, &vec![0.0; p]) => {
                    *guess = cand.clone();
                    return Ok(s);
                }
                // It overshoots (a point next to its kink has curvature 1/|r| that changes fast
                // along the step): Newton on the exact subproblem with this face and these points
                // at zero, which stops only at its verified optimum.
                Ok(s1) => {
                    if let Some(s) = newton_on_face(h, g, kinks, &at_zero, cand, lo, hi, s1) {
                        *guess = cand.clone();
                        return Ok(s);
                    }
                    break;
                }
                Err(out) if !out.is_empty() => {
                    let idx: Vec<usize> = (0..kinks.len()).filter(|&k| at_zero[k]).collect();
                    for o in out {
                        at_zero[idx[o]] = false;
                    }
                }
                // Infeasible with every kink point held at zero (3 equations each): with a few
                // of them (not data fitted exactly everywhere, where only the exact subproblem
                // gets anywhere), let the point farthest from its kink go smooth and try again.
                Err(_) if kinks.len() <= 3 => {
                    let farthest = (0..kinks.len())
                        .filter(|&k| at_zero[k])
                        .max_by(|&a, &b| kinks[a].0.norm().total_cmp(&kinks[b].0.norm()));
                    match farthest {
                        Some(k) => at_zero[k] = false,
                        None => break,
                    }
                }
                Err(_) => break,
            }
        }
    }
    let s = if kinks.is_empty() {
        box_qp(h, g, lo, hi, trace)?
    } else {
        hybrid_step(h, g, kinks, lo, hi, trace)?
    };
    *guess = sides(&s, lo, hi, 1e-9);
    Ok(s)
}

/// Value of the linearised objective `sum loss(|r_j + J_j s|)`.
pub(super) fn linear_model_value(
    objective: Objective,
    delta: f64,
    r: &DVector<f64>,
    J: &DMatrix<f64>,
    s: &[f64],
) -> f64 {
    let rs = r + J * DVector::from_column_slice(s);
    (0..r.len() / 3)
        .map(|k| objective.loss(rs.fixed_rows::<3>(3 * k).norm(), delta))
        .sum()
}
