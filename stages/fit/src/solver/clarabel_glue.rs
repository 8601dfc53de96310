//! The clarabel glue: every interior-point solve of the engine (the box QP when the active-set
//! method fails, the quadratic model with its kink points as exact cones, the exact linearised
//! SOCP of `Subproblem::Cone`), clarabel's settings and status test, and the active-set polish
//! of its answers.

#![allow(non_snake_case)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT, SolverStatus,
    SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use super::box_qp::{box_qp, sides};
use super::kink_cones::kkt_attempt;
use crate::problem::{Kink, Objective};

/// Build an upper-triangular CSC matrix from a dense symmetric one.
pub(super) fn csc_upper(h: &DMatrix<f64>) -> CscMatrix<f64> {
    let n = h.ncols();
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in 0..n {
        for r in 0..=c {
            let v = 0.5 * (h[(r, c)] + h[(c, r)]);
            if v != 0.0 || r == c {
                rowval.push(r);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(n, n, colptr, rowval, nzval)
}

/// clarabel's settings; `max_iter` caps the interior-point iterations (a small subproblem that
/// has not converged in a few dozen is stuck, and its answer is judged by the outer loop anyway).
pub(super) fn settings(max_iter: u32) -> clarabel::solver::DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(max_iter)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .expect("valid clarabel settings")
}

pub(super) fn solved(status: SolverStatus, x: &[f64]) -> bool {
    // An interior-point run that stalls near the optimum still returns a usable point; the
    // accept/reject test on the true objective decides whether to take it.
    matches!(
        status,
        SolverStatus::Solved | SolverStatus::AlmostSolved | SolverStatus::InsufficientProgress
    ) && x.iter().all(|v| v.is_finite())
}

/// clarabel on the box QP; `unit_step` also rescales the variables to a unit step length.
pub(super) fn box_qp_ipm(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
    unit_step: bool,
    trace: bool,
) -> Result<Vec<f64>, String> {
    let p = g.len();
    // Normalise to unit size, which an interior-point method needs to be accurate: with
    // c = 1 / max diag(H) and the step length alpha = c |g|_inf, solve for u = s / alpha
    // `min 1/2 u^T (c H) u + (g / |g|_inf)^T u`, the same minimiser up to the scale alpha.
    let c = 1.0 / h.diagonal().max().max(f64::MIN_POSITIVE);
    let (gmax, alpha) = if unit_step {
        let gmax = g.amax().max(f64::MIN_POSITIVE);
        (gmax, c * gmax)
    } else {
        (1.0 / c, 1.0)
    };
    let P = csc_upper(&(h * c));
    // [I; -I] u + slack = [hi; -lo] / alpha, slack >= 0.
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in 0..p {
        rowval.extend([c, p + c]);
        nzval.extend([1.0, -1.0]);
        colptr.push(rowval.len());
    }
    let A = CscMatrix::new(2 * p, p, colptr, rowval, nzval);
    let mut b: Vec<f64> = hi.iter().map(|v| v / alpha).collect();
    b.extend(lo.iter().map(|v| -v / alpha));
    let cones = [NonnegativeConeT(2 * p)];
    let q: Vec<f64> = g.iter().map(|v| v / gmax).collect();
    let mut solver = DefaultSolver::new(&P, &q, &A, &b, &cones, settings(50)).map_err(|e| e.to_string())?;
    solver.solve();
    if trace {
        eprintln!(
            "box qp: {:?} after {} iterations",
            solver.solution.status, solver.solution.iterations
        );
    }
    if !solved(solver.solution.status, &solver.solution.x) {
        return Err(format!("clarabel: {:?}", solver.solution.status));
    }
    // Clamp the interior-point answer onto the box exactly: bounds must hold to the last bit.
    let s: Vec<f64> = solver
        .solution
        .x
        .iter()
        .zip(lo.iter().zip(hi))
        .map(|(v, (l, u))| (v * alpha).clamp(*l, *u))
        .collect();
    Ok(polish(h, g, &[], lo, hi, s))
}

/// Active-set polish of an interior-point answer (as OSQP does): an IPM stops a little inside
/// the bounds it should sit on and a little off the kinks it should sit at. Take the variables
/// within a whisker of a bound as fixed there and the kink points whose linearised residual
/// (nearly) vanishes as fitted exactly, solve that equality-constrained QP exactly
/// (`[H C^T; C 0]`), and keep the result when it is a KKT point: primal feasible, the bound
/// multipliers of the right sign and each kink multiplier inside the unit ball (a subgradient
/// of its norm). Otherwise the interior-point answer stands.
pub(super) fn polish(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    lo: &[f64],
    hi: &[f64],
    s: Vec<f64>,
) -> Vec<f64> {
    let sv = DVector::from_column_slice(&s);
    // -1 at lower bound, +1 at upper, 0 free. An interior-point answer sits up to ~1e-4 of the box width inside a bound it should touch.
    let side = sides(&s, lo, hi, 1e-4);
    // A kink point that the IPM did not bring (nearly) to zero has a smooth loss at the
    // solution that this linear polish cannot represent.
    if kinks
        .iter()
        .any(|(r, jk)| (r + jk * &sv).norm() > 1e-3 * r.norm().max(1e-12))
    {
        return s;
    }
    kkt_attempt(h, g, kinks, &side, lo, hi, true).unwrap_or(s)
}

/// Quadratic model plus exact cones for the kink points:
/// `min g^T s + 1/2 s^T H s + sum_k t_k` s.t. `|r_k + J_k s| <= t_k`, `lo <= s <= hi`.
pub(super) fn hybrid_step(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    lo: &[f64],
    hi: &[f64],
    trace: bool,
) -> Result<Vec<f64>, String> {
    if trace {
        eprintln!("   clarabel hybrid nk={}", kinks.len());
    }
    // (Its KKT fast paths were already tried by `qp_step`, the only caller.)
    if kinks.is_empty() {
        return box_qp(h, g, lo, hi, trace);
    }
    let p = g.len();
    let nk = kinks.len();
    let nv = p + nk;
    let c = 1.0 / h.diagonal().max().max(f64::MIN_POSITIVE);
    let mut hh = DMatrix::zeros(nv, nv);
    hh.view_mut((0, 0), (p, p)).copy_from(&(h * c));
    let P = csc_upper(&hh);
    let mut q: Vec<f64> = g.iter().map(|v| v * c).collect();
    q.extend(std::iter::repeat_n(c, nk));
    let (mut ti, mut tj, mut tv, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for c in 0..p {
        ti.extend([c, p + c]);
        tj.extend([c, c]);
        tv.extend([1.0, -1.0]);
    }
    b.extend_from_slice(hi);
    b.extend(lo.iter().map(|v| -v));
    let mut row = 2 * p;
    let mut cones: Vec<SupportedConeT<f64>> = vec![NonnegativeConeT(2 * p)];
    for (k, (r, jk)) in kinks.iter().enumerate() {
        ti.push(row);
        tj.push(p + k);
        tv.push(-1.0);
        b.push(0.0);
        row += 1;
        for a in 0..3 {
            for c in 0..p {
                if jk[(a, c)] != 0.0 {
                    ti.push(row);
                    tj.push(c);
                    tv.push(-jk[(a, c)]);
                }
            }
            b.push(r[a]);
            row += 1;
        }
        cones.push(SecondOrderConeT(4));
    }
    let A = CscMatrix::new_from_triplets(row, nv, ti, tj, tv);
    let mut solver = DefaultSolver::new(&P, &q, &A, &b, &cones, settings(50)).map_err(|e| e.to_string())?;
    solver.solve();
    if !solved(solver.solution.status, &solver.solution.x) {
        return Err(format!("clarabel: {:?}", solver.solution.status));
    }
    let s: Vec<f64> = solver.solution.x[..p]
        .iter()
        .zip(lo.iter().zip(hi))
        .map(|(v, (l, u))| v.clamp(*l, *u))
        .collect();
    Ok(polish(h, g, kinks, lo, hi, s))
}

/// The exact linearised subproblem as an SOCP; returns the step and the model value at it.
pub(super) fn cone_step(
    objective: Objective,
    delta: f64,
    r: &DVector<f64>,
    J: &DMatrix<f64>,
    lo: &[f64],
    hi: &[f64],
) -> Result<Vec<f64>, String> {
    let p = J.ncols();
    let n = r.len() / 3;
    // Variables z = [s (p), t (n)] for sum-norm; [s (p), w (n), v (n)] for Huber (t = w + v).
    let huber = objective == Objective::Huber;
    let nv = if huber { p + 2 * n } else { p + n };
    let mut trip_i = Vec::new();
    let mut trip_j = Vec::new();
    let mut trip_v = Vec::new();
    let mut b = Vec::new();
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
    let mut row = 0;
    // Box on s.
    for (c, u) in hi.iter().enumerate() {
        trip_i.push(row);
        trip_j.push(c);
        trip_v.push(1.0);
        b.push(*u);
        row += 1;
    }
    for (c, l) in lo.iter().enumerate() {
        trip_i.push(row);
        trip_j.push(c);
        trip_v.push(-1.0);
        b.push(-l);
        row += 1;
    }
    if huber {
        for k in 0..n {
            trip_i.push(row);
            trip_j.push(p + n + k);
            trip_v.push(-1.0);
            b.push(0.0);
            row += 1;
        }
    }
    let nonneg = row;
    cones.push(NonnegativeConeT(nonneg));
    for k in 0..n {
        // (t_k, r_k + J_k s) in SOC: slack = b - A z.
        trip_i.push(row);
        trip_j.push(p + k);
        trip_v.push(-1.0);
        if huber {
            trip_i.push(row);
            trip_j.push(p + n + k);
            trip_v.push(-1.0);
        }
        b.push(0.0);
        row += 1;
        for a in 0..3 {
            for c in 0..p {
                let v = J[(3 * k + a, c)];
                if v != 0.0 {
                    trip_i.push(row);
                    trip_j.push(c);
                    trip_v.push(-v);
                }
            }
            b.push(r[3 * k + a]);
            row += 1;
        }
        cones.push(SecondOrderConeT(4));
    }
    let A = CscMatrix::new_from_triplets(row, nv, trip_i, trip_j, trip_v);
    let mut q = vec![0.0; nv];
    let P = if huber {
        for qk in q.iter_mut().skip(p + n) {
            *qk = delta;
        }
        let mut colptr = vec![0; p + 1];
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        for k in 0..n {
            rowval.push(p + k);
            nzval.push(1.0);
            colptr.push(rowval.len());
        }
        colptr.extend(std::iter::repeat_n(rowval.len(), n));
        CscMatrix::new(nv, nv, colptr, rowval, nzval)
    } else {
        for qk in q.iter_mut().skip(p) {
            *qk = 1.0;
        }
        CscMatrix::zeros((nv, nv))
    };
    let mut solver = DefaultSolver::new(&P, &q, &A, &b, &cones, settings(200)).map_err(|e| e.to_string())?;
    solver.solve();
    if !solved(solver.solution.status, &solver.solution.x) {
        return Err(format!("clarabel: {:?}", solver.solution.status));
    }
    Ok(solver.solution.x[..p]
        .iter()
        .zip(lo.iter().zip(hi))
        .map(|(v, (l, u))| v.clamp(*l, *u))
        .collect())
}
