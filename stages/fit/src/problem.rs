//! The identification problem in the solver's coordinates. The free parameters are resolved
//! from the default set (the paper's Table 3: d, a, alpha of every link and theta of every
//! moving link) and the `--free` / `--fix` patterns; each has a box bound; the solver works on
//! `x = deviation / bound`, so every variable lives in [-1, 1] and the Jacobian columns are
//! scaled by their bounds. This module evaluates residuals `r_j = FK(q_j; nominal + S x) - X_j`,
//! their Jacobians, and the objective models the SCP engine needs.

use std::sync::Arc;

use dhcal_core::identifiability::{put_lanes, Triangle};
use dhcal_core::joint_errors::{ColumnPlan, Walked};
use dhcal_core::kinematics::{lane, lane_inputs, LaneBuf, LANES};
use dhcal_core::par::{dot, dot_tile};
use dhcal_core::{Kinematics, ParamId, PointJacobian, Robot};
use nalgebra::{DMatrix, DVector, Vector3};

/// What is minimised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// `E = sum_j |r_j|`, the paper's Eq. 4.
    SumNorm,
    /// `sum_j |r_j|^2`.
    LeastSquares,
    /// `sum_j huber_delta(|r_j|)`: quadratic within `delta`, linear beyond.
    Huber,
}

impl Objective {
    /// Value of the objective's per-point loss at residual norm `n` (m).
    pub fn loss(self, n: f64, delta: f64) -> f64 {
        match self {
            Objective::SumNorm => n,
            Objective::LeastSquares => n * n,
            Objective::Huber => {
                if n <= delta {
                    0.5 * n * n
                } else {
                    delta * (n - 0.5 * delta)
                }
            }
        }
    }
}

pub use dhcal_core::params::{default_bound, default_free, resolve_bounds, resolve_free};

/// A point treated exactly at its kink: residual and scaled 3 x P Jacobian.
pub type Kink = (Vector3<f64>, nalgebra::Matrix3xX<f64>);

/// One linearisation of the objective at `x`: value, gradient and (model) Hessian in scaled
/// coordinates.
#[derive(Debug, Clone)]
pub struct QuadModel {
    pub value: f64,
    pub gradient: DVector<f64>,
    pub hessian: DMatrix<f64>,
    /// The residual norms at `x`, for [`KinkStats::has_kink`] without another pass.
    pub kink: KinkStats,
}

/// How near the points come to the kink |r| = 0 of the sum-norm loss: the count, smallest,
/// sum and sum of inverses of the residual norms.
#[derive(Debug, Clone, Copy)]
pub struct KinkStats {
    count: usize,
    min: f64,
    sum: f64,
    inv_sum: f64,
}

impl Default for KinkStats {
    fn default() -> Self {
        KinkStats {
            count: 0,
            min: f64::INFINITY,
            sum: 0.0,
            inv_sum: 0.0,
        }
    }
}

impl KinkStats {
    fn add(&mut self, n: f64) {
        self.count += 1;
        self.min = self.min.min(n);
        self.sum += n;
        self.inv_sum += 1.0 / n;
    }

    fn merge(&mut self, o: &KinkStats) {
        self.count += o.count;
        self.min = self.min.min(o.min);
        self.sum += o.sum;
        self.inv_sum += o.inv_sum;
    }

    /// Whether some point sits at (or next to) the kink: its residual is below 1e-3 of the mean
    /// residual, or its 1/|r| curvature is more than a tenth of all points' together (so that
    /// it, not the data, shapes the quadratic model).
    pub fn has_kink(&self) -> bool {
        if self.count == 0 {
            return false;
        }
        let mean = self.sum / self.count as f64;
        self.min < 1e-3 * mean || 1.0 / self.min > 0.1 * self.inv_sum
    }
}

/// The identification problem over the parameters being solved for.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The model the deviations are added to.
    pub nominal: Robot,
    /// Parameters the solver moves, index order.
    pub params: Vec<ParamId>,
    /// Bound (SI) of each, which is also its scale.
    pub scale: Vec<f64>,
    /// Joint vectors, `dof` values per point, flattened.
    pub joints: Arc<Vec<f64>>,
    /// Measured positions.
    pub targets: Arc<Vec<Vector3<f64>>>,
    /// `[sin q, cos q]` of every joint value (same layout as `joints`), computed once.
    pub trig: Arc<Vec<[f64; 2]>>,
    /// Approach signs of every point (`dof` per point), for the joint model's play.
    pub approach: Option<Arc<Vec<i8>>>,
    /// Joints per point.
    pub dof: usize,
    /// Loss.
    pub objective: Objective,
    /// Huber threshold, m.
    pub delta: f64,
    /// The identifiability QR's columns, which a model build may be asked to factor in the same
    /// pass (see [`Problem::quad_model_qr`]).
    pub qr: Option<Arc<QrColumns>>,
}

/// The columns of the identifiability QR at a solution: every free parameter, in the free
/// list's order, scaled by its bound (those solved for among them, with the same scales).
#[derive(Debug, Clone)]
pub struct QrColumns {
    pub params: Vec<ParamId>,
    pub scale: Vec<f64>,
}

/// What the end of a fit needs at a point, formed by a model build there (see
/// [`Problem::quad_model_qr`]): the identifiability QR's R factor and every point's distance.
#[derive(Debug, Clone)]
pub struct AtSolution {
    pub r_factor: DMatrix<f64>,
    pub distances: Vec<f64>,
}

/// Points per work chunk. Fixed (not derived from the thread count) so that sums are formed in
/// the same order on every machine: the results are bit-identical everywhere.
const CHUNK: usize = 2048;

/// Points whose model rows are folded into the Hessian at a time (a multiple of [`LANES`]).
const MODEL_BLOCK: usize = 64;

// A model build forms the identifiability QR's factor from the same chunks and blocks as
// `scaled_jacobian_trig` does, so that the two factors agree bit for bit.
const _: () = assert!(
    CHUNK == dhcal_core::identifiability::QR_CHUNK && MODEL_BLOCK == dhcal_core::identifiability::QR_BLOCK
);

impl Problem {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.targets.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// The model at scaled deviations `x`.
    pub fn robot_at(&self, x: &[f64]) -> Robot {
        let mut r = self.nominal.clone();
        for ((p, s), xi) in self.params.iter().zip(&self.scale).zip(x) {
            let nominal = p.get(&self.nominal);
            p.set(&mut r, p.within_bound(nominal, *s, nominal + s * xi));
        }
        r
    }

    fn approach(&self) -> Option<&[i8]> {
        self.approach.as_deref().map(|v| v.as_slice())
    }

    /// The model at `x`, prepared, and the joint tables its points are walked at: the encoder
    /// tables, or the link angles when the joint model is active (see
    /// [`dhcal_core::joint_errors::tables`]) with the gravity torques there.
    fn at(&self, x: &[f64]) -> (Kinematics, Walked<'_>) {
        let robot = self.robot_at(x);
        let k = Kinematics::new(&robot);
        let walked = dhcal_core::joint_errors::tables(
            &robot,
            &k,
            &self.params,
            &self.joints,
            &self.trig,
            self.approach(),
        );
        (k, walked)
    }

    /// `f(|r_j|)` for the points `a..b` in order, four at a time through the lane kernel.
    #[inline]
    fn each_distance(&self, k: &Kinematics, tb: &Walked<'_>, a: usize, b: usize, mut f: impl FnMut(f64)) {
        let mut pad = Default::default();
        let mut j = a;
        while j < b {
            let (q, t, used) = lane_inputs(&tb.joints, &tb.trig, self.dof, j, b, &mut pad);
            let pos = k.position_lanes(q, t);
            for ln in 0..used {
                f((lane(&pos, ln) - self.targets[j + ln]).norm());
            }
            j += used;
        }
    }

    /// Distance |X_j - X'_j| of every point at `x` (m), in point order.
    pub fn distances(&self, x: &[f64]) -> Vec<f64> {
        let (k, tb) = self.at(x);
        let chunks: Vec<(usize, usize)> = chunk_ranges(self.len());
        par_map(&chunks, |&(a, b)| {
            let mut out = Vec::with_capacity(b - a);
            self.each_distance(&k, &tb, a, b, |n| out.push(n));
            out
        })
        .concat()
    }

    /// Objective value at `x`.
    pub fn value(&self, x: &[f64]) -> f64 {
        let (k, tb) = self.at(x);
        let chunks: Vec<(usize, usize)> = chunk_ranges(self.len());
        let partial = par_map(&chunks, |&(a, b)| {
            let mut s = 0.0;
            self.each_distance(&k, &tb, a, b, |n| s += self.objective.loss(n, self.delta));
            s
        });
        partial.into_iter().sum()
    }

    /// Stacked residual vector (3N) and scaled Jacobian (3N x P) at `x`.
    pub fn jacobian(&self, x: &[f64]) -> (DVector<f64>, DMatrix<f64>) {
        let (k, tb) = self.at(x);
        let n = self.len();
        let p = self.params.len();
        let nl = self.nominal.links.len();
        let plan = ColumnPlan::new(&self.nominal, &self.params);
        let mut r = DVector::zeros(3 * n);
        let mut jm = DMatrix::zeros(3 * n, p);
        let mut buf = PointJacobian::new(nl);
        let mut cols = vec![Vector3::zeros(); p];
        let d = self.dof;
        for j in 0..n {
            k.jacobian_into_trig(
                &tb.joints[j * d..(j + 1) * d],
                Some(&tb.trig[j * d..(j + 1) * d]),
                &mut buf,
            );
            let res = buf.position - self.targets[j];
            for a in 0..3 {
                r[3 * j + a] = res[a];
            }
            for ((col, &g), s) in cols.iter_mut().zip(&plan.cols).zip(&self.scale) {
                *col = buf.columns[g] * *s;
            }
            plan.apply(&mut cols, self.approach(), tb.tau(), d, j);
            for (c, col) in cols.iter().enumerate() {
                for a in 0..3 {
                    jm[(3 * j + a, c)] = col[a];
                }
            }
        }
        (r, jm)
    }

    /// The residuals' own curvature term of the objective's Hessian at `x`,
    /// `S = sum_j sum_a (dphi/dr_ja) d^2 r_ja / dx^2` (`phi` the loss of point j, in bound
    /// units), which the quadratic models leave out: negligible where residuals are small
    /// against the Jacobian's curvature, but it is what bends a weak valley, and where the model
    /// sees almost no curvature (wide bounds, a near-null direction) it decides the step. Central
    /// differences of `J^T w` with the loss gradients `w` held at `x` (2P Jacobian passes;
    /// one-sided on a bound), symmetrised. At a sum-norm kink (`r = 0`) the point contributes nothing.
    pub fn residual_curvature(&self, x: &[f64]) -> DMatrix<f64> {
        let p = self.params.len();
        let (r, _) = self.jacobian(x);
        let mut w = DVector::zeros(r.len());
        for j in 0..r.len() / 3 {
            let rj = r.fixed_rows::<3>(3 * j).into_owned();
            let n = rj.norm();
            let g = match self.objective {
                Objective::LeastSquares => rj * 2.0,
                Objective::SumNorm if n > 0.0 => rj / n,
                Objective::SumNorm => Vector3::zeros(),
                Objective::Huber if n <= self.delta => rj,
                Objective::Huber => rj * (self.delta / n),
            };
            w.fixed_rows_mut::<3>(3 * j).copy_from(&g);
        }
        const H: f64 = 1e-5;
        let mut s = DMatrix::zeros(p, p);
        let mut xi = x.to_vec();
        for i in 0..p {
            let (lo, hi) = ((x[i] - H).max(-1.0), (x[i] + H).min(1.0));
            xi[i] = hi;
            let gp = self.jacobian(&xi).1.tr_mul(&w);
            xi[i] = lo;
            let gm = self.jacobian(&xi).1.tr_mul(&w);
            xi[i] = x[i];
            s.set_column(i, &((gp - gm) / (hi - lo)));
        }
        (&s + s.transpose()) * 0.5
    }

    /// Quadratic model of the objective at `x`: exact Gauss–Newton for least squares; for
    /// sum-norm and Huber the exact Hessian of the loss in `r` pushed through the linearised
    /// residual (`J^T (I - u u^T) J / |r|` on the linear part), which is positive semidefinite.
    pub fn quad_model(&self, x: &[f64]) -> QuadModel {
        self.quad_model_split(x, 0.0, false).0
    }

    /// Sum-norm residual norms below which a point is treated exactly (as a cone) rather than
    /// through the quadratic model, whose 1/|r| curvature is meaningless at the kink r = 0:
    /// at most P points, and only those far below the typical residual.
    pub fn kink_threshold(&self, x: &[f64]) -> f64 {
        if self.objective != Objective::SumNorm || self.is_empty() {
            return 0.0;
        }
        let mut n = self.distances(x);
        let mean = n.iter().sum::<f64>() / n.len() as f64;
        let k = self.params.len().min(n.len() - 1);
        let (_, kth, _) = n.select_nth_unstable_by(k, f64::total_cmp);
        (0.2 * mean).min(*kth)
    }

    /// Whether some point sits at (or next to) the kink of the sum-norm loss at `x` (see
    /// [`KinkStats::has_kink`]); a [`QuadModel`] at `x` already knows (`kink_at`).
    pub fn has_kink(&self, x: &[f64]) -> bool {
        let mut stats = KinkStats::default();
        for n in self.distances(x) {
            stats.add(n);
        }
        self.kink_at(&stats)
    }

    /// [`KinkStats::has_kink`] for this objective (only sum-norm has a kink).
    pub fn kink_at(&self, stats: &KinkStats) -> bool {
        self.objective == Objective::SumNorm && stats.has_kink()
    }

    /// Quadratic model over the points with `|r_j| >= threshold`, and the residual and scaled
    /// 3 x P Jacobian of the others (the kink points), whose loss is still in `value`.
    ///
    /// With `majorize`, sum-norm and Huber use `J^T J / |r|` instead (no `u u^T` term): the
    /// iteratively-reweighted least-squares model, which lies above the linearised loss, so
    /// its steps are sound far from the optimum where the exact one promises the impossible.
    pub fn quad_model_split(&self, x: &[f64], threshold: f64, majorize: bool) -> (QuadModel, Vec<Kink>) {
        let (m, kinks, _) = self.quad_model_qr(x, threshold, majorize, false);
        (m, kinks)
    }

    /// [`Problem::quad_model_split`], and with `with_qr` (and [`Problem::qr`] set) what the end
    /// of a fit needs at `x` from the same pass over the points: the R factor of the
    /// identifiability QR (the kernel forms the QR's columns, the model's among them, and every
    /// block of points goes to the model and to the factor: `scaled_jacobian_trig`'s factor at
    /// `problem.robot_at(x)`, bit for bit) and every point's distance (those of
    /// [`Problem::distances`]).
    pub fn quad_model_qr(
        &self,
        x: &[f64],
        threshold: f64,
        majorize: bool,
        with_qr: bool,
    ) -> (QuadModel, Vec<Kink>, Option<AtSolution>) {
        let (k, tb) = self.at(x);
        let p = self.params.len();
        let nl = self.nominal.links.len();
        let plan = ColumnPlan::new(&self.nominal, &self.params);
        let cols = &plan.cols;
        let tau = tb.tau();
        // With the QR: its columns, and where each of the model's sits among them.
        let qr = self.qr.as_deref().filter(|_| with_qr).map(|q| {
            let qplan = ColumnPlan::new(&self.nominal, &q.params);
            let pick: Vec<usize> = self
                .params
                .iter()
                .map(|c| {
                    q.params
                        .iter()
                        .position(|f| f == c)
                        .expect("solved parameters are free")
                })
                .collect();
            (q, qplan, pick)
        });
        let chunks = chunk_ranges(self.len());
        let partial = par_map(&chunks, |&(a, b)| {
            let pq = qr.as_ref().map_or(0, |(q, _, _)| q.params.len());
            let mut tri = qr.as_ref().map(|_| Triangle::new(pq));
            let mut jq = vec![[[0.0; LANES]; 3]; pq];
            let mut qblock = vec![0.0; 3 * MODEL_BLOCK * pq];
            let mut qstart = a;
            let mut dist = Vec::with_capacity(if qr.is_some() { b - a } else { 0 });
            let mut value = 0.0;
            let mut g = vec![0.0; p];
            // J^T W J = A^T A with W's square root applied to each point's 3 x P block:
            // W = w (I - u u^T) is w times the projector onto the plane normal to u, so two rows
            // (sqrt(w) e_k^T J, e_1, e_2 spanning that plane); W = w I gives three. The rows of a
            // block of points are stacked column-major (a few kB, in cache) and A^T A formed
            // from contiguous column dots, block by block.
            let rows_max = 3 * MODEL_BLOCK;
            let mut at = vec![0.0; rows_max * p];
            let mut m = 0;
            let mut h = vec![0.0; p * p];
            let mut jc = vec![[[0.0; LANES]; 3]; p];
            let mut lanes = LaneBuf::new(nl);
            let mut kinks = Vec::new();
            let mut stats = KinkStats::default();
            let mut pad = Default::default();
            // Four points at a time through the lane kernel (the last group padded).
            let mut j = a;
            while j < b {
                let (q, t, used) = lane_inputs(&tb.joints, &tb.trig, self.dof, j, b, &mut pad);
                let pos = match &qr {
                    None => {
                        let pos = k.columns_lanes(q, t, cols, &self.scale, &mut lanes, &mut jc);
                        if plan.has_factors() {
                            plan.apply_lanes(&mut jc, self.approach(), tau, self.dof, j, used);
                        }
                        pos
                    }
                    Some((qc, qplan, pick)) => {
                        let pos = k.columns_lanes(q, t, &qplan.cols, &qc.scale, &mut lanes, &mut jq);
                        if qplan.has_factors() {
                            qplan.apply_lanes(&mut jq, self.approach(), tau, self.dof, j, used);
                        }
                        for (c, &i) in pick.iter().enumerate() {
                            jc[c] = jq[i];
                        }
                        let mq = 3 * (qstart + MODEL_BLOCK).min(b).saturating_sub(qstart);
                        put_lanes(&mut qblock, mq, j - qstart, &jq, used);
                        pos
                    }
                };
                let mut rows = [Rows::Kink; LANES];
                let mut gr = [Vector3::zeros(); LANES];
                for ln in 0..used {
                    let r = lane(&pos, ln) - self.targets[j + ln];
                    let n = r.norm();
                    if tri.is_some() {
                        dist.push(n);
                    }
                    value += self.objective.loss(n, self.delta);
                    stats.add(n);
                    if n < threshold {
                        let cols_here = jc.iter().map(|c| lane(c, ln));
                        kinks.push((
                            r,
                            nalgebra::Matrix3xX::from_iterator(p, cols_here.flat_map(|v| [v.x, v.y, v.z])),
                        ));
                        continue;
                    }
                    (rows[ln], gr[ln]) = self.weights(r, n, majorize);
                }
                // The loss gradient, point by point in order.
                for (gc, col) in g.iter_mut().zip(&jc) {
                    for (ln, gl) in gr.iter().enumerate().take(used) {
                        if !matches!(rows[ln], Rows::Kink) {
                            *gc += col[0][ln] * gl.x + col[1][ln] * gl.y + col[2][ln] * gl.z;
                        }
                    }
                }
                if used == LANES && rows.iter().all(|r| matches!(r, Rows::Two(..))) {
                    // The common case: two rows per point, all four points at once.
                    let mut e1 = [[0.0; LANES]; 3];
                    let mut e2 = [[0.0; LANES]; 3];
                    for (ln, r) in rows.iter().enumerate() {
                        if let Rows::Two(u, v) = r {
                            for ax in 0..3 {
                                e1[ax][ln] = u[ax];
                                e2[ax][ln] = v[ax];
                            }
                        }
                    }
                    for (c, col) in jc.iter().enumerate() {
                        let out = &mut at[c * rows_max + m..c * rows_max + m + 2 * LANES];
                        for ln in 0..LANES {
                            out[2 * ln] =
                                e1[0][ln] * col[0][ln] + e1[1][ln] * col[1][ln] + e1[2][ln] * col[2][ln];
                            out[2 * ln + 1] =
                                e2[0][ln] * col[0][ln] + e2[1][ln] * col[1][ln] + e2[2][ln] * col[2][ln];
                        }
                    }
                    m += 2 * LANES;
                } else {
                    for (ln, r) in rows.iter().enumerate().take(used) {
                        match r {
                            Rows::Kink => {}
                            Rows::Two(e1, e2) => {
                                for (c, col) in jc.iter().enumerate() {
                                    let v = lane(col, ln);
                                    at[c * rows_max + m] = e1.dot(&v);
                                    at[c * rows_max + m + 1] = e2.dot(&v);
                                }
                                m += 2;
                            }
                            Rows::Three(sw) => {
                                for (c, col) in jc.iter().enumerate() {
                                    let base = c * rows_max + m;
                                    for ax in 0..3 {
                                        at[base + ax] = sw * col[ax][ln];
                                    }
                                }
                                m += 3;
                            }
                        }
                    }
                }
                j += used;
                if (j - a) % MODEL_BLOCK == 0 || j == b {
                    add_gram_upper(&at, rows_max, m, p, &mut h);
                    m = 0;
                    if let Some(tri) = tri.as_mut() {
                        let mq = 3 * (j - qstart);
                        tri.absorb(&mut qblock[..mq * pq], mq);
                        qstart = j;
                    }
                }
            }
            (value, g, h, kinks, stats, tri.map(|t| (t, dist)))
        });
        let mut value = 0.0;
        let mut gradient = DVector::zeros(p);
        let mut hessian = DMatrix::zeros(p, p);
        let mut kinks = Vec::new();
        let mut kink = KinkStats::default();
        let mut triangles = Vec::new();
        let mut distances = Vec::new();
        for (v, g, h, k, st, tri) in partial {
            if let Some((t, d)) = tri {
                triangles.push(t);
                distances.extend_from_slice(&d);
            }
            value += v;
            kink.merge(&st);
            for c in 0..p {
                gradient[c] += g[c];
                for b in c..p {
                    hessian[(c, b)] += h[c * p + b];
                }
            }
            kinks.extend(k);
        }
        for c in 0..p {
            for b in 0..c {
                hessian[(c, b)] = hessian[(b, c)];
            }
        }
        let end = qr.map(|(q, _, _)| AtSolution {
            r_factor: Triangle::merge(triangles, q.params.len()),
            distances,
        });
        (
            QuadModel {
                value,
                gradient,
                hessian,
                kink,
            },
            kinks,
            end,
        )
    }
}

/// The rows a point adds to the model's square root `A` (see [`Problem::quad_model_split`]).
#[derive(Debug, Clone, Copy)]
enum Rows {
    /// Treated exactly, outside the quadratic model.
    Kink,
    /// `sqrt(w) e_1^T J`, `sqrt(w) e_2^T J`: W = w (I - u u^T).
    Two(Vector3<f64>, Vector3<f64>),
    /// `sqrt(w) J`: W = w I.
    Three(f64),
}

impl Problem {
    /// The weight rows of a point with residual `r` (norm `n`) and its loss gradient in `r`.
    #[inline]
    fn weights(&self, r: Vector3<f64>, n: f64, majorize: bool) -> (Rows, Vector3<f64>) {
        let (w, projected, gr) = match self.objective {
            Objective::LeastSquares => (2.0, false, r * 2.0),
            Objective::SumNorm => {
                let nn = n.max(1e-12);
                (1.0 / nn, true, r / nn)
            }
            Objective::Huber => {
                if n <= self.delta {
                    (1.0, false, r)
                } else {
                    let nn = n.max(1e-12);
                    (self.delta / nn, true, r * (self.delta / nn))
                }
            }
        };
        let sw = w.sqrt();
        if projected && !majorize && n > 0.0 {
            let u = r / n;
            // The coordinate axis least aligned with u gives a well-conditioned normal.
            let (ax, ay, az) = (u.x.abs(), u.y.abs(), u.z.abs());
            let pick = if ax <= ay && ax <= az {
                Vector3::x()
            } else if ay <= az {
                Vector3::y()
            } else {
                Vector3::z()
            };
            let e1 = u.cross(&pick).normalize() * sw;
            let e2 = u.cross(&e1);
            (Rows::Two(e1, e2), gr)
        } else {
            (Rows::Three(sw), gr)
        }
    }
}

/// `h += A^T A` on the upper triangle (`h` is P x P row-major), `A` the first `m` rows of the
/// column-major `at` (column `c` at `at[c * stride..]`): 2 x 2 tiles of dots (a diagonal tile's
/// lower entry unused), then the last column of an odd P.
fn add_gram_upper(at: &[f64], stride: usize, m: usize, p: usize, h: &mut [f64]) {
    let col = |c: usize| &at[c * stride..c * stride + m];
    let even = p - p % 2;
    for c in (0..even).step_by(2) {
        for d in (c..even).step_by(2) {
            let t = dot_tile(col(c), col(c + 1), col(d), col(d + 1));
            h[c * p + d] += t[0][0];
            h[c * p + d + 1] += t[0][1];
            if d > c {
                h[(c + 1) * p + d] += t[1][0];
            }
            h[(c + 1) * p + d + 1] += t[1][1];
        }
        if p % 2 == 1 {
            let last = col(p - 1);
            h[c * p + p - 1] += dot(col(c), last);
            h[(c + 1) * p + p - 1] += dot(col(c + 1), last);
        }
    }
    if p % 2 == 1 {
        h[(p - 1) * p + p - 1] += dot(col(p - 1), col(p - 1));
    }
}

/// Split `0..n` into fixed-size chunks.
pub fn chunk_ranges(n: usize) -> Vec<(usize, usize)> {
    dhcal_core::par::chunk_ranges(n, CHUNK)
}

pub use dhcal_core::par::par_map;

/// The globs among `patterns` (`--free`, `--fix`) that select two groups at once only because a
/// link is named `tool`, like the tool point: `tool.*` then matches that link's `tool.d_m`,
/// `tool.theta_deg`, `tool.a_m`, `tool.alpha_deg` and the tool point's `tool.x_m`, `tool.y_m`,
/// `tool.z_m`. (A link cannot be named `base`: the model document refuses it.) The matching
/// rule stays as it is (a glob matches names); this makes the double match visible: one message
/// per such glob, naming it, both groups and the exact names that pick one. A link parameter
/// counts only when the match depends on the link's name (`*` or `*_m`, which match every link
/// alike, are no clash). Exact names never clash.
pub fn glob_clashes(nominal: &Robot, patterns: &[String]) -> Vec<String> {
    use dhcal_core::params::{glob_match, ParamField};
    let names = |ps: &[ParamId]| -> Vec<String> { ps.iter().map(|p| p.name(nominal)).collect() };
    let Some(link) = nominal.links.iter().position(|l| l.name == "tool") else {
        return Vec::new();
    };
    let mut notes = Vec::new();
    for pat in patterns.iter().filter(|p| p.contains(['*', '?'])) {
        let point: Vec<ParamId> = (0..3)
            .map(ParamId::Tool)
            .filter(|p| glob_match(pat, &p.name(nominal)))
            .collect();
        // The link's parameters the glob selects because of the link's name: it would not
        // select them were the link named "\u{1}" (a name only `*` or `?` can match).
        let by_name: Vec<ParamId> = ParamField::ALL
            .iter()
            .map(|&field| ParamId::Link { link, field })
            .filter(|p| {
                glob_match(pat, &p.name(nominal)) && !glob_match(pat, &format!("\u{1}.{}", p.suffix()))
            })
            .collect();
        if point.is_empty() || by_name.is_empty() {
            continue;
        }
        let (point, by_name) = (names(&point), names(&by_name));
        notes.push(format!(
            "{pat:?} matches both link \"tool\"'s parameters ({}) and the tool point's ({}), because \
             a link is named \"tool\"; to pick one group, give its names exactly: {} (tool point) \
             or {} (link \"tool\")",
            by_name.join(", "),
            point.join(", "),
            point.join(","),
            by_name.join(","),
        ));
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(links: &[&str]) -> Robot {
        let links: Vec<serde_json::Value> = links
            .iter()
            .map(|n| {
                let joint = if *n == "tool" { "fixed" } else { "revolute" };
                serde_json::json!({"name": n, "joint": joint,
                    "d_m": 0.1, "theta_deg": 0, "a_m": 0.2, "alpha_deg": 90})
            })
            .collect();
        let doc = serde_json::json!({"schema": "dhcal.robot/1", "name": "t", "convention": "dh",
            "links": links});
        Robot::from_doc(serde_json::from_value(doc).unwrap(), "t.json").unwrap()
    }

    fn pats(p: &[&str]) -> Vec<String> {
        p.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_glob_over_a_link_named_tool_and_the_tool_point_is_a_clash() {
        let r = robot(&["j1", "j2", "tool"]);
        let notes = glob_clashes(&r, &pats(&["tool.*"]));
        assert_eq!(notes.len(), 1, "{notes:?}");
        let n = &notes[0];
        assert!(
            n.starts_with("\"tool.*\" matches both link \"tool\"'s parameters"),
            "{n}"
        );
        assert!(
            n.contains("(tool.d_m, tool.theta_deg, tool.a_m, tool.alpha_deg)"),
            "{n}"
        );
        assert!(
            n.contains("the tool point's (tool.x_m, tool.y_m, tool.z_m)"),
            "{n}"
        );
        assert!(
            n.contains("exactly: tool.x_m,tool.y_m,tool.z_m (tool point) or tool.d_m,"),
            "{n}"
        );
        // Only the parameters the glob selects are named, one note per clashing glob.
        let notes = glob_clashes(&r, &pats(&["tool.*_m", "j2.*", "?ool.?_m"]));
        assert_eq!(notes.len(), 2, "{notes:?}");
        assert!(
            notes[0].contains("(tool.d_m, tool.a_m) and the tool point's"),
            "{notes:?}"
        );
        assert!(notes[1].starts_with("\"?ool.?_m\" matches"), "{notes:?}");
    }

    #[test]
    fn no_clash_without_the_name_or_for_name_blind_globs() {
        // Globs that match every link alike, exact names, globs that miss one of the groups.
        let r = robot(&["j1", "j2", "tool"]);
        let quiet = pats(&[
            "*",
            "*_m",
            "*.d_m",
            "tool.x_m",
            "tool.d_m",
            "*.x_m",
            "tool.?_deg",
            "j*",
        ]);
        assert_eq!(glob_clashes(&r, &quiet), Vec::<String>::new());
        // No link named tool: `tool.*` selects only the tool point.
        let r = robot(&["j1", "j2", "flange"]);
        assert!(glob_clashes(&r, &pats(&["tool.*", "*"])).is_empty());
    }
}
