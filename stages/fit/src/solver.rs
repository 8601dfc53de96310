//! The sequential convex programming engine. At each iterate `x` the residuals are linearised
//! with the analytic Jacobian and a convex subproblem is solved with clarabel inside the box
//! bounds intersected with an infinity-norm trust region:
//! - `Subproblem::Quadratic` (default): the quadratic model of the objective
//!   (Gauss–Newton for least squares; the loss's exact Hessian in `r` for sum-norm and Huber),
//!   a P-variable box QP whatever the number of points, solved exactly by a primal active-set
//!   method (clarabel where points sit at their kink or a face is singular);
//! - `Subproblem::Cone`: the exact linearised objective as a second-order cone program
//!   (`min sum t_j` s.t. `|r_j + J_j s| <= t_j` for sum-norm; its Huber analogue), with N cones.
//!
//! A step is accepted or the region shrunk by the ratio of actual to predicted decrease. A
//! steady crawl along a curved valley towards a bound (a weak direction such as the paper's
//! d2 / alpha3 pair) is cut short by pinning the leading variable on that bound and
//! re-solving the rest, kept only when lower. Both
//! subproblems have the same fixed points (the KKT points of the bounded problem), so they reach
//! the same optimum; the quadratic one does it in O(P^3) per iteration after an O(N P^2)
//! accumulation. The outcome (status, iterations, history) is data; only the binary decides
//! what is fatal.

#![allow(non_snake_case)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT, SolverStatus,
    SupportedConeT,
};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::problem::{Objective, Problem};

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

/// Valley jumps are tried only when the model's predicted decrease is below this fraction of
/// the objective.
const VALLEY_PHASE: f64 = 1e-4;

/// Damping factor after a step the model predicted within 10 %.
const MU_FAST: f64 = 1e-3;

/// The unpinned variable with the largest move in `v`.
fn leading(v: &[f64], pinned: &[bool]) -> Option<usize> {
    (0..v.len())
        .filter(|&i| !pinned[i])
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
}

/// Euclidean norm.
fn norm(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// Cosine of the angle between `a` and `b`; `None` when either is zero.
fn cosine(a: &[f64], b: &[f64]) -> Option<f64> {
    let dot: f64 = a.iter().zip(b).map(|(u, v)| u * v).sum();
    let (na, nb) = (norm(a), norm(b));
    (na > 0.0 && nb > 0.0).then(|| dot / (na * nb))
}

/// A crawl along a valley: the last four accepted points (`trail`, with their objective; the
/// last is the current iterate) make three displacements that point the same way (pairwise
/// cosine above 0.9) at a steady pace (within a factor of two). The leading variable is sent
/// to where the objective along the crawl says the valley bottoms out: the vertex of the
/// parabola through the objective at the last three points (as a function of that variable)
/// when it is convex and lies ahead inside the box, else the bound ahead — unless a jump to
/// that bound already failed (`failed`). Only a target more than four such steps away counts.
/// Returns the straight-line extrapolation that puts the leading variable there (clamped into
/// the box) and its index.
fn valley_jump(
    trail: &[(Vec<f64>, f64)],
    pinned: &[bool],
    failed: &[(usize, f64)],
) -> Option<(Vec<f64>, usize)> {
    if trail.len() < 4 {
        return None;
    }
    let crawl: Vec<Vec<f64>> = trail
        .windows(2)
        .map(|w| w[1].0.iter().zip(&w[0].0).map(|(a, b)| a - b).collect())
        .collect();
    let x = &trail[trail.len() - 1].0;
    for a in 0..crawl.len() {
        for b in a + 1..crawl.len() {
            if !cosine(&crawl[a], &crawl[b]).is_some_and(|c| c > 0.9) {
                return None;
            }
        }
    }
    // A crawl keeps its pace; steps that shrink geometrically are Newton converging.
    let sizes: Vec<f64> = crawl.iter().map(|c| norm(c)).collect();
    let (smin, smax) = sizes
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    if smax > 2.0 * smin {
        return None;
    }
    let n = crawl.len() as f64;
    let mean: Vec<f64> = (0..x.len())
        .map(|i| crawl.iter().map(|c| c[i]).sum::<f64>() / n)
        .collect();
    let lead = leading(&mean, pinned)?;
    let ahead = mean[lead].signum();
    let mut target = ahead;
    if let [.., (x1, f1), (x2, f2), (x3, f3)] = trail {
        let (t1, t2, t3) = (x1[lead], x2[lead], x3[lead]);
        if (t2 - t1) * ahead > 0.0 && (t3 - t2) * ahead > 0.0 {
            if let Some(vertex) = parabola_vertex([(t1, *f1), (t2, *f2), (t3, *f3)]) {
                if (vertex - x[lead]) * ahead > 0.0 && vertex.abs() < 1.0 {
                    target = vertex;
                }
            }
        }
    }
    if target.abs() == 1.0 && failed.contains(&(lead, target)) {
        return None;
    }
    let t = (target - x[lead]) / mean[lead];
    if !(t.is_finite() && t > 4.0) {
        return None;
    }
    let mut xj: Vec<f64> = x
        .iter()
        .zip(&mean)
        .map(|(xi, di)| (xi + t * di).clamp(-1.0, 1.0))
        .collect();
    xj[lead] = target;
    Some((xj, lead))
}

/// The vertex of the parabola `f = a (t - v)^2 + c` through three points (divided
/// differences), if it opens upwards.
fn parabola_vertex([(t1, f1), (t2, f2), (t3, f3)]: [(f64, f64); 3]) -> Option<f64> {
    let s1 = (f2 - f1) / (t2 - t1);
    let s2 = (f3 - f2) / (t3 - t2);
    let curvature = (s2 - s1) / (t3 - t1);
    (curvature > 0.0).then(|| 0.5 * (t1 + t2) - s1 / (2.0 * curvature))
}

/// Where the valley floor bottoms out along variable `lead`, from the last three floor points
/// (answers of sub-solves with `lead` pinned) if they step the same way and keep falling: the
/// vertex of the parabola through their objectives (beyond the last, inside the box, at most
/// eight of the last spacings on), the other variables extrapolated along the last chord. A
/// weak valley's floor is nearly quadratic over such a stretch, so one more pinned sub-solve
/// there replaces a crawl of several.
fn floor_vertex(floor: &[(usize, Vec<f64>, f64)], lead: usize) -> Option<Vec<f64>> {
    let [.., (l1, x1, f1), (l2, x2, f2), (l3, x3, f3)] = floor else {
        return None;
    };
    if *l1 != lead || *l2 != lead || *l3 != lead || !(f3 < f2 && f2 < f1) {
        return None;
    }
    let (t1, t2, t3) = (x1[lead], x2[lead], x3[lead]);
    let ahead = (t3 - t2).signum();
    if (t2 - t1) * ahead <= 0.0 || t3 == t2 {
        return None;
    }
    let vertex = parabola_vertex([(t1, *f1), (t2, *f2), (t3, *f3)])?;
    let k = (vertex - t3) / (t3 - t2);
    if !(k > 0.0 && k <= 8.0 && vertex.abs() < 1.0) {
        return None;
    }
    let mut xv: Vec<f64> = x3
        .iter()
        .zip(x2)
        .map(|(a, b)| (a + k * (a - b)).clamp(-1.0, 1.0))
        .collect();
    xv[lead] = vertex;
    Some(xv)
}

/// A rejected long step (its leading variable, the largest component, moves at least a tenth
/// of the box): along a curved valley the straight step leaves the valley floor, so its end is
/// kept only for the leading variable, which is pinned while the rest are re-solved. Two
/// places to pin it, tried in this order: the bound the step heads for (a weak valley often
/// runs all the way to it, and one sub-solve there replaces a crawl of several), then the
/// step's own end.
fn valley_step(x: &[f64], step: &[f64], pinned: &[bool]) -> Vec<(Vec<f64>, usize)> {
    let Some(lead) = leading(step, pinned) else {
        return vec![];
    };
    if step[lead].abs() < 0.1 {
        return vec![];
    }
    let end: Vec<f64> = x
        .iter()
        .zip(step)
        .map(|(a, b)| (a + b).clamp(-1.0, 1.0))
        .collect();
    let mut out = Vec::new();
    let bound = step[lead].signum();
    if end[lead] != bound {
        // Along the step's line (the valley's tangent) to where the leading variable hits it.
        let t = (bound - x[lead]) / step[lead];
        let mut at_bound: Vec<f64> = x
            .iter()
            .zip(step)
            .map(|(a, b)| (a + t * b).clamp(-1.0, 1.0))
            .collect();
        at_bound[lead] = bound;
        out.push((at_bound, lead));
    }
    out.push((end, lead));
    out
}

/// Build an upper-triangular CSC matrix from a dense symmetric one.
fn csc_upper(h: &DMatrix<f64>) -> CscMatrix<f64> {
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
fn settings(max_iter: u32) -> clarabel::solver::DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(max_iter)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .expect("valid clarabel settings")
}

fn solved(status: SolverStatus, x: &[f64]) -> bool {
    // An interior-point run that stalls near the optimum still returns a usable point; the
    // accept/reject test on the true objective decides whether to take it.
    matches!(
        status,
        SolverStatus::Solved | SolverStatus::AlmostSolved | SolverStatus::InsufficientProgress
    ) && x.iter().all(|v| v.is_finite())
}

/// The unconstrained minimiser `-H^-1 g` when it lies inside the box, where it *is* the box QP's
/// solution: a Cholesky solve gives it to full precision (an interior-point method on a matrix
/// with condition 1e8 does not), and most iterations near the optimum end here.
fn newton_inside(h: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Option<Vec<f64>> {
    let s = h.clone().cholesky()?.solve(&(-g));
    s.iter()
        .zip(lo.iter().zip(hi))
        .all(|(v, (l, u))| v.is_finite() && *v >= *l && *v <= *u)
        .then(|| s.iter().copied().collect())
}

/// Box QP `min g^T s + 1/2 s^T H s`, `lo <= s <= hi` (with `lo <= 0 <= hi`), by a primal
/// active-set method: exact in finitely many steps, each a Cholesky solve on the free
/// variables, and accurate where an interior-point method is not (weak directions with
/// curvature 1e-14 of the largest, whose optimum is on a bound). `warm` (-1 lower, +1 upper,
/// 0 free) is the starting face. `None` if a face's Hessian is not positive definite or the
/// method cycles; the caller then uses clarabel.
fn active_set_qp(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
    warm: &[i8],
) -> Option<Vec<f64>> {
    let p = g.len();
    // Jacobi scaling (unit diagonal) for the solves and the multiplier tests.
    let d: Vec<f64> = (0..p).map(|i| h[(i, i)].max(f64::MIN_POSITIVE).sqrt()).collect();
    let mut side: Vec<i8> = (0..p)
        .map(|i| if warm.len() == p { warm[i] } else { 0 })
        .collect();
    let mut s: Vec<f64> = (0..p)
        .map(|i| match side[i] {
            -1 => lo[i],
            1 => hi[i],
            _ => 0.0,
        })
        .collect();
    // Component i of the model's gradient H s + g.
    let grad = |i: usize, s: &[f64]| {
        let mut gi = g[i];
        for (k, sk) in s.iter().enumerate() {
            gi += h[(i, k)] * sk;
        }
        gi
    };
    for _ in 0..(10 * p + 10) {
        let free: Vec<usize> = (0..p).filter(|&i| side[i] == 0).collect();
        // Newton step on the face: H_FF dF = -(H s + g)_F.
        let mut step = vec![0.0; p];
        if !free.is_empty() {
            let nf = free.len();
            let mut hf = DMatrix::<f64>::zeros(nf, nf);
            let mut rf = DVector::<f64>::zeros(nf);
            for (a, &i) in free.iter().enumerate() {
                rf[a] = -grad(i, &s) / d[i];
                for (b, &k) in free.iter().enumerate() {
                    hf[(a, b)] = h[(i, k)] / (d[i] * d[k]);
                }
            }
            let df = hf.cholesky()?.solve(&rf);
            for (a, &i) in free.iter().enumerate() {
                step[i] = df[a] / d[i];
            }
        }
        // Longest feasible fraction of the step and the bound that blocks it.
        let mut alpha = 1.0;
        let mut block: Option<(usize, i8)> = None;
        for &i in &free {
            let (si, di) = (s[i], step[i]);
            if !di.is_finite() {
                return None;
            }
            let t = if si + di > hi[i] {
                ((hi[i] - si) / di, 1)
            } else if si + di < lo[i] {
                ((lo[i] - si) / di, -1)
            } else {
                continue;
            };
            if t.0 < alpha {
                alpha = t.0.max(0.0);
                block = Some((i, t.1));
            }
        }
        for &i in &free {
            s[i] = (s[i] + alpha * step[i]).clamp(lo[i], hi[i]);
        }
        if let Some((i, sd)) = block {
            side[i] = sd;
            s[i] = if sd < 0 { lo[i] } else { hi[i] };
            continue;
        }
        // The minimiser of this face: release the bound whose multiplier has the wrong sign
        // the most (gradient pointing into the box), or stop at a KKT point.
        let mut worst: Option<(usize, f64)> = None;
        for i in 0..p {
            if side[i] == 0 {
                continue;
            }
            // At a lower bound the multiplier is the gradient and must be >= 0.
            let wrong = -f64::from(side[i]) * grad(i, &s) / d[i];
            if wrong < 0.0 && worst.is_none_or(|(_, w)| wrong < w) {
                worst = Some((i, wrong));
            }
        }
        match worst {
            Some((i, _)) => side[i] = 0,
            None => return Some(s),
        }
    }
    None
}

/// Box QP `min g^T s + 1/2 s^T H s`, `lo <= s <= hi`.
fn box_qp(h: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Result<Vec<f64>, String> {
    if let Some(s) = newton_inside(h, g, lo, hi) {
        return Ok(s);
    }
    // First on the unit-size problem, then, if that fails, on the curvature-normalised one.
    box_qp_ipm(h, g, lo, hi, true).or_else(|_| box_qp_ipm(h, g, lo, hi, false))
}

/// clarabel on the box QP; `unit_step` also rescales the variables to a unit step length.
fn box_qp_ipm(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
    unit_step: bool,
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
    if std::env::var_os("DHCAL_DEBUG").is_some() {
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
fn polish(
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

/// Solve the QP with the bounds marked in `side` (-1 lower, +1 upper) held as equalities and
/// every kink point fitted exactly, through the KKT system `[H C^T; C 0]`; return the step if
/// it is a KKT point of the full subproblem (feasible, bound multipliers of the right sign, kink
/// multipliers in the unit ball), else, in `Err`, which kink points should not sit at zero (their multiplier left the unit
/// ball); an empty list means another test failed. Without `verify` the multiplier tests are
/// skipped: the minimiser of the model on that face, feasible and no worse than s = 0 (an
/// intermediate Newton step).
#[allow(clippy::too_many_arguments)]
fn kkt_attempt(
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

use crate::problem::Kink;

/// Quadratic model plus exact cones for the kink points:
/// `min g^T s + 1/2 s^T H s + sum_k t_k` s.t. `|r_k + J_k s| <= t_k`, `lo <= s <= hi`.
fn hybrid_step(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    lo: &[f64],
    hi: &[f64],
) -> Result<Vec<f64>, String> {
    if std::env::var_os("DHCAL_DEBUG").is_some() {
        eprintln!("   clarabel hybrid nk={}", kinks.len());
    }
    // (Its KKT fast paths were already tried by `qp_step`, the only caller.)
    if kinks.is_empty() {
        return box_qp(h, g, lo, hi);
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
fn cone_step(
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

/// Add to the model `(h2, g2)` the second-order expansion of one kink point's norm `|r + J s|`,
/// with `v` its residual and `n = |v|` at the expansion point: gradient `J^T u` (u = v / n),
/// curvature `J^T (I - u u^T) J / n`, or `J^T J / n` when `majorize` (a model that lies above
/// the norm). Expanded at s = 0 (`at` = `None`) the terms are accumulated in place; at another s
/// the curvature is formed apart, for the gradient's correction `- H_k s` (the model is in the
/// step s itself, not in its change).
fn add_norm_expansion(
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
fn newton_on_face(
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
const NEWTON_STEPS: usize = 12;
const NEWTON_TOL: f64 = 1e-9;

/// The hybrid subproblem's objective `g^T s + 1/2 s^T H s + sum_k |r_k + J_k s|`.
fn exact_model(h: &DMatrix<f64>, g: &DVector<f64>, kinks: &[Kink], s: &[f64]) -> f64 {
    let sv = DVector::from_column_slice(s);
    g.dot(&sv) + 0.5 * sv.dot(&(h * &sv)) + kinks.iter().map(|(r, jk)| (r + jk * &sv).norm()).sum::<f64>()
}

/// Which side of the box each variable of `s` sits on: -1 lower, +1 upper, 0 inside.
fn sides(s: &[f64], lo: &[f64], hi: &[f64], tol: f64) -> Vec<i8> {
    s.iter()
        .zip(lo.iter().zip(hi))
        .map(|(v, (l, u))| {
            let w = (u - l).max(f64::MIN_POSITIVE);
            if v - l <= tol * w {
                -1
            } else if u - v <= tol * w {
                1
            } else {
                0
            }
        })
        .collect()
}

/// The quadratic-model subproblem, cheapest route first: the previous iteration's active set
/// (bounds held, kink points fitted exactly) solved as a KKT system and verified; then no active
/// set; only when both fail an interior-point solve with clarabel, polished. Near the optimum
/// the active set stops changing and clarabel is not called at all.
fn qp_step(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    kinks: &[Kink],
    lo: &[f64],
    hi: &[f64],
    guess: &mut Vec<i8>,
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
        box_qp(h, g, lo, hi)?
    } else {
        hybrid_step(h, g, kinks, lo, hi)?
    };
    *guess = sides(&s, lo, hi, 1e-9);
    Ok(s)
}

/// Value of the linearised objective `sum loss(|r_j + J_j s|)`.
fn linear_model_value(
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

/// Minimise the problem's objective over `x in [-1, 1]^P` from `x = 0`.
pub fn solve(problem: &Problem, settings: &Settings) -> Outcome {
    solve_from(problem, settings, vec![0.0; problem.params.len()])
}

/// Minimise from a given start `x0` (clamped into the box).
pub fn solve_from(problem: &Problem, settings: &Settings, x0: Vec<f64>) -> Outcome {
    let free = vec![false; problem.params.len()];
    solve_pinned(problem, settings, x0, &free, true).0
}

/// Secant curvature corrections one quadratic model takes (see [`add_secant_curvature`])
/// before rejected steps are met by damping alone.
const SECANTS_PER_MODEL: usize = 2;

/// Put the curvature the objective shows along a rejected step `s` into the cached model: the
/// parabola through f(x), the exact slope g.s there and f(x + s) has curvature
/// c = 2 (f(x + s) - f(x) - g.s); where that exceeds the model's own s^T H s, H gains
/// (c - s^T H s) s s^T / |s|^4, so that the model agrees with the objective along s and is
/// unchanged across it. Only for a smooth model (no kink points, whose cones carry their own
/// curvature) and a step along which the objective is convex; `false` (nothing changed)
/// otherwise, or when the model already curves as much.
fn add_secant_curvature(cache: &mut ModelCache, s: &[f64], f: f64, f_trial: f64) -> bool {
    let (_, g, h, kinks, _) = cache;
    if !kinks.is_empty() || !f_trial.is_finite() {
        return false;
    }
    let sv = DVector::from_column_slice(s);
    let ss = sv.dot(&sv);
    if ss == 0.0 {
        return false;
    }
    let measured = 2.0 * (f_trial - f - g.dot(&sv));
    let model = sv.dot(&(&*h * &sv));
    // (A margin: a rejection at the model's own curvature is a matter for damping.)
    if !(measured > 1.01 * model && measured > 0.0) {
        return false;
    }
    let gamma = (measured - model) / (ss * ss);
    h.ger(gamma, &sv, &sv, 1.0);
    true
}

/// Iterations of one solve after which its models carry the residuals' own curvature
/// ([`Problem::residual_curvature`]): Newton's model rather than Gauss–Newton's. A solve that
/// has not converged by then is crawling along a curved weak valley — wide bounds make the
/// model's curvature along a near-null direction tiny, its steps there long, and the valley's
/// bend, which only that term sees, rejects them one after the other. Healthy solves end well
/// before (the demo's within 30), so they never pay its 2P Jacobian passes per model.
const CURVED_AFTER: usize = 100;

/// Why a solve that ran out of iterations is not at a KKT point, from its last 100 iterations:
/// how much the objective still fell over them and how many of their steps the objective
/// refused, which is what a crawl along a curved weak valley looks like.
fn max_iterations_message(max: usize, iterations: &[Iteration], f: f64) -> String {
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

/// `h += S` made positive semidefinite: the sum's eigenvalues replaced by their magnitudes
/// (a direction of negative curvature is as long a step as one of positive curvature, never an
/// unbounded one), so that the box QP stays convex.
fn add_residual_curvature(h: &mut DMatrix<f64>, s: &DMatrix<f64>) {
    let sum = &*h + s;
    let eig = nalgebra::SymmetricEigen::new((&sum + sum.transpose()) * 0.5);
    let lam = eig.eigenvalues.map(f64::abs);
    let v = &eig.eigenvectors;
    *h = v * DMatrix::from_diagonal(&lam) * v.transpose();
    *h = (&*h + h.transpose()) * 0.5;
}

/// A quadratic model cached at an iterate: value, gradient, Hessian (with the whisper of
/// damping), kink points, and whether a point sits at its kink there.
type ModelCache = (f64, DVector<f64>, DMatrix<f64>, Vec<Kink>, bool);

/// The cache of a model just built.
fn model_cache_of(
    problem: &Problem,
    settings: &Settings,
    m: crate::problem::QuadModel,
    kinks: Vec<Kink>,
) -> ModelCache {
    // A whisper of Levenberg damping keeps the QP strictly convex along exact null directions
    // (which then do not drift) without changing its answer elsewhere.
    let mut h = m.hessian;
    let lambda = settings.damping * h.diagonal().max().max(f64::MIN_POSITIVE);
    for i in 0..h.ncols() {
        h[(i, i)] += lambda;
    }
    (m.value, m.gradient, h, kinks, problem.kink_at(&m.kink))
}

/// The engine, with the variables marked in `pinned` held where `x0` has them. With `jumps`,
/// a crawl along a curved valley towards a bound (three accepted steps in nearly the same
/// direction, the bound still more than four such steps away) is cut short: the leading
/// variable is put on that bound, the rest re-solved with it pinned, and the result kept when
/// it is lower. The following iterations release it again, so the bound stays only where its
/// multiplier says it should.
fn solve_pinned(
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
        let v = cache.0;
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
            if std::env::var_os("DHCAL_DEBUG").is_some() {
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
                        if std::env::var_os("DHCAL_DEBUG").is_some() {
                            eprintln!("model build {it} forms the identifiability QR's factor too");
                        }
                        end_at_x = r;
                    }
                    let mut cache = model_cache_of(problem, settings, m, kinks);
                    if curved {
                        add_residual_curvature(&mut cache.2, &problem.residual_curvature(&x));
                    }
                    model_cache = Some(cache);
                }
                let (_, g, h, kinks, _) = model_cache.as_ref().expect("model");
                let mut hd = h.clone();
                for i in 0..hd.ncols() {
                    hd[(i, i)] += mu * h[(i, i)].max(f64::MIN_POSITIVE);
                }
                match qp_step(&hd, g, kinks, &lo, &hi, &mut guess) {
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
                    box_qp(&h, &g, &lo, &hi)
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
            |cache: &Option<ModelCache>| cache.as_ref().map_or_else(|| problem.has_kink(&x), |m| m.4);
        if std::env::var_os("DHCAL_DEBUG").is_some() {
            eprintln!(
                "it {it} mode {mode:?} f {f:.12e} pred {predicted:.3e} |s| {step_norm:.3e} mu {mu:.1e} x {:?} kinks {}", x.iter().map(|v| (v * 1e4).round() / 1e4).collect::<Vec<_>>(),
                model_cache.as_ref().map_or(0, |m| m.3.len())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rejected_steps_curvature_goes_into_the_model_along_it_only() {
        // Objective f(x) = x0^2 + 0.5 x1^2 + 2 (x0 + x1)^2 at x = (1, 0): a model that knows
        // only the first two terms (H = diag(2, 1)) misses the curvature along (1, 1).
        let f = |x: &[f64]| x[0] * x[0] + 0.5 * x[1] * x[1] + 2.0 * (x[0] + x[1]).powi(2);
        let x = [1.0, 0.0];
        let g = DVector::from_vec(vec![2.0 + 4.0, 4.0]);
        let h = DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 1.0]));
        let cache = |h: DMatrix<f64>| -> ModelCache { (f(&x), g.clone(), h, Vec::new(), false) };
        let s = [-0.5, -0.5];
        let trial = [x[0] + s[0], x[1] + s[1]];
        let mut c = cache(h.clone());
        assert!(add_secant_curvature(&mut c, &s, f(&x), f(&trial)));
        // Along s the corrected model is the objective (a quadratic: exactly)...
        let sv = DVector::from_column_slice(&s);
        let predicted = f(&x) + g.dot(&sv) + 0.5 * sv.dot(&(&c.2 * &sv));
        assert!(
            (predicted - f(&trial)).abs() < 1e-12,
            "{predicted} vs {}",
            f(&trial)
        );
        // ... across it unchanged, and it stays symmetric.
        let u = DVector::from_vec(vec![1.0, -1.0]);
        assert!((u.dot(&(&c.2 * &u)) - u.dot(&(&h * &u))).abs() < 1e-12);
        assert!((c.2[(0, 1)] - c.2[(1, 0)]).abs() < 1e-15);
        // Nothing when the model already curves as much along s, when the objective is
        // concave along it, for a zero step, or with kink points in the model.
        let mut exact = cache(DMatrix::from_row_slice(2, 2, &[6.0, 4.0, 4.0, 5.0]));
        assert!(!add_secant_curvature(&mut exact, &s, f(&x), f(&trial)));
        let mut c = cache(h.clone());
        assert!(!add_secant_curvature(&mut c, &s, f(&x), f(&x) + g.dot(&sv) - 1.0));
        assert!(!add_secant_curvature(&mut c, &[0.0, 0.0], f(&x), f(&x)));
        assert_eq!(c.2, h);
        let mut kinked = cache(h.clone());
        kinked
            .3
            .push((nalgebra::Vector3::zeros(), nalgebra::Matrix3xX::zeros(2)));
        assert!(!add_secant_curvature(&mut kinked, &s, f(&x), f(&trial)));
        assert_eq!(kinked.2, h);
    }

    #[test]
    fn three_floor_points_lead_to_the_parabolas_vertex() {
        // Floor points along variable 0 at t = -0.9, -0.7, -0.5, f = (t - 0.3)^2, variable 1
        // following as 0.1 + 0.5 t: the vertex t = 0.3, variable 1 extrapolated to 0.25.
        let point = |t: f64| (0, vec![t, 0.1 + 0.5 * t], (t - 0.3) * (t - 0.3));
        let floor = vec![point(-0.9), point(-0.7), point(-0.5)];
        let v = floor_vertex(&floor, 0).expect("a vertex ahead");
        assert!((v[0] - 0.3).abs() < 1e-12 && (v[1] - 0.25).abs() < 1e-12, "{v:?}");
        // Two points only, another variable's floor, a rise, a turn, a vertex behind, past the
        // bound, or too far ahead: no jump.
        assert!(floor_vertex(&floor[1..], 0).is_none());
        assert!(floor_vertex(&floor, 1).is_none());
        let mut rising = floor.clone();
        rising[2].2 = rising[1].2 + 1e-3;
        assert!(floor_vertex(&rising, 0).is_none());
        let turn = vec![point(-0.9), point(-0.5), point(-0.7)];
        assert!(floor_vertex(&turn, 0).is_none());
        let behind = vec![point(0.5), point(0.7), point(0.9)];
        assert!(floor_vertex(&behind, 0).is_none());
        let far = |t: f64| (0, vec![t, 0.0], (t - 1.5) * (t - 1.5));
        assert!(floor_vertex(&[far(-0.9), far(-0.7), far(-0.5)], 0).is_none());
        let slow = |t: f64| (0, vec![t, 0.0], (t - 0.9) * (t - 0.9));
        assert!(floor_vertex(&[slow(-0.9), slow(-0.85), slow(-0.8)], 0).is_none());
    }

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
            let cone = hybrid_step(&h, &g, &kinks, &lo, &hi).unwrap();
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

    /// A steady crawl of variable 0 from -0.8 upwards, 0.02 a step, with variable 1 following:
    /// four accepted points with their objective.
    fn crawl_along(f: impl Fn(f64) -> f64) -> Vec<(Vec<f64>, f64)> {
        (0..4)
            .map(|k| vec![-0.8 + 0.02 * k as f64, 0.1 + 0.001 * k as f64])
            .map(|x| {
                let v = f(x[0]);
                (x, v)
            })
            .collect()
    }

    #[test]
    fn a_crawl_jumps_to_the_valley_bottom_or_the_bound() {
        let pinned = [false, false];
        // Convex along the crawl with its bottom at 0.3: jump there, the follower extrapolated.
        let trail = crawl_along(|t| (t - 0.3).powi(2));
        let (xj, lead) = valley_jump(&trail, &pinned, &[]).expect("a jump");
        assert_eq!(lead, 0);
        assert!((xj[0] - 0.3).abs() < 1e-9, "{xj:?}");
        assert!((xj[1] - (0.103 + 0.05 * (0.3 + 0.74))).abs() < 1e-9, "{xj:?}");
        // Still falling at the bound: the bound; once a jump there failed, no jump.
        let trail = crawl_along(|t| (t - 3.0).powi(2));
        let (xj, _) = valley_jump(&trail, &pinned, &[]).expect("a jump");
        assert_eq!(xj[0], 1.0);
        assert!(valley_jump(&trail, &pinned, &[(0, 1.0)]).is_none());
        // The bottom just ahead (fewer than four steps): keep stepping.
        let trail = crawl_along(|t| (t + 0.7).powi(2));
        assert!(valley_jump(&trail, &pinned, &[]).is_none());
        // A pinned leader does not lead.
        let trail = crawl_along(|t| (t - 0.3).powi(2));
        let (_, lead) = valley_jump(&trail, &[true, false], &[]).expect("a jump");
        assert_eq!(lead, 1);
    }
}
