//! dhcal-design: plan the measurement before recording. Of a set of candidate poses
//! (`dhcal.candidates/1`), choose the K whose measurement identifies the free DH parameters best,
//! and predict how well: the standard error of every identifiable parameter, observability
//! indices, and the position error left over the workspace, for the design, for all candidates
//! and for a random K-subset (`dhcal.design/1`).
//!
//! The free set and bounds are dhcal-fit's ([`resolve_free`], [`resolve_bounds`]). Each
//! candidate `j` contributes the 3 x r block `A_j` of the bound-scaled Jacobian (column = d
//! position / d parameter x its bound) over the r parameters the whole candidate set identifies
//! (the rest, null directions, are held at nominal as dhcal-fit holds them: [`split_dependent`]
//! on all candidates). A set S has the information matrix `M(S) = sum_{j in S} A_j^T A_j`; for
//! isotropic noise sigma per point the least-squares covariance of the scaled parameters is
//! `sigma^2 M^-1`. D-optimal maximises `ln det M`, A-optimal minimises `trace M^-1`: a greedy
//! start (each step the candidate with the largest gain, by the matrix determinant lemma or
//! Sherman–Morrison–Woodbury on a 3 x 3 block), then a modified Fedorov exchange (each chosen
//! point in turn swapped for the unchosen one that improves the criterion most, while any
//! does). A ridge of [`RIDGE`] times the mean per-point information keeps M invertible until
//! the chosen points' M has full rank, and is dropped from then on (a swap that would make M
//! singular again is never taken). Ties go to the lower candidate index, so
//! the same inputs give the same design, byte for byte.

use std::collections::BTreeMap;
use std::path::Path;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::identifiability::{scaled_jacobian_trig, split_dependent, EXACT_TOL};
use dhcal_core::kinematics::{joint_trig, PointJacobian};
use dhcal_core::params::{resolve_bounds, resolve_free};
use dhcal_core::{Error, JointKind, Kinematics, ParamId, Result, Robot};
use nalgebra::{DMatrix, SMatrix};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Schema tag of a candidate set.
pub const CANDIDATES_SCHEMA: &str = "dhcal.candidates/1";
/// Schema tag of a design.
pub const DESIGN_SCHEMA: &str = "dhcal.design/1";
/// Default 1-sigma isotropic measurement noise per point (m), the paper's tracker.
pub const DEFAULT_SIGMA_M: f64 = 0.00028;
/// Ridge of the information matrix during selection, relative to the mean per-point,
/// per-parameter information.
pub const RIDGE: f64 = 1e-9;

/// One candidate pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub id: String,
    /// One value per movable link, rad (m for a prismatic joint).
    pub joints_rad: Vec<f64>,
    /// Optional further fields (e.g. `group`), carried through.
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// `dhcal.candidates/1`: the poses a design may choose from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidates {
    pub schema: String,
    pub points: Vec<Candidate>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// Design criterion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// Maximise `ln det M`.
    DOptimal,
    /// Minimise `trace M^-1`.
    AOptimal,
}

impl Objective {
    /// The name as the flag and the artefact write it.
    pub fn name(self) -> &'static str {
        match self {
            Objective::DOptimal => "d-optimal",
            Objective::AOptimal => "a-optimal",
        }
    }
}

/// Everything but the files.
#[derive(Debug, Clone)]
pub struct Options {
    pub count: usize,
    pub objective: Objective,
    pub free: Vec<String>,
    pub fix: Vec<String>,
    pub bounds: Vec<String>,
    pub sigma_m: f64,
    pub seed: u64,
}

/// SplitMix64 of `x`: a fixed, well-mixed hash (as dhcal-crossval's).
fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Uniform in [0, 1) from a counter-based stream: value `i` of stream `seed`.
fn uniform(seed: u64, i: u64) -> f64 {
    (splitmix64(seed ^ splitmix64(i)) >> 11) as f64 / (1u64 << 53) as f64
}

/// The random K-subset of `n` candidates for `seed`: the first `k` in the order of a SplitMix64
/// hash of the seed and the index, returned ascending.
pub fn random_subset(n: usize, k: usize, seed: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (splitmix64(seed ^ splitmix64(i as u64)), i));
    let mut s: Vec<usize> = order.into_iter().take(k).collect();
    s.sort_unstable();
    s
}

/// `count` poses uniform in joint space within the model's joint limits (a revolute joint
/// without limits in [-pi, pi]; a prismatic joint without limits is refused), ids `c0001`...
/// Value `d` of pose `i` is `lo + (hi - lo) u` with `u` SplitMix64 of `seed` and `i * dof + d`.
pub fn generate_candidates(robot: &Robot, robot_file: &str, count: usize, seed: u64) -> Result<Candidates> {
    let mut ranges = Vec::new();
    for (li, l) in robot.links.iter().enumerate() {
        match (l.joint, l.limits) {
            (JointKind::Fixed, _) => {}
            (_, Some([lo, hi])) => ranges.push((lo, hi)),
            (JointKind::Revolute, None) => ranges.push((-std::f64::consts::PI, std::f64::consts::PI)),
            (JointKind::Prismatic, None) => {
                return Err(Error::input(
                    robot_file,
                    format!("field links[{li}].limits"),
                    format!(
                        "prismatic joint {:?} has no limits: candidates need its range in metres",
                        l.name
                    ),
                ))
            }
        }
    }
    if count == 0 {
        return Err(Error::usage("--count 0: expected at least one candidate"));
    }
    let dof = ranges.len();
    let width = count.to_string().len().max(4);
    let points = (0..count)
        .map(|i| Candidate {
            id: format!("c{:0width$}", i + 1),
            joints_rad: ranges
                .iter()
                .enumerate()
                .map(|(d, &(lo, hi))| lo + (hi - lo) * uniform(seed, (i * dof + d) as u64))
                .collect(),
            extra: BTreeMap::new(),
        })
        .collect();
    Ok(Candidates {
        schema: CANDIDATES_SCHEMA.to_string(),
        points,
        provenance: None,
    })
}

/// Check a decoded candidate set against the robot: joint counts and finite values.
pub fn validate_candidates(c: &Candidates, file: &str, dof: usize) -> Result<()> {
    if c.points.is_empty() {
        return Err(Error::input(
            file,
            "field points",
            "no candidates (expected at least one)",
        ));
    }
    let mut seen = std::collections::BTreeSet::new();
    for (i, p) in c.points.iter().enumerate() {
        if p.joints_rad.len() != dof {
            return Err(Error::input(
                file,
                format!("field points[{i}].joints_rad"),
                format!(
                    "point {:?} has {} joint values; the robot has {dof} movable joints",
                    p.id,
                    p.joints_rad.len()
                ),
            ));
        }
        if let Some(d) = p.joints_rad.iter().position(|v| !v.is_finite()) {
            return Err(Error::input(
                file,
                format!("field points[{i}].joints_rad[{d}]"),
                format!("point {:?}: expected a finite joint value", p.id),
            ));
        }
        if !seen.insert(p.id.as_str()) {
            return Err(Error::input(
                file,
                format!("field points[{i}].id"),
                format!("duplicate id {:?}", p.id),
            ));
        }
    }
    Ok(())
}

/// The identifiable part of the bound-scaled Jacobian at every candidate.
#[derive(Debug, Clone)]
pub struct Model {
    /// Free parameters (dhcal-fit's set), parameter-index order.
    pub free: Vec<ParamId>,
    /// Their bounds (SI), which are also their column scales.
    pub bounds: Vec<f64>,
    /// Indices into `free` of the identifiable ones (the columns of `a`).
    pub kept: Vec<usize>,
    /// Indices into `free` of those held at nominal (null directions of all candidates).
    pub held: Vec<usize>,
    /// Number of candidates.
    pub n: usize,
    /// `r = kept.len()`.
    pub r: usize,
    /// Row-major blocks: `a[(j * 3 + row) * r + c]`.
    pub a: Vec<f64>,
}

impl Model {
    /// The 3 x r block of candidate `j`.
    fn block(&self, j: usize) -> &[f64] {
        &self.a[j * 3 * self.r..(j + 1) * 3 * self.r]
    }

    /// `M(S) = sum_{j in S} A_j^T A_j`.
    pub fn information(&self, set: &[usize]) -> DMatrix<f64> {
        let r = self.r;
        let mut m = DMatrix::zeros(r, r);
        for &j in set {
            let b = self.block(j);
            for row in 0..3 {
                let v = &b[row * r..(row + 1) * r];
                for c in 0..r {
                    for d in c..r {
                        m[(c, d)] += v[c] * v[d];
                    }
                }
            }
        }
        for c in 0..r {
            for d in 0..c {
                m[(c, d)] = m[(d, c)];
            }
        }
        m
    }
}

/// Build the [`Model`] for `robot` at `joints` (one row per candidate).
pub fn build_model(robot: &Robot, joints: &[Vec<f64>], opts: &Options) -> Result<Model> {
    let free = resolve_free(robot, &opts.free, &opts.fix)?;
    if free.is_empty() {
        return Err(Error::usage("no free parameters (--fix holds them all)"));
    }
    if let Some(p) = free.iter().find(|p| !p.is_geometric()) {
        return Err(Error::usage(format!(
            "{} is a joint parameter: dhcal-design plans the geometric parameters (a candidate pose has no \
             approach direction to plan a play or compliance with); --fix it",
            p.name(robot)
        )));
    }
    let bounds = resolve_bounds(robot, &free, &opts.bounds)?;
    let flat: Vec<f64> = joints.iter().flatten().copied().collect();
    let trig = joint_trig(&flat);
    let rf = scaled_jacobian_trig(robot, &free, &bounds, &flat, &trig, None);
    let split = split_dependent(&rf, EXACT_TOL);
    let kept = split.kept.clone();
    let held: Vec<usize> = split.held.iter().map(|h| h.column).collect();
    let r = kept.len();
    let nl = robot.links.len();
    let k = Kinematics::new(robot);
    let mut buf = PointJacobian::new(nl);
    let mut a = vec![0.0; joints.len() * 3 * r];
    for (j, q) in joints.iter().enumerate() {
        k.jacobian_into(q, &mut buf);
        for (c, &f) in kept.iter().enumerate() {
            let col = buf.columns[free[f].index(nl)] * bounds[f];
            for row in 0..3 {
                a[(j * 3 + row) * r + c] = col[row];
            }
        }
    }
    Ok(Model {
        free,
        bounds,
        kept,
        held,
        n: joints.len(),
        r,
        a,
    })
}

type M3 = SMatrix<f64, 3, 3>;
type M6 = SMatrix<f64, 6, 6>;

/// Inverse of a symmetric positive definite matrix (None when it is not).
fn spd_inverse(m: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    m.clone().cholesky().map(|c| c.inverse())
}

/// `A_j W` (3 x r, row-major) into `out`, with `w` the symmetric r x r W as a flat array (row
/// or column major alike): each row of the result is a sum of W's rows.
fn times_w(model: &Model, w: &[f64], j: usize, out: &mut [f64]) {
    let r = model.r;
    let b = model.block(j);
    for row in 0..3 {
        let v = &b[row * r..(row + 1) * r];
        let o = &mut out[row * r..(row + 1) * r];
        o.fill(0.0);
        for (c, &x) in v.iter().enumerate() {
            for (oc, wc) in o.iter_mut().zip(&w[c * r..(c + 1) * r]) {
                *oc += x * wc;
            }
        }
    }
}

/// 3 x 3 product `X Y^T` of two 3 x r row-major blocks.
fn xyt(x: &[f64], y: &[f64], r: usize) -> M3 {
    // Nine independent sums advanced together (not nine dependent chains one after another).
    let (x0, x1, x2) = (&x[..r], &x[r..2 * r], &x[2 * r..3 * r]);
    let (y0, y1, y2) = (&y[..r], &y[r..2 * r], &y[2 * r..3 * r]);
    let mut acc = [0.0f64; 9];
    for k in 0..r {
        let (a0, a1, a2) = (x0[k], x1[k], x2[k]);
        let (b0, b1, b2) = (y0[k], y1[k], y2[k]);
        acc[0] += a0 * b0;
        acc[1] += a0 * b1;
        acc[2] += a0 * b2;
        acc[3] += a1 * b0;
        acc[4] += a1 * b1;
        acc[5] += a1 * b2;
        acc[6] += a2 * b0;
        acc[7] += a2 * b1;
        acc[8] += a2 * b2;
    }
    M3::from_row_slice(&acc)
}

/// The criterion's gain from adding block `j`: `ln det(I + H)` (D) or the decrease of
/// `trace M^-1`, `trace((I + H)^-1 Q)` (A), with `H = A W A^T`, `Q = (A W)(A W)^T`.
fn add_gain(objective: Objective, aw: &[f64], a: &[f64], r: usize) -> f64 {
    let h = xyt(aw, a, r) + M3::identity();
    match objective {
        Objective::DOptimal => {
            let d = h.determinant();
            if d > 0.0 {
                d.ln()
            } else {
                f64::NEG_INFINITY
            }
        }
        Objective::AOptimal => match h.try_inverse() {
            Some(hi) => (hi * xyt(aw, aw, r)).trace(),
            None => f64::NEG_INFINITY,
        },
    }
}

/// What a swap's gain needs of the chosen block `i` at the current W: `G_ii = A_i W A_i^T`,
/// `Q_ii = (A_i W)(A_i W)^T` and, when it is invertible, `(I - G_ii)^-1` with its determinant.
struct Outgoing {
    gii: M3,
    qii: M3,
    schur: Option<(M3, f64)>,
}

impl Outgoing {
    fn new(aw_i: &[f64], a_i: &[f64], r: usize) -> Self {
        let gii = xyt(aw_i, a_i, r);
        let s = M3::identity() - gii;
        let det = s.determinant();
        Outgoing {
            gii,
            qii: xyt(aw_i, aw_i, r),
            schur: if det > 1e-12 {
                s.try_inverse().map(|inv| (inv, det))
            } else {
                None
            },
        }
    }
}

/// The criterion's gain from swapping chosen block `i` out for block `j` in: with
/// `U = [A_j^T, A_i^T]`, `D = diag(I, -I)`, `G = U^T W U`, the new matrix is `M + U D U^T`, so
/// `det` changes by `det(I + D G)` and `trace M^-1` falls by `trace((D + G)^-1 U^T W^2 U)`;
/// when `I - G_ii` is invertible both go through its Schur complement, in 3 x 3 blocks
/// (`det(I - G_ii) det(I + G_jj + G_ji (I - G_ii)^-1 G_ij)`, and `(D + G)^-1` by blocks). `gjj`, `qjj` are `G_jj`, `Q_jj`.
/// `-inf` when the swap leaves M singular.
#[allow(clippy::too_many_arguments)]
fn swap_gain(
    objective: Objective,
    aw_j: &[f64],
    gjj: &M3,
    qjj: &M3,
    aw_i: &[f64],
    a_i: &[f64],
    out: &Outgoing,
    r: usize,
) -> f64 {
    let gji = xyt(aw_j, a_i, r);
    if let Some((sinv, det_s)) = &out.schur {
        // Schur complement of the outgoing block: S = I + G_jj + G_ji (I - G_ii)^-1 G_ij.
        let gij = gji.transpose();
        let s = M3::identity() + gjj + gji * sinv * gij;
        let ratio = det_s * s.determinant();
        if ratio.is_nan() || ratio <= 0.0 {
            return f64::NEG_INFINITY;
        }
        return match objective {
            Objective::DOptimal => ratio.ln(),
            Objective::AOptimal => {
                // (D + G)^-1 by blocks, with P = G_ii - I = -(I - G_ii).
                let Some(si) = s.try_inverse() else {
                    return f64::NEG_INFINITY;
                };
                let qji = xyt(aw_j, aw_i, r);
                let tr = si * gji * sinv;
                let bl = sinv * gij * si;
                let br = sinv * gij * si * gji * sinv - sinv;
                (si * qjj).trace()
                    + (tr * qji.transpose()).trace()
                    + (bl * qji).trace()
                    + (br * out.qii).trace()
            }
        };
    }
    let mut g = M6::zeros();
    g.fixed_view_mut::<3, 3>(0, 0).copy_from(gjj);
    g.fixed_view_mut::<3, 3>(0, 3).copy_from(&gji);
    g.fixed_view_mut::<3, 3>(3, 0).copy_from(&gji.transpose());
    g.fixed_view_mut::<3, 3>(3, 3).copy_from(&out.gii);
    let mut dg = g;
    for row in 3..6 {
        for c in 0..6 {
            dg[(row, c)] = -dg[(row, c)];
        }
    }
    let ratio = (M6::identity() + dg).determinant();
    if ratio.is_nan() || ratio <= 0.0 {
        return f64::NEG_INFINITY;
    }
    match objective {
        Objective::DOptimal => ratio.ln(),
        Objective::AOptimal => {
            let mut dpg = g;
            for k in 0..3 {
                dpg[(k, k)] += 1.0;
                dpg[(k + 3, k + 3)] -= 1.0;
            }
            let Some(inv) = dpg.try_inverse() else {
                return f64::NEG_INFINITY;
            };
            let qji = xyt(aw_j, aw_i, r);
            let mut q = M6::zeros();
            q.fixed_view_mut::<3, 3>(0, 0).copy_from(qjj);
            q.fixed_view_mut::<3, 3>(0, 3).copy_from(&qji);
            q.fixed_view_mut::<3, 3>(3, 0).copy_from(&qji.transpose());
            q.fixed_view_mut::<3, 3>(3, 3).copy_from(&out.qii);
            (inv * q).trace()
        }
    }
}

/// Outcome of [`select`].
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Chosen candidate indices, ascending.
    pub chosen: Vec<usize>,
    /// Swaps the exchange made after the greedy start.
    pub exchanges: usize,
    /// Exchange sweeps over the chosen points (the last one made no swap).
    pub sweeps: usize,
}

/// Choose `k` of the model's candidates by `objective`: greedy start, then exchange.
pub fn select(model: &Model, k: usize, objective: Objective) -> Selection {
    let (n, r) = (model.n, model.r);
    let total: f64 = model.a.iter().map(|v| v * v).sum();
    let ridge = RIDGE * total / (n.max(1) * r.max(1)) as f64;
    // The ridge is on until the chosen points' own M has full rank (its Cholesky pivots all
    // above EXACT_TOL^2 of the largest diagonal entry, as the rank of J is counted); from then on,
    // in the greedy and the exchange alike, the criterion is M's own.
    let mut ridge_on = true;
    let info = |set: &[usize], ridge_on: bool| {
        let mut m = model.information(set);
        if ridge_on {
            for c in 0..r {
                m[(c, c)] += ridge;
            }
        }
        m
    };
    let full_rank = |m: &DMatrix<f64>| {
        let top = m.diagonal().max();
        m.clone().cholesky().is_some_and(|c| {
            c.l()
                .diagonal()
                .iter()
                .all(|v| v * v > EXACT_TOL * EXACT_TOL * top)
        })
    };
    let mut in_set = vec![false; n];
    let mut chosen: Vec<usize> = Vec::with_capacity(k);
    let mut aw = vec![0.0; n * 3 * r];
    // Greedy.
    for _ in 0..k {
        let w =
            spd_inverse(&info(&chosen, ridge_on)).expect("M is positive definite (ridged, or of full rank)");
        let mut best = (usize::MAX, f64::NEG_INFINITY);
        for j in 0..n {
            if in_set[j] {
                continue;
            }
            let out = &mut aw[j * 3 * r..(j + 1) * 3 * r];
            times_w(model, w.as_slice(), j, out);
            let g = add_gain(objective, out, model.block(j), r);
            if g > best.1 {
                best = (j, g);
            }
        }
        if best.0 == usize::MAX {
            break;
        }
        in_set[best.0] = true;
        chosen.push(best.0);
        if ridge_on && full_rank(&model.information(&chosen)) {
            ridge_on = false;
        }
    }
    // Modified Fedorov exchange: each chosen point in turn, swapped for the best unchosen one
    // while that improves the criterion by more than a relative 1e-10.
    let mut exchanges = 0;
    let mut sweeps = 0;
    // `aw` holds A_j W for every candidate at the current W, recomputed only after a swap.
    let mut stale = true;
    let mut w = DMatrix::zeros(r, r);
    let mut gjj = vec![M3::zeros(); n];
    let mut qjj = vec![M3::zeros(); n];
    loop {
        sweeps += 1;
        let mut swapped = false;
        for pos in 0..chosen.len() {
            if stale {
                w = spd_inverse(&info(&chosen, ridge_on))
                    .expect("M is positive definite (ridged, or of full rank)");
                for j in 0..n {
                    let out = &mut aw[j * 3 * r..(j + 1) * 3 * r];
                    times_w(model, w.as_slice(), j, out);
                    gjj[j] = xyt(out, model.block(j), r);
                    if objective == Objective::AOptimal {
                        qjj[j] = xyt(out, out, r);
                    }
                }
                stale = false;
            }
            let scale = match objective {
                Objective::DOptimal => 1.0,
                Objective::AOptimal => w.trace(),
            };
            let i = chosen[pos];
            let aw_i = &aw[i * 3 * r..(i + 1) * 3 * r];
            let a_i = model.block(i);
            let outgoing = Outgoing::new(aw_i, a_i, r);
            let mut best = (usize::MAX, 1e-10 * scale);
            for j in 0..n {
                if in_set[j] {
                    continue;
                }
                let aw_j = &aw[j * 3 * r..(j + 1) * 3 * r];
                let g = swap_gain(objective, aw_j, &gjj[j], &qjj[j], aw_i, a_i, &outgoing, r);
                if g > best.1 {
                    best = (j, g);
                }
            }
            if best.0 != usize::MAX {
                in_set[i] = false;
                in_set[best.0] = true;
                chosen[pos] = best.0;
                exchanges += 1;
                swapped = true;
                stale = true;
            }
        }
        if !swapped || sweeps >= 1000 {
            break;
        }
    }
    chosen.sort_unstable();
    Selection {
        chosen,
        exchanges,
        sweeps,
    }
}

/// Observability indices of a set's scaled Jacobian (identifiable columns).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Observability {
    /// Borm–Menq O1 = (s_1 ... s_r)^(1/r) / sqrt(points).
    pub o1: f64,
    /// O3 = s_max / s_min, the condition number (null when s_min = 0).
    pub o3_condition: Option<f64>,
    /// O4 = s_min^2 / s_max, the noise amplification index.
    pub o4_noise_amplification: f64,
}

/// Predicted position error over the workspace sample, m.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PredictedError {
    /// Mean over the sample of each point's `sigma sqrt(trace(A_k M^-1 A_k^T))`.
    pub mean: f64,
    /// Its 95th percentile (nearest rank).
    pub p95: f64,
}

/// What a set of points predicts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figures {
    pub points: usize,
    /// Numerical rank of the set's scaled Jacobian over the identifiable parameters.
    pub rank: usize,
    /// `ln det M` (scaled parameters), null when M is singular.
    pub log_det: Option<f64>,
    /// `trace M^-1`, null when M is singular.
    pub trace_inverse: Option<f64>,
    pub observability: Observability,
    /// 1-sigma standard error of each identifiable parameter at sigma_m, in its name's unit
    /// (m or deg); empty when M is singular.
    pub standard_errors: BTreeMap<String, f64>,
    /// Null when M is singular.
    pub predicted_position_error_m: Option<PredictedError>,
}

/// Figures of `set` for `robot`'s model at noise `sigma` (m), the whole candidate set serving
/// as the workspace sample.
pub fn figures(robot: &Robot, model: &Model, set: &[usize], sigma: f64) -> Figures {
    let r = model.r;
    let m = model.information(set);
    // Singular values from the symmetric eigenvalues of the stacked rows' R factor: the stacked
    // matrix is small (3 |S| x r) for a design; for all candidates QR it first.
    let stacked = DMatrix::from_fn(3 * set.len(), r, |row, c| {
        model.a[(set[row / 3] * 3 + row % 3) * r + c]
    });
    let rfac = if stacked.nrows() > r {
        stacked.qr().r()
    } else {
        stacked
    };
    let mut s: Vec<f64> = if r == 0 {
        vec![]
    } else {
        rfac.singular_values().iter().copied().collect()
    };
    s.sort_by(|a, b| b.total_cmp(a));
    while s.len() < r {
        s.push(0.0);
    }
    let s_max = s.first().copied().unwrap_or(0.0);
    let s_min = s.last().copied().unwrap_or(0.0);
    let rank = s.iter().filter(|&&v| v > EXACT_TOL * s_max && v > 0.0).count();
    let full = r > 0 && rank == r;
    let o1 = if full {
        (s.iter().map(|v| v.ln()).sum::<f64>() / r as f64).exp() / (set.len().max(1) as f64).sqrt()
    } else {
        0.0
    };
    let observability = Observability {
        o1,
        o3_condition: (full && s_min > 0.0).then(|| s_max / s_min),
        o4_noise_amplification: if full && s_max > 0.0 {
            s_min * s_min / s_max
        } else {
            0.0
        },
    };
    let chol = if full { m.clone().cholesky() } else { None };
    let Some(chol) = chol else {
        return Figures {
            points: set.len(),
            rank,
            log_det: None,
            trace_inverse: None,
            observability,
            standard_errors: BTreeMap::new(),
            predicted_position_error_m: None,
        };
    };
    let log_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
    let w = chol.inverse();
    let standard_errors = model
        .kept
        .iter()
        .enumerate()
        .map(|(c, &f)| {
            let p = model.free[f];
            (
                p.name(robot),
                p.display(sigma * w[(c, c)].sqrt() * model.bounds[f]),
            )
        })
        .collect();
    let mut aw = vec![0.0; 3 * r];
    let mut e: Vec<f64> = (0..model.n)
        .map(|j| {
            times_w(model, w.as_slice(), j, &mut aw);
            sigma * xyt(&aw, model.block(j), r).trace().max(0.0).sqrt()
        })
        .collect();
    let mean = e.iter().sum::<f64>() / e.len().max(1) as f64;
    e.sort_by(f64::total_cmp);
    let p95 = e[((0.95 * e.len() as f64).ceil() as usize).clamp(1, e.len()) - 1];
    Figures {
        points: set.len(),
        rank,
        log_det: Some(log_det),
        trace_inverse: Some(w.trace()),
        observability,
        standard_errors,
        predicted_position_error_m: Some(PredictedError { mean, p95 }),
    }
}

/// The random comparison set and its figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RandomSubset {
    pub seed: u64,
    pub ids: Vec<String>,
    pub figures: Figures,
}

/// `dhcal.design/1`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Design {
    pub schema: String,
    pub objective: String,
    pub count: usize,
    /// The chosen candidates' ids, in candidate-file order.
    pub chosen: Vec<String>,
    /// The chosen candidates in full (joints and any further fields, e.g. `group`), same order.
    pub points: Vec<Candidate>,
    /// Noise the predictions assume, m (1-sigma, isotropic, per point).
    pub sigma_m: f64,
    /// Free parameters (dhcal-fit's set for these flags).
    pub free: Vec<String>,
    /// Free parameters no candidate set can see apart from the others (held at nominal).
    pub held: Vec<String>,
    /// Number of identifiable parameters (the rank of all candidates' scaled Jacobian).
    pub identifiable_rank: usize,
    /// Swaps the exchange made after the greedy start.
    pub exchanges: usize,
    /// The design's figures.
    pub design: Figures,
    /// Every candidate measured.
    pub all_candidates: Figures,
    /// A random K-subset.
    pub random: RandomSubset,
    pub provenance: Provenance,
}

/// The whole stage on decoded inputs: model, selection and figures. `candidates_file` names
/// the candidate set in error messages.
pub fn design(
    robot: &Robot,
    candidates: &Candidates,
    candidates_file: &str,
    opts: &Options,
    provenance: Provenance,
) -> Result<Design> {
    validate_candidates(candidates, candidates_file, robot.dof())?;
    if !(opts.sigma_m.is_finite() && opts.sigma_m > 0.0) {
        return Err(Error::usage(format!(
            "--sigma-m {}: expected a positive number of metres, e.g. 0.00028",
            opts.sigma_m
        )));
    }
    let n = candidates.points.len();
    if opts.count > n {
        return Err(Error::input(
            candidates_file,
            "field points",
            format!("--count {} is more than the {n} candidates", opts.count),
        ));
    }
    let joints: Vec<Vec<f64>> = candidates.points.iter().map(|p| p.joints_rad.clone()).collect();
    if n > 1 && joints.iter().all(|q| q == &joints[0]) {
        return Err(Error::input(
            candidates_file,
            "field points",
            format!("all {n} candidates are the same pose: a design needs poses that differ"),
        ));
    }
    let debug = std::env::var_os("DHCAL_DEBUG").is_some();
    let t0 = std::time::Instant::now();
    let model = build_model(robot, &joints, opts)?;
    if debug {
        eprintln!("model: {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
    }
    if model.r == 0 {
        return Err(Error::input(
            candidates_file,
            "field points",
            "the candidates identify no parameter (rank 0): are all the poses identical, or all fixed?",
        ));
    }
    let needed = model.r.div_ceil(3);
    if opts.count < needed {
        return Err(Error::input(
            candidates_file,
            "field points",
            format!(
                "--count {}: too few points: {} identifiable parameters need at least {needed} points (3 coordinates each)",
                opts.count, model.r
            ),
        ));
    }
    let sel = select(&model, opts.count, opts.objective);
    if debug {
        eprintln!(
            "selection ({} exchanges, {} sweeps): {:.1} ms",
            sel.exchanges,
            sel.sweeps,
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
    let fig = figures(robot, &model, &sel.chosen, opts.sigma_m);
    if fig.rank < model.r {
        return Err(Error::Failed(format!(
            "the best {} points found identify only {} of the {} parameters the candidates identify: take more points",
            opts.count, fig.rank, model.r
        )));
    }
    let all: Vec<usize> = (0..n).collect();
    let rand = random_subset(n, opts.count, opts.seed);
    let name = |i: &usize| model.free[*i].name(robot);
    Ok(Design {
        schema: DESIGN_SCHEMA.to_string(),
        objective: opts.objective.name().to_string(),
        count: opts.count,
        chosen: sel
            .chosen
            .iter()
            .map(|&j| candidates.points[j].id.clone())
            .collect(),
        points: sel.chosen.iter().map(|&j| candidates.points[j].clone()).collect(),
        sigma_m: opts.sigma_m,
        free: (0..model.free.len()).map(|i| name(&i)).collect(),
        held: model.held.iter().map(name).collect(),
        identifiable_rank: model.r,
        exchanges: sel.exchanges,
        design: fig,
        all_candidates: figures(robot, &model, &all, opts.sigma_m),
        random: RandomSubset {
            seed: opts.seed,
            ids: rand.iter().map(|&j| candidates.points[j].id.clone()).collect(),
            figures: figures(robot, &model, &rand, opts.sigma_m),
        },
        provenance,
    })
}

/// Read a robot model file, its bytes for provenance.
pub fn read_robot(path: &Path) -> Result<(Robot, Vec<u8>)> {
    let bytes = artefact::read_input(path)?;
    let name = path.display().to_string();
    let doc = artefact::decode_json(&name, &bytes, dhcal_core::robot::SCHEMA)?;
    Ok((Robot::from_doc(doc, &name)?, bytes))
}

/// Read a candidate set file, its bytes for provenance.
pub fn read_candidates(path: &Path) -> Result<(Candidates, Vec<u8>)> {
    let bytes = artefact::read_input(path)?;
    let c = artefact::decode_json(&path.display().to_string(), &bytes, CANDIDATES_SCHEMA)?;
    Ok((c, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> (Robot, Model) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/demo/nominal.robot.json");
        let (robot, _) = read_robot(&path).unwrap();
        let joints: Vec<Vec<f64>> = (0..40)
            .map(|i| {
                (0..3)
                    .map(|d| 3.0 * uniform(5, (3 * i + d) as u64) - 1.5)
                    .collect()
            })
            .collect();
        let opts = Options {
            count: 6,
            objective: Objective::DOptimal,
            free: vec![],
            fix: vec![],
            bounds: vec![],
            sigma_m: DEFAULT_SIGMA_M,
            seed: 1,
        };
        let m = build_model(&robot, &joints, &opts).unwrap();
        (robot, m)
    }

    /// The rank-3 and rank-6 update formulas agree with recomputing the criterion.
    #[test]
    fn gains_match_direct_recomputation() {
        let (_, m) = model();
        let r = m.r;
        let set = vec![0, 3, 5, 8, 13, 21];
        let info = m.information(&set);
        let w = spd_inverse(&info).unwrap();
        let ld = |s: &[usize]| {
            m.information(s)
                .cholesky()
                .unwrap()
                .l()
                .diagonal()
                .map(|v| v.ln())
                .sum()
                * 2.0
        };
        let tr = |s: &[usize]| spd_inverse(&m.information(s)).unwrap().trace();
        let (i, j) = (5usize, 30usize);
        let mut aw_j = vec![0.0; 3 * r];
        let mut aw_i = vec![0.0; 3 * r];
        times_w(&m, w.as_slice(), j, &mut aw_j);
        times_w(&m, w.as_slice(), i, &mut aw_i);
        let with_j: Vec<usize> = set.iter().copied().chain([j]).collect();
        let g = add_gain(Objective::DOptimal, &aw_j, m.block(j), r);
        assert!((g - (ld(&with_j) - ld(&set))).abs() < 1e-8, "{g}");
        let g = add_gain(Objective::AOptimal, &aw_j, m.block(j), r);
        assert!((g - (tr(&set) - tr(&with_j))).abs() < 1e-6 * tr(&set), "{g}");
        let swapped: Vec<usize> = set.iter().map(|&x| if x == i { j } else { x }).collect();
        let out = Outgoing::new(&aw_i, m.block(i), r);
        let (gjj, qjj) = (xyt(&aw_j, m.block(j), r), xyt(&aw_j, &aw_j, r));
        let gain = |obj, out: &Outgoing| swap_gain(obj, &aw_j, &gjj, &qjj, &aw_i, m.block(i), out, r);
        let g = gain(Objective::DOptimal, &out);
        assert!((g - (ld(&swapped) - ld(&set))).abs() < 1e-8, "{g}");
        // The 6 x 6 path (no Schur complement) agrees too.
        let plain = Outgoing {
            schur: None,
            ..Outgoing::new(&aw_i, m.block(i), r)
        };
        let g6 = gain(Objective::DOptimal, &plain);
        assert!((g6 - g).abs() < 1e-10, "{g6} {g}");
        let g = gain(Objective::AOptimal, &out);
        let g6 = gain(Objective::AOptimal, &plain);
        assert!((g6 - g).abs() < 1e-9 * tr(&set), "{g6} {g}");
        assert!((g - (tr(&set) - tr(&swapped))).abs() < 1e-6 * tr(&set), "{g}");
    }

    /// No single swap improves the exchange's result (it stops at a local optimum).
    #[test]
    fn exchange_ends_at_a_local_optimum() {
        let (_, m) = model();
        for obj in [Objective::DOptimal, Objective::AOptimal] {
            let sel = select(&m, 6, obj);
            let crit = |s: &[usize]| {
                let c = m.information(s).cholesky();
                match (obj, c) {
                    (_, None) => f64::NEG_INFINITY,
                    (Objective::DOptimal, Some(c)) => c.l().diagonal().map(|v| v.ln()).sum() * 2.0,
                    (Objective::AOptimal, Some(c)) => -c.inverse().trace(),
                }
            };
            let base = crit(&sel.chosen);
            for &i in &sel.chosen {
                for j in (0..m.n).filter(|j| !sel.chosen.contains(j)) {
                    let s: Vec<usize> = sel.chosen.iter().map(|&x| if x == i { j } else { x }).collect();
                    assert!(
                        crit(&s) <= base + 1e-6 * base.abs(),
                        "{obj:?}: swap {i} -> {j} improves"
                    );
                }
            }
        }
    }
}
