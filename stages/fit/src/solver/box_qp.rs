//! The box QP `min g^T s + 1/2 s^T H s`, `lo <= s <= hi`: a Cholesky solve when the Newton
//! step stays inside the box, else a primal active-set method, clarabel only when both fail.

use nalgebra::{DMatrix, DVector};

use super::clarabel_glue::box_qp_ipm;

/// The unconstrained minimiser `-H^-1 g` when it lies inside the box, where it *is* the box QP's
/// solution: a Cholesky solve gives it to full precision (an interior-point method on a matrix
/// with condition 1e8 does not), and most iterations near the optimum end here.
pub(super) fn newton_inside(h: &DMatrix<f64>, g: &DVector<f64>, lo: &[f64], hi: &[f64]) -> Option<Vec<f64>> {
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
pub(super) fn active_set_qp(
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
pub(super) fn box_qp(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    lo: &[f64],
    hi: &[f64],
    trace: bool,
) -> Result<Vec<f64>, String> {
    if let Some(s) = newton_inside(h, g, lo, hi) {
        return Ok(s);
    }
    // First on the unit-size problem, then, if that fails, on the curvature-normalised one.
    box_qp_ipm(h, g, lo, hi, true, trace).or_else(|_| box_qp_ipm(h, g, lo, hi, false, trace))
}

/// Which side of the box each variable of `s` sits on: -1 lower, +1 upper, 0 inside.
pub(super) fn sides(s: &[f64], lo: &[f64], hi: &[f64], tol: f64) -> Vec<i8> {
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
