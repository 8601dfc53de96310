//! Kink points in the quadratic subproblem: points whose residual sits (nearly) at zero, where
//! the norm is not smooth, are held as exact cones. Their KKT system (`kkt_attempt`), Newton
//! on a face (`newton_on_face`) and the exact subproblem objective (`exact_model`).

use nalgebra::{DMatrix, DVector};

use crate::problem::Kink;

/// Solve the QP with the bounds marked in `side` (-1 lower, +1 upper) held as equalities and
/// every kink point fitted exactly, through the KKT system `[H C^T; C 0]`; return the step if
/// it is a KKT point of the full subproblem (feasible, bound multipliers of the right sign, kink
/// multipliers in the unit ball), else, in `Err`, which kink points should not sit at zero (their multiplier left the unit
/// ball); an empty list means another test failed. Without `verify` the multiplier tests are
/// skipped: the minimiser of the model on that face, feasible and no worse than s = 0 (an
/// intermediate Newton step).
#[allow(clippy::too_many_arguments)]
pub(super) fn kkt_attempt(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    side: &[i8],
    lo: &[f64],
    hi: &[f64],
    verify: bool,
) -> Result<Vec<f64>, Vec<usize>> {
    let p = g.len();
    let active: Vec<usize> = (0..p).filter(|&i| side[i] != 0).collect();
    let m = active.len() + 3 * kinks.len();
    let n = p + m;
    let mut kkt = DMatrix::<f64>::zeros(n, n);
    let mut rhs = DVector::<f64>::zeros(n);
    kkt.view_mut((0, 0), (p, p)).copy_from(h);
    for i in 0..p {
        rhs[i] = -g[i];
    }
    for (row, &i) in active.iter().enumerate() {
        kkt[(p + row, i)] = 1.0;
        kkt[(i, p + row)] = 1.0;
        rhs[p + row] = if side[i] < 0 { lo[i] } else { hi[i] };
    }
    for (k, (r, jk)) in kinks.iter().enumerate() {
        for a in 0..3 {
            let row = p + active.len() + 3 * k + a;
            for c in 0..p {
                kkt[(row, c)] = jk[(a, c)];
                kkt[(c, row)] = jk[(a, c)];
            }
            rhs[row] = -r[a];
        }
    }
    let sol = kkt.lu().solve(&rhs).ok_or_else(Vec::new)?;
    if !sol.iter().all(|v| v.is_finite()) {
        return Err(vec![]);
    }
    let out: Vec<f64> = (0..p).map(|i| sol[i]).collect();
    for i in 0..p {
        if !(out[i] >= lo[i] - 1e-15 && out[i] <= hi[i] + 1e-15) {
            return Err(vec![]);
        }
    }
    // A nearly singular KKT matrix can give a "solution" that passes the sign tests; the model
    // value must not exceed its value at s = 0.
    let sv = DVector::from_column_slice(&out);
    let model = |s: &DVector<f64>| -> f64 {
        g.dot(s) + 0.5 * s.dot(&(h * s)) + kinks.iter().map(|(r, jk)| (r + jk * s).norm()).sum::<f64>()
    };
    if model(&sv) > model(&DVector::zeros(p)) {
        return Err(vec![]);
    }
    if !verify {
        return Ok(out);
    }
    for (row, &i) in active.iter().enumerate() {
        let nu = sol[p + row];
        // Stationarity H s + g + nu e_i = 0: at a lower bound the gradient must point up.
        let ok = if side[i] < 0 { nu <= 1e-12 } else { nu >= -1e-12 };
        if !ok {
            return Err(vec![]);
        }
    }
    let outside: Vec<usize> = (0..kinks.len())
        .filter(|k| {
            let base = p + active.len() + 3 * k;
            nalgebra::Vector3::new(sol[base], sol[base + 1], sol[base + 2]).norm() > 1.0 + 1e-9
        })
        .collect();
    if !outside.is_empty() {
        return Err(outside);
    }
    Ok(out
        .into_iter()
        .zip(lo.iter().zip(hi))
        .map(|(v, (l, u))| v.clamp(*l, *u))
        .collect())
}

/// Add to the model `(h2, g2)` the second-order expansion of one kink point's norm `|r + J s|`,
/// with `v` its residual and `n = |v|` at the expansion point: gradient `J^T u` (u = v / n),
/// curvature `J^T (I - u u^T) J / n`, or `J^T J / n` when `majorize` (a model that lies above
/// the norm). Expanded at s = 0 (`at` = `None`) the terms are accumulated in place; at another s
/// the curvature is formed apart, for the gradient's correction `- H_k s` (the model is in the
/// step s itself, not in its change).
pub(super) fn add_norm_expansion(
    h2: &mut DMatrix<f64>,
    g2: &mut DVector<f64>,
    jk: &nalgebra::Matrix3xX<f64>,
    v: &nalgebra::Vector3<f64>,
    n: f64,
    at: Option<&DVector<f64>>,
    majorize: bool,
) {
    let ju = jk.tr_mul(&(v / n));
    match at {
        None => {
            *g2 += &ju;
            h2.gemm_tr(1.0 / n, jk, jk, 1.0);
            if !majorize {
                h2.ger(-1.0 / n, &ju, &ju, 1.0);
            }
        }
        Some(sv) => {
            let mut hk = DMatrix::zeros(h2.nrows(), h2.ncols());
            hk.gemm_tr(1.0 / n, jk, jk, 0.0);
            if !majorize {
                hk.ger(-1.0 / n, &ju, &ju, 1.0);
            }
            *g2 += ju - &hk * sv;
            *h2 += hk;
        }
    }
}

/// Newton iterations on the hybrid subproblem `g^T s + 1/2 s^T H s + sum_k |r_k + J_k s|` with
/// the bounds in `side` held and the kink points marked in `at_zero` fitted exactly, from the
/// current iterate (s = 0) towards `first` (the minimiser of its model there): each step
/// re-linearises the other kink points' norms at the new s (exact gradient, exact curvature
/// `J^T (I - u u^T) J / |r|`) and solves that face's KKT system; the exact objective takes the
/// step if it does not rise, else the majorising `J^T J / |r|` model's step (which cannot raise
/// it). Once the Newton step from s moves it by less than [`NEWTON_TOL`], the model at s has the
/// exact gradient there and the checks of [`kkt_attempt`] (feasible, bound multipliers of the
/// right sign, kink multipliers in the unit ball) decide: passed, s satisfies the exact
/// subproblem's KKT conditions, and that problem is convex, so the step is its optimum. `None`
/// when the checks fail, it does not get there in a few steps, or a smooth point runs into its
/// kink (clarabel decides those).
#[allow(clippy::too_many_arguments)]
pub(super) fn newton_on_face(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    at_zero: &[bool],
    side: &[i8],
    lo: &[f64],
    hi: &[f64],
    first: Vec<f64>,
) -> Option<Vec<f64>> {
    let p = g.len();
    let zero: Vec<Kink> = kinks
        .iter()
        .zip(at_zero)
        .filter(|(_, &z)| z)
        .map(|((r, jk), _)| (*r, jk.clone()))
        .collect();
    let scale = kinks
        .iter()
        .map(|(r, _)| r.norm())
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    // Rounding in the exact objective (sums of norms of size `scale`).
    let rounding = |v: f64| 1e-14 * (v.abs() + scale);
    // The minimiser on the face of the model at s, the points off zero expanded there: with
    // their exact curvature `J^T (I - u u^T) J / |r|` (Newton), or with `J^T J / |r|`, which lies
    // above the norm (a step that cannot increase it). The model's gradient at s is the exact one.
    let step_from = |s: &[f64], majorize: bool, verify: bool| -> Option<Vec<f64>> {
        let sv = DVector::from_column_slice(s);
        let mut h2 = h.clone();
        let mut g2 = g.clone();
        for ((r, jk), _) in kinks.iter().zip(at_zero).filter(|(_, &z)| !z) {
            let v = r + jk * &sv;
            let n = v.norm();
            if n <= 1e-9 * scale {
                return None;
            }
            add_norm_expansion(&mut h2, &mut g2, jk, &v, n, Some(&sv), majorize);
        }
        kkt_attempt(&h2, &g2, &zero, side, lo, hi, verify).ok()
    };
    let mut s = vec![0.0; p];
    let mut value = exact_model(h, g, kinks, &s);
    let mut target = first;
    for _ in 0..NEWTON_STEPS {
        // The Newton step when the exact objective takes it, else the majorising one.
        let v = exact_model(h, g, kinks, &target);
        if v <= value + rounding(value) {
            (s, value) = (target, v);
        } else {
            let m = step_from(&s, true, false)?;
            let v = exact_model(h, g, kinks, &m);
            if v > value + rounding(value) {
                return None;
            }
            (s, value) = (m, v);
        }
        target = step_from(&s, false, false)?;
        // Solved at s and it stays put: s is the optimum if the multipliers say so.
        let moved = target
            .iter()
            .zip(&s)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        if moved <= NEWTON_TOL {
            let done = step_from(&s, false, true)?;
            return (exact_model(h, g, kinks, &done) <= value + rounding(value)).then_some(done);
        }
    }
    None
}

/// Newton steps [`newton_on_face`] takes at most, and the step (in bound units) below which
/// it has converged.
pub(super) const NEWTON_STEPS: usize = 12;

pub(super) const NEWTON_TOL: f64 = 1e-9;

/// The hybrid subproblem's objective `g^T s + 1/2 s^T H s + sum_k |r_k + J_k s|`.
pub(super) fn exact_model(h: &DMatrix<f64>, g: &DVector<f64>, kinks: &[Kink], s: &[f64]) -> f64 {
    let sv = DVector::from_column_slice(s);
    g.dot(&sv) + 0.5 * sv.dot(&(h * &sv)) + kinks.iter().map(|(r, jk)| (r + jk * &sv).norm()).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::super::clarabel_glue::hybrid_step;
    use super::*;

    #[test]
    fn newton_on_a_face_reaches_the_cone_solvers_optimum() {
        // Random convex subproblems with three points next to their kink (some end exactly at
        // it, some next to it): given which ones sit at zero at the optimum (from clarabel),
        // Newton on the open box reaches the same optimum, to the IPM's tolerance.
        let mut seed = 7u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let p = 6;
        let (mut converged, mut attempted, mut smooth_cases) = (0, 0, 0);
        for _ in 0..40 {
            let a = DMatrix::from_fn(p + 2, p, |_, _| rnd());
            let h = a.tr_mul(&a) * 0.1 + DMatrix::identity(p, p) * 1e-2;
            let g = DVector::from_fn(p, |_, _| 0.01 * rnd());
            let kinks: Vec<Kink> = (0..3)
                .map(|_| {
                    let r = nalgebra::Vector3::new(rnd(), rnd(), rnd()) * 1e-3;
                    (r, nalgebra::Matrix3xX::from_fn(p, |_, _| 0.05 * rnd()))
                })
                .collect();
            let (lo, hi) = (vec![-1.0; p], vec![1.0; p]);
            let cone = hybrid_step(&h, &g, &kinks, &lo, &hi, false).unwrap();
            let cv = DVector::from_column_slice(&cone);
            if cone.iter().any(|v| v.abs() > 0.999) {
                continue; // (open-box cases only)
            }
            let at_zero: Vec<bool> = kinks
                .iter()
                .map(|(r, jk)| (r + jk * &cv).norm() < 1e-10)
                .collect();
            smooth_cases += usize::from(!at_zero.iter().any(|&z| z));
            // The caller's first step: the model at s = 0 with those points at zero.
            let (mut h2, mut g2) = (h.clone(), g.clone());
            let mut zero = Vec::new();
            for ((r, jk), &z) in kinks.iter().zip(&at_zero) {
                if z {
                    zero.push((*r, jk.clone()));
                    continue;
                }
                add_norm_expansion(&mut h2, &mut g2, jk, r, r.norm(), None, false);
            }
            let side = vec![0i8; p];
            let Ok(first) = kkt_attempt(&h2, &g2, &zero, &side, &lo, &hi, true) else {
                continue;
            };
            attempted += 1;
            let Some(s) = newton_on_face(&h, &g, &kinks, &at_zero, &side, &lo, &hi, first) else {
                continue;
            };
            converged += 1;
            let (vn, vc) = (
                exact_model(&h, &g, &kinks, &s),
                exact_model(&h, &g, &kinks, &cone),
            );
            assert!(
                vn <= vc + 1e-13 && vc <= vn + 1e-11,
                "Newton {vn:e} vs clarabel {vc:e}"
            );
            let gap = s.iter().zip(&cone).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(gap <= 1e-6, "Newton's step {gap:e} from clarabel's");
        }
        assert!(
            smooth_cases >= 3,
            "only {smooth_cases} cases with every point off its kink"
        );
        assert!(
            attempted >= 15 && converged * 5 >= attempted * 4,
            "Newton converged on {converged} of {attempted} subproblems"
        );
    }
}
