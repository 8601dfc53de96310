//! Identifiability of kinematic parameters from position-only data: which parameter
//! combinations the measured points can see, which they cannot, and how well.
//!
//! Everything works on the *column-scaled* Jacobian `J S` (stacked 3N x P, each column
//! multiplied by its parameter's scale, normally its bound), so singular values compare
//! parameters of different units on the footing of "how much the point moves when the
//! parameter moves across its range". Two tools:
//! - [`split_dependent`]: a greedy pass in parameter order that keeps a column when it adds a
//!   new direction and holds it otherwise; every held parameter comes with the exact
//!   combination of kept parameters that mimics it, which is how a null direction is named
//!   ("only `j2.d_m + j3.d_m` is visible").
//! - [`svd_summary`]: singular values, numerical rank, weak directions and the Borm–Menq
//!   observability index O1.

use nalgebra::{DMatrix, DVector};

use crate::kinematics::{lane, lane_inputs, LaneBuf, LANES};
use crate::{Observation, ParamId, Robot};

/// Relative size below which a column (or singular value) counts as exactly dependent.
pub const EXACT_TOL: f64 = 1e-7;

/// Relative singular value below which an identifiable direction is reported as weak.
pub const WEAK_RELATIVE: f64 = 1e-2;

/// Outcome of [`split_dependent`].
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    /// Columns kept (identifiable together), ascending.
    pub kept: Vec<usize>,
    /// Held columns: `(column, combination)` where `combination[k]` is the weight of kept
    /// column `kept[k]` such that `J[:, column] = sum_k combination[k] J[:, kept[k]]`; an
    /// all-zero combination with `zero_effect` means the column itself vanishes.
    pub held: Vec<Held>,
}

/// One held (dependent) column.
#[derive(Debug, Clone, PartialEq)]
pub struct Held {
    pub column: usize,
    /// The column does not move the point at all.
    pub zero_effect: bool,
    /// Weights over `Split::kept` reproducing this column.
    pub combination: Vec<f64>,
}

/// Column selection by pivoted, re-orthogonalised Gram–Schmidt: repeatedly keep the column with
/// the largest component outside the span of those kept so far (ties go to the lower index),
/// until every remaining component is below `tol` times the largest column norm; the rest are
/// held. Pivoting keeps the strong columns, so a held parameter is named by well-conditioned
/// combinations, never through a barely independent one. Deterministic.
pub fn split_dependent(j: &DMatrix<f64>, tol: f64) -> Split {
    split_dependent_deferring(j, tol, &[])
}

/// [`split_dependent`], with the columns marked in `deferred` taken only once no other column
/// is left outside the span of those kept: of an exactly dependent group, a deferred member is
/// held whenever an undeferred one can carry the group's combination instead. (The fit defers
/// the parameters sitting on a bound, so that a group's member on its bound is the one held,
/// and pinned there, while one off its bound carries the rest.) A deferred column that is
/// independent of the others is still kept. Missing entries count as not deferred.
pub fn split_dependent_deferring(j: &DMatrix<f64>, tol: f64, deferred: &[bool]) -> Split {
    let (m, p) = j.shape();
    let max_norm = (0..p)
        .map(|c| j.column(c).norm())
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut resid: Vec<DVector<f64>> = (0..p).map(|c| j.column(c).into_owned()).collect();
    let mut q: Vec<DVector<f64>> = Vec::new();
    let mut kept = Vec::new();
    let mut remaining: Vec<usize> = (0..p).collect();
    while m > 0 && !remaining.is_empty() {
        // Re-orthogonalise the remaining residuals against the newest basis vector twice.
        if let Some(b) = q.last() {
            for &c in &remaining {
                for _ in 0..2 {
                    let dot = b.dot(&resid[c]);
                    resid[c].axpy(-dot, b, 1.0);
                }
            }
        }
        let pick = |late: bool| {
            remaining
                .iter()
                .enumerate()
                .filter(|&(_, &c)| deferred.get(c).copied().unwrap_or(false) == late)
                .map(|(i, &c)| (i, resid[c].norm()))
                .fold(
                    (0, -1.0),
                    |acc, (i, n)| if n > acc.1 * (1.0 + 1e-12) { (i, n) } else { acc },
                )
        };
        let (mut pos, mut best) = pick(false);
        if best <= tol * max_norm {
            (pos, best) = pick(true);
        }
        if best <= tol * max_norm {
            break;
        }
        let c = remaining.remove(pos);
        // Full re-orthogonalisation of the chosen column against all kept ones.
        let mut v = resid[c].clone();
        for b in &q {
            let dot = b.dot(&v);
            v.axpy(-dot, b, 1.0);
        }
        let n = v.norm();
        q.push(v / n);
        kept.push(c);
    }
    kept.sort_unstable();
    let held_cols = remaining;
    let held = if kept.is_empty() {
        held_cols
            .into_iter()
            .map(|c| Held {
                column: c,
                zero_effect: true,
                combination: vec![],
            })
            .collect()
    } else {
        let jk = DMatrix::from_fn(m, kept.len(), |r, k| j[(r, kept[k])]);
        let svd = jk.clone().svd(true, true);
        held_cols
            .into_iter()
            .map(|c| {
                let col = j.column(c).into_owned();
                let zero_effect = col.norm() <= tol * max_norm;
                let combination = if zero_effect {
                    vec![0.0; kept.len()]
                } else {
                    svd.solve(&col, 1e-12 * svd.singular_values.max())
                        .map(|x| x.iter().copied().collect())
                        .unwrap_or_else(|_| vec![0.0; kept.len()])
                };
                Held {
                    column: c,
                    zero_effect,
                    combination,
                }
            })
            .collect()
    };
    Split { kept, held }
}

/// What mimics held column `h` of a split over `params` (column scales `scales`), in the units
/// the parameter names carry: per unit of the held parameter, how much of each kept parameter
/// moves the point the same way. Weights below 1e-6 are dropped, the rest rounded to 1e-9 so that
/// reports are stable; empty for a parameter that moves nothing.
pub fn mimicked_by(
    robot: &Robot,
    params: &[ParamId],
    scales: &[f64],
    kept: &[usize],
    h: &Held,
) -> std::collections::BTreeMap<String, f64> {
    let mut out = std::collections::BTreeMap::new();
    if h.zero_effect {
        return out;
    }
    let held = params[h.column];
    for (k, c) in kept.iter().zip(&h.combination) {
        // Scaled columns: J_h / s_h = sum c_k J_k / s_k, so dp_k = c_k s_k / s_h per unit dp_h.
        let w = c * scales[*k] / scales[h.column] * params[*k].display_scale() / held.display_scale();
        if w.abs() > 1e-6 {
            out.insert(params[*k].name(robot), (w * 1e9).round() / 1e9);
        }
    }
    out
}

/// Singular-value view of a scaled Jacobian.
#[derive(Debug, Clone, PartialEq)]
pub struct SvdSummary {
    /// Descending.
    pub singular_values: Vec<f64>,
    /// Right singular vectors, one per singular value (in scaled coordinates).
    pub directions: Vec<Vec<f64>>,
    /// Number of singular values above `EXACT_TOL * s_max`.
    pub rank: usize,
    /// Borm–Menq O1 = (s_1 ... s_L)^(1/L) / sqrt(m) over the L = rank non-zero values, with
    /// m the number of measured points.
    pub observability_o1: f64,
}

/// SVD summary of `j` (3N x P) for `points` measured points.
pub fn svd_summary(j: &DMatrix<f64>, points: usize) -> SvdSummary {
    let p = j.ncols();
    if p == 0 || j.nrows() == 0 {
        return SvdSummary {
            singular_values: vec![],
            directions: vec![],
            rank: 0,
            observability_o1: 0.0,
        };
    }
    // Thin SVD of a tall matrix through the P x P normal matrix would square the condition;
    // nalgebra's bidiagonal SVD on J itself keeps the small values honest.
    let svd = j.clone().svd(false, true);
    let v_t = svd.v_t.expect("requested V^T");
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| {
        svd.singular_values[b]
            .total_cmp(&svd.singular_values[a])
            .then(a.cmp(&b))
    });
    let mut singular_values: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    let mut directions: Vec<Vec<f64>> = order
        .iter()
        .map(|&i| {
            let mut v: Vec<f64> = v_t.row(i).iter().copied().collect();
            canonical_sign(&mut v);
            v
        })
        .collect();
    // A wide matrix (fewer rows than parameters) has P - rows extra null directions.
    while singular_values.len() < p {
        singular_values.push(0.0);
        directions.push(vec![0.0; p]);
    }
    let s_max = singular_values[0];
    let rank = singular_values.iter().filter(|&&s| s > EXACT_TOL * s_max).count();
    let log_sum: f64 = singular_values[..rank].iter().map(|s| s.ln()).sum();
    let observability_o1 = if rank > 0 {
        (log_sum / rank as f64).exp() / (points.max(1) as f64).sqrt()
    } else {
        0.0
    };
    SvdSummary {
        singular_values,
        directions,
        rank,
        observability_o1,
    }
}

/// Flip a direction so its largest-magnitude entry is positive (singular vectors have no sign).
pub fn canonical_sign(v: &mut [f64]) {
    let mut best = 0.0f64;
    let mut sign = 1.0;
    for x in v.iter() {
        if x.abs() > best.abs() + 1e-12 {
            best = *x;
            sign = x.signum();
        }
    }
    if sign < 0.0 {
        v.iter_mut().for_each(|x| *x = -*x);
    }
}

/// The R factor of a tall matrix (itself when it has no more rows than columns).
fn r_factor(m: DMatrix<f64>) -> DMatrix<f64> {
    if m.nrows() <= m.ncols() {
        m
    } else {
        m.qr().r()
    }
}

/// The R factor of the columns `cols` of the matrix whose R factor is `r` (as
/// [`scaled_jacobian`] returns): `J[:, c] = Q R[:, c]`, so no pass over the points is needed.
pub fn select_columns(r: &DMatrix<f64>, cols: &[usize]) -> DMatrix<f64> {
    r_factor(r.select_columns(cols))
}

/// The R factor (P x P, upper triangular) of the column-scaled Jacobian `J S` (3N x P) of
/// `params` for `robot` at the observed joints, by a streaming QR over blocks of points:
/// `R = qr([R; J_block]).R`. Since `J = Q R` with orthonormal `Q`, R has the singular values,
/// right singular vectors, column inner products and normal matrix `R^T R = J^T J` of J, in
/// O(P^2) memory whatever N, and without squaring the condition number as `J^T J` would.
pub fn scaled_jacobian(
    robot: &Robot,
    params: &[ParamId],
    scale: &[f64],
    points: &[Observation],
) -> DMatrix<f64> {
    let (joints, trig) = crate::observations::joint_tables(points);
    let approach: Option<Vec<i8>> = points.iter().any(|p| p.approach().is_some()).then(|| {
        points
            .iter()
            .flat_map(|p| p.approach().unwrap_or_else(|| vec![0; p.joints_rad.len()]))
            .collect()
    });
    scaled_jacobian_trig(robot, params, scale, &joints, &trig, approach.as_deref())
}

/// Points whose Jacobian rows are absorbed at once (192 rows of up to a few dozen columns:
/// the block stays in L1 cache while it is reduced).
pub const QR_BLOCK: usize = 64;

/// Points per unit of parallel work; fixed, so the result does not depend on the core count.
pub const QR_CHUNK: usize = 2048;

/// [`scaled_jacobian`] on the joint values of every point in a row (`joints`, `dof` per point
/// as the robot has) and their `[sin, cos]` (see [`crate::kinematics::joint_trig`]). Chunks
/// of [`QR_CHUNK`] points are reduced on their own threads, [`QR_BLOCK`] points at a time, and
/// their R factors merged in chunk order ([`Triangle::merge`]). A pass that walks the points
/// anyway (the fit's model build) forms the same factor, bit for bit, from the same pieces.
/// With play, compliance or joint parameters the points are walked at their link angles, with
/// `approach` (see [`crate::joint_errors`]).
pub fn scaled_jacobian_trig(
    robot: &Robot,
    params: &[ParamId],
    scale: &[f64],
    joints: &[f64],
    trig: &[[f64; 2]],
    approach: Option<&[i8]>,
) -> DMatrix<f64> {
    let p = params.len();
    let dof = robot.dof().max(1);
    let n = if robot.dof() == 0 { 0 } else { joints.len() / dof };
    let nl = robot.links.len();
    let plan = crate::joint_errors::ColumnPlan::new(robot, params);
    let cols = &plan.cols;
    let k = crate::Kinematics::new(robot);
    let walked = crate::joint_errors::tables(robot, &k, params, joints, trig, approach);
    let (joints, trig, tau) = (&walked.joints, &walked.trig, walked.tau());
    let chunks = crate::par::chunk_ranges(n, QR_CHUNK);
    let parts = crate::par::par_map(&chunks, |&(a, b)| {
        let mut tri = Triangle::new(p);
        let mut pad = Default::default();
        let mut lanes = LaneBuf::new(nl);
        let mut lane_out = vec![[[0.0; LANES]; 3]; p];
        let mut block = vec![0.0; 3 * QR_BLOCK * p];
        for start in (a..b).step_by(QR_BLOCK) {
            let end = (start + QR_BLOCK).min(b);
            let m = 3 * (end - start);
            // Four points at a time through the lane kernel (the last group padded).
            let mut i = start;
            while i < end {
                let (q, t, used) = lane_inputs(joints, trig, dof, i, end, &mut pad);
                k.columns_lanes(q, t, cols, scale, &mut lanes, &mut lane_out);
                if plan.has_factors() {
                    plan.apply_lanes(&mut lane_out, approach, tau, dof, i, used);
                }
                put_lanes(&mut block, m, i - start, &lane_out, used);
                i += used;
            }
            tri.absorb(&mut block[..m * p], m);
        }
        tri
    });
    Triangle::merge(parts, p)
}

/// Copy the columns of `used` lane points (`lane_out[c]`, points `at..at + used` of a block)
/// into a column-major block of `m` rows, three per point, as [`Triangle::absorb`] takes it.
#[inline]
pub fn put_lanes(block: &mut [f64], m: usize, at: usize, lane_out: &[crate::kinematics::Lane3], used: usize) {
    for (c, v) in lane_out.iter().enumerate() {
        for ln in 0..used {
            let o = c * m + 3 * (at + ln);
            block[o..o + 3].copy_from_slice(lane(v, ln).as_slice());
        }
    }
}

/// The upper-triangular factor of a streaming Householder QR, P x P row-major.
pub struct Triangle {
    p: usize,
    r: Vec<f64>,
}

impl Triangle {
    pub fn new(p: usize) -> Self {
        Triangle {
            p,
            r: vec![0.0; p * p],
        }
    }

    /// `R <- R factor of [R; B]` for the `m` rows of `b` (column-major, `b[c * m + i]`, left
    /// overwritten). Column k's reflector only touches row k of R (R is zero below its
    /// diagonal) and column k of B, so each step costs O(m (P - k)).
    pub fn absorb(&mut self, b: &mut [f64], m: usize) {
        let p = self.p;
        for k in 0..p {
            let (head, tail) = b.split_at_mut((k + 1) * m);
            let v = &head[k * m..];
            let sigma = crate::par::dot(v, v);
            if sigma == 0.0 {
                continue;
            }
            let x0 = self.r[k * p + k];
            let norm = (x0 * x0 + sigma).sqrt();
            let alpha = if x0 > 0.0 { -norm } else { norm };
            let v0 = x0 - alpha;
            let tau = 2.0 / (v0 * v0 + sigma);
            self.r[k * p + k] = alpha;
            // Two columns at a time (one pass over v for both), each updated exactly as alone.
            let row = &mut self.r[k * p + k + 1..(k + 1) * p];
            let mut cols = tail.chunks_exact_mut(m);
            let mut j = 0;
            while let Some(ba) = cols.next() {
                if let Some(bb) = cols.next() {
                    let (da, db) = crate::par::dot2(v, ba, bb);
                    let fa = tau * (v0 * row[j] + da);
                    let fb = tau * (v0 * row[j + 1] + db);
                    row[j] -= fa * v0;
                    row[j + 1] -= fb * v0;
                    for ((x, y), z) in ba.iter_mut().zip(bb.iter_mut()).zip(v) {
                        *x -= fa * z;
                        *y -= fb * z;
                    }
                    j += 2;
                } else {
                    let f = tau * (v0 * row[j] + crate::par::dot(v, ba));
                    row[j] -= f * v0;
                    for (x, y) in ba.iter_mut().zip(v) {
                        *x -= f * y;
                    }
                }
            }
        }
    }
}

impl Triangle {
    /// The R factor of the rows of every part's, stacked in order (an R factor is a block of P
    /// rows like any other), as a P x P matrix.
    pub fn merge(parts: impl IntoIterator<Item = Triangle>, p: usize) -> DMatrix<f64> {
        let mut total = Triangle::new(p);
        let mut rows = vec![0.0; p * p];
        for part in parts {
            for c in 0..p {
                for r in 0..p {
                    rows[c * p + r] = part.r[r * p + c];
                }
            }
            total.absorb(&mut rows, p);
        }
        DMatrix::from_row_slice(p, p, &total.r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_split_names_the_combination() {
        // Columns: a, b, a + 2b, 0, c. Pivoting keeps the strongest: a + 2b, then a, then c;
        // b = (a + 2b - a) / 2 is held.
        let j = DMatrix::from_row_slice(
            4,
            5,
            &[
                1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 3.0,
                0.0, 0.0,
            ],
        );
        let s = split_dependent(&j, EXACT_TOL);
        assert_eq!(s.kept, vec![0, 2, 4]);
        assert_eq!(s.held.len(), 2);
        assert_eq!(s.held[0].column, 1);
        assert!(!s.held[0].zero_effect);
        let c = &s.held[0].combination;
        assert!(
            (c[0] + 0.5).abs() < 1e-12 && (c[1] - 0.5).abs() < 1e-12 && c[2].abs() < 1e-12,
            "{c:?}"
        );
        assert!(s.held[1].zero_effect);
        let sv = svd_summary(&j, 1);
        assert_eq!(sv.rank, 3);
    }
}
