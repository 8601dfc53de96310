//! Performance characteristics of a manipulator from measured positions: the position part of
//! ISO 9283:1998 (pose accuracy AP and repeatability RP, distance accuracy AD and repeatability
//! RD, path accuracy AT and repeatability RT) and the figures of the paper's Table 6 (a
//! least-squares circle fitted to an executed trajectory, its centre offset from the commanded
//! centre, the mean path error against the ideal circle, the improvement). Every function takes
//! positions in one frame and one length unit and returns lengths in that unit (dhcal passes
//! metres). Orientation characteristics (AP_a, AP_b, AP_c, RP_a, ...) need measured
//! orientations, which a single marker does not give, so they are not here. No I/O.
//!
//! The standard's notation is kept: `n` cycles (repeated runs), barycentre `x̄ = (1/n) Σ x_j`,
//! sample standard deviations with `n - 1` in the denominator, so every characteristic needs
//! `n >= 2` cycles.

use nalgebra::{Matrix3, SymmetricEigen, Unit, Vector2, Vector3};

/// Why a characteristic could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IsoError {
    /// A standard deviation needs at least two cycles.
    #[error("{what}: needs at least {needed} cycles, got {got}")]
    TooFewCycles {
        what: &'static str,
        needed: usize,
        got: usize,
    },
    /// Paired lists of different lengths.
    #[error("{what}: {expected} values expected, got {got}")]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// An attained path never crosses the normal plane of a commanded point.
    #[error("attained path {run} does not cross the normal plane at commanded point {point}")]
    NoIntersection { point: usize, run: usize },
    /// The data cannot define the figure (coincident points, collinear points for a circle).
    #[error("{0}")]
    Degenerate(&'static str),
}

/// Barycentre (mean) of a non-empty point set.
pub fn barycentre(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len() as f64
}

/// Mean and sample standard deviation (`n - 1` in the denominator) of `values`.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

fn need_cycles(what: &'static str, got: usize) -> Result<(), IsoError> {
    if got < 2 {
        return Err(IsoError::TooFewCycles { what, needed: 2, got });
    }
    Ok(())
}

/// Pose accuracy and repeatability at one commanded pose (ISO 9283 §7.2.1 and §7.2.2).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseCharacteristics {
    /// Commanded position `(x_c, y_c, z_c)`.
    pub commanded: Vector3<f64>,
    /// Barycentre of the attained positions `(x̄, ȳ, z̄)`.
    pub barycentre: Vector3<f64>,
    /// `AP_P = sqrt((x̄ - x_c)² + (ȳ - y_c)² + (z̄ - z_c)²)`.
    pub ap: f64,
    /// `(AP_x, AP_y, AP_z) = (x̄ - x_c, ȳ - y_c, z̄ - z_c)`.
    pub ap_xyz: Vector3<f64>,
    /// `l̄ = (1/n) Σ l_j` with `l_j = |P_j - barycentre|`.
    pub l_mean: f64,
    /// `S_l = sqrt(Σ (l_j - l̄)² / (n - 1))`.
    pub s_l: f64,
    /// `RP_l = l̄ + 3 S_l`: the radius of the sphere about the barycentre that holds the
    /// attained positions.
    pub rp: f64,
    /// Number of cycles `n`.
    pub cycles: usize,
}

/// Pose accuracy AP and pose repeatability RP from `attained`, the positions reached in `n`
/// cycles to the same `commanded` pose.
///
/// - **AP** (§7.2.1): the deviation between the commanded position and the barycentre of the
///   attained positions, `AP_P = sqrt((x̄ - x_c)² + (ȳ - y_c)² + (z̄ - z_c)²)`, with components
///   `AP_x = x̄ - x_c`, `AP_y = ȳ - y_c`, `AP_z = z̄ - z_c` and `x̄ = (1/n) Σ_j x_j`.
/// - **RP** (§7.2.2): the closeness of agreement of the attained positions after `n`
///   repeat visits from the same direction, `RP_l = l̄ + 3 S_l`, with
///   `l_j = sqrt((x_j - x̄)² + (y_j - ȳ)² + (z_j - z̄)²)`, `l̄ = (1/n) Σ l_j` and
///   `S_l = sqrt(Σ (l_j - l̄)² / (n - 1))`.
pub fn pose_characteristics(
    commanded: Vector3<f64>,
    attained: &[Vector3<f64>],
) -> Result<PoseCharacteristics, IsoError> {
    need_cycles("pose repeatability", attained.len())?;
    let bary = barycentre(attained);
    let l: Vec<f64> = attained.iter().map(|p| (p - bary).norm()).collect();
    let (l_mean, s_l) = mean_std(&l);
    let ap_xyz = bary - commanded;
    Ok(PoseCharacteristics {
        commanded,
        barycentre: bary,
        ap: ap_xyz.norm(),
        ap_xyz,
        l_mean,
        s_l,
        rp: l_mean + 3.0 * s_l,
        cycles: attained.len(),
    })
}

/// Distance accuracy and repeatability between two commanded poses (ISO 9283 §7.5).
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceCharacteristics {
    /// Commanded distance `D_c = |P_c1 - P_c2|`.
    pub commanded: f64,
    /// Mean attained distance `D̄ = (1/n) Σ D_j`, `D_j = |P_1j - P_2j|`.
    pub mean: f64,
    /// `AD_P = D̄ - D_c`.
    pub ad: f64,
    /// `(AD_x, AD_y, AD_z)` with `AD_x = D̄_x - D_cx`, `D_xj = |x_1j - x_2j|`, `D_cx = |x_c1 - x_c2|`.
    pub ad_xyz: Vector3<f64>,
    /// `S_D = sqrt(Σ (D_j - D̄)² / (n - 1))`.
    pub s_d: f64,
    /// `RD = ±3 S_D`, stored as the half-width `3 S_D`.
    pub rd: f64,
    /// `(RD_x, RD_y, RD_z) = 3 (S_Dx, S_Dy, S_Dz)`, the components' half-widths.
    pub rd_xyz: Vector3<f64>,
    /// Number of cycles `n`.
    pub cycles: usize,
}

/// Distance accuracy AD and distance repeatability RD from `n` cycles in which the arm went to
/// commanded pose `c1` (attaining `p1[j]`) and then to `c2` (attaining `p2[j]`).
///
/// - **AD** (§7.5.2): the deviation between the commanded distance and the mean of the attained
///   distances, `AD_P = D̄ - D_c` with `D̄ = (1/n) Σ_j |P_1j - P_2j|` and `D_c = |P_c1 - P_c2|`;
///   per axis `AD_x = D̄_x - D_cx` with `D̄_x = (1/n) Σ_j |x_1j - x_2j|` and `D_cx = |x_c1 - x_c2|`.
/// - **RD** (§7.5.3): the fluctuation of the attained distances, `RD = ±3 S_D` with
///   `S_D = sqrt(Σ_j (D_j - D̄)² / (n - 1))`, and per axis `RD_x = ±3 S_Dx` likewise.
pub fn distance_characteristics(
    c1: Vector3<f64>,
    c2: Vector3<f64>,
    p1: &[Vector3<f64>],
    p2: &[Vector3<f64>],
) -> Result<DistanceCharacteristics, IsoError> {
    if p1.len() != p2.len() {
        return Err(IsoError::LengthMismatch {
            what: "distance: attained positions at the second pose",
            expected: p1.len(),
            got: p2.len(),
        });
    }
    need_cycles("distance repeatability", p1.len())?;
    let d: Vec<f64> = p1.iter().zip(p2).map(|(a, b)| (a - b).norm()).collect();
    let (mean, s_d) = mean_std(&d);
    let dc = (c1 - c2).norm();
    let mut ad_xyz = Vector3::zeros();
    let mut rd_xyz = Vector3::zeros();
    for k in 0..3 {
        let dk: Vec<f64> = p1.iter().zip(p2).map(|(a, b)| (a[k] - b[k]).abs()).collect();
        let (m, s) = mean_std(&dk);
        ad_xyz[k] = m - (c1[k] - c2[k]).abs();
        rd_xyz[k] = 3.0 * s;
    }
    Ok(DistanceCharacteristics {
        commanded: dc,
        mean,
        ad: mean - dc,
        ad_xyz,
        s_d,
        rd: 3.0 * s_d,
        rd_xyz,
        cycles: p1.len(),
    })
}

/// Path characteristics at one commanded point of a path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathPoint {
    /// Commanded point `(x_ci, y_ci, z_ci)`.
    pub commanded: Vector3<f64>,
    /// Barycentre `(x̄_i, ȳ_i, z̄_i)` of the attained paths' crossings of this point's normal plane.
    pub barycentre: Vector3<f64>,
    /// `AT_Pi = |barycentre - commanded|`.
    pub at: f64,
    /// `RT_Pi = l̄_i + 3 S_li`.
    pub rt: f64,
}

/// Path accuracy and repeatability of repeated runs along one commanded path (ISO 9283 §8.2, §8.3).
#[derive(Debug, Clone, PartialEq)]
pub struct PathCharacteristics {
    /// `AT_P = max_i AT_Pi`.
    pub at: f64,
    /// `RT_P = max_i RT_Pi`.
    pub rt: f64,
    /// Per commanded point, in path order.
    pub points: Vec<PathPoint>,
    /// Number of runs `n`.
    pub cycles: usize,
}

/// Where the polyline `run` crosses the plane through `c` with normal `t` while moving along
/// `t` (from the plane's negative side to its positive side, or touching it on a segment that
/// moves along `t`); of several such crossings, the one nearest `c`. Crossings against `t` are
/// not the commanded point's: on a closed or curved path they are the far side of the path
/// (for a circle, the diametrically opposite point), which the plane also cuts.
fn crossing(run: &[Vector3<f64>], c: &Vector3<f64>, t: &Vector3<f64>) -> Option<Vector3<f64>> {
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut consider = |p: Vector3<f64>| {
        let dist = (p - c).norm();
        if best.is_none_or(|(d, _)| dist < d) {
            best = Some((dist, p));
        }
    };
    if run.len() == 1 && (run[0] - c).dot(t) == 0.0 {
        consider(run[0]);
    }
    for w in run.windows(2) {
        let (sa, sb) = ((w[0] - c).dot(t), (w[1] - c).dot(t));
        if sb <= sa {
            continue;
        }
        if sa == 0.0 {
            consider(w[0]);
        }
        if sb == 0.0 {
            consider(w[1]);
        }
        if sa < 0.0 && sb > 0.0 {
            consider(w[0] + (w[1] - w[0]) * (sa / (sa - sb)));
        }
    }
    best.map(|(_, p)| p)
}

/// Path accuracy AT and path repeatability RT of `runs`, `n` attained paths (sampled densely
/// enough to be read as polylines), against the `commanded` path given by `m` points.
///
/// At each commanded point `i` the standard sets up the plane normal to the commanded path
/// (here: normal to the chord through the neighbouring commanded points, or to the first/last
/// segment at the ends) and takes `x_ij`, the point where attained path `j` crosses it in the
/// commanded direction of motion (of several such crossings, the one nearest the commanded
/// point; a crossing against the direction of motion is the far side of a curved path).
///
/// - **AT** (§8.2): the maximum deviation between the commanded path and the barycentre line of
///   the attained paths, `AT_P = max_i sqrt((x̄_i - x_ci)² + (ȳ_i - y_ci)² + (z̄_i - z_ci)²)`
///   with `x̄_i = (1/n) Σ_j x_ij`.
/// - **RT** (§8.3): the closeness of agreement of the attained paths, `RT_P = max_i RT_Pi`,
///   `RT_Pi = l̄_i + 3 S_li`, `l_ij = |P_ij - barycentre_i|`, `l̄_i = (1/n) Σ_j l_ij`,
///   `S_li = sqrt(Σ_j (l_ij - l̄_i)² / (n - 1))`.
pub fn path_characteristics(
    commanded: &[Vector3<f64>],
    runs: &[Vec<Vector3<f64>>],
) -> Result<PathCharacteristics, IsoError> {
    need_cycles("path repeatability", runs.len())?;
    if commanded.len() < 2 {
        return Err(IsoError::Degenerate(
            "path: the commanded path needs at least two points",
        ));
    }
    let m = commanded.len();
    let mut points = Vec::with_capacity(m);
    for (i, c) in commanded.iter().enumerate() {
        let t = commanded[(i + 1).min(m - 1)] - commanded[i.saturating_sub(1)];
        if t.norm() == 0.0 {
            return Err(IsoError::Degenerate(
                "path: consecutive commanded points coincide, the normal plane is undefined",
            ));
        }
        let crossings = runs
            .iter()
            .enumerate()
            .map(|(j, run)| crossing(run, c, &t).ok_or(IsoError::NoIntersection { point: i, run: j }))
            .collect::<Result<Vec<_>, _>>()?;
        let bary = barycentre(&crossings);
        let l: Vec<f64> = crossings.iter().map(|p| (p - bary).norm()).collect();
        let (l_mean, s_l) = mean_std(&l);
        points.push(PathPoint {
            commanded: *c,
            barycentre: bary,
            at: (bary - c).norm(),
            rt: l_mean + 3.0 * s_l,
        });
    }
    Ok(PathCharacteristics {
        at: points.iter().map(|p| p.at).fold(0.0, f64::max),
        rt: points.iter().map(|p| p.rt).fold(0.0, f64::max),
        points,
        cycles: runs.len(),
    })
}

/// A circle in space.
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    pub centre: Vector3<f64>,
    pub radius: f64,
    /// Unit normal of the circle's plane.
    pub normal: Unit<Vector3<f64>>,
}

impl Circle {
    /// Shortest distance from `p` to the circle (not the disc): with `w = p - centre`,
    /// `h = w · n` and `ρ = |w - h n|`, it is `sqrt(h² + (ρ - r)²)`.
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        let w = p - self.centre;
        let h = w.dot(&self.normal);
        let rho = (w - self.normal.into_inner() * h).norm();
        h.hypot(rho - self.radius)
    }
}

/// A least-squares circle fitted to a point set, with how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct CircleFit {
    pub circle: Circle,
    /// RMS distance of the points from the fitted plane.
    pub rms_out_of_plane: f64,
    /// RMS in-plane radial residual `|q_k - c| - r` of the projected points.
    pub rms_radial: f64,
    /// Number of points.
    pub points: usize,
}

/// Fit a circle to `points` (at least three, not collinear): the plane by principal component
/// analysis (the normal is the eigenvector of the scatter matrix `Σ (p - p̄)(p - p̄)ᵀ` with the
/// smallest eigenvalue, i.e. the last right-singular vector of the centred points), then the
/// circle in that plane by geometric least squares, `min Σ_k (|q_k - c| - r)²` over the projected
/// points `q_k`, started from the algebraic (Kåsa) fit and refined by Gauss–Newton.
///
/// The normal is oriented so that the points, in the order given, run counter-clockwise about
/// it (right-hand rule), which makes the result deterministic and says which way the arm went.
pub fn fit_circle(points: &[Vector3<f64>]) -> Result<CircleFit, IsoError> {
    if points.len() < 3 {
        return Err(IsoError::Degenerate("circle fit: needs at least three points"));
    }
    let mean = barycentre(points);
    let scatter: Matrix3<f64> = points.iter().map(|p| (p - mean) * (p - mean).transpose()).sum();
    let eig = SymmetricEigen::new(scatter);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let u = eig.eigenvectors.column(order[0]).into_owned();
    let mut n = eig.eigenvectors.column(order[2]).into_owned();
    if eig.eigenvalues[order[1]] <= 1e-12 * eig.eigenvalues[order[0]].max(f64::MIN_POSITIVE) {
        return Err(IsoError::Degenerate(
            "circle fit: the points are collinear or coincide",
        ));
    }
    // Orientation: the swept area vector of the ordered points.
    let swept: Vector3<f64> = points
        .windows(2)
        .map(|w| (w[0] - mean).cross(&(w[1] - mean)))
        .sum();
    if swept.dot(&n) < 0.0 {
        n = -n;
    }
    let v = n.cross(&u);
    let q: Vec<Vector2<f64>> = points
        .iter()
        .map(|p| Vector2::new((p - mean).dot(&u), (p - mean).dot(&v)))
        .collect();

    // Kåsa: x² + y² + D x + E y + F = 0 in least squares (3x3 normal equations).
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for p in &q {
        let row = Vector3::new(p.x, p.y, 1.0);
        ata += row * row.transpose();
        atb += row * -(p.x * p.x + p.y * p.y);
    }
    let sol = ata
        .lu()
        .solve(&atb)
        .ok_or(IsoError::Degenerate("circle fit: singular algebraic fit"))?;
    let mut c = Vector2::new(-sol.x / 2.0, -sol.y / 2.0);
    let mut r = (c.norm_squared() - sol.z).max(0.0).sqrt();

    // Gauss–Newton on the geometric residuals e_k = |q_k - c| - r.
    for _ in 0..100 {
        let mut jtj = Matrix3::zeros();
        let mut jte = Vector3::zeros();
        for p in &q {
            let w = p - c;
            let dist = w.norm();
            if dist == 0.0 {
                continue;
            }
            let row = Vector3::new(-w.x / dist, -w.y / dist, -1.0);
            jtj += row * row.transpose();
            jte += row * (dist - r);
        }
        let Some(step) = jtj.lu().solve(&-jte) else { break };
        c += Vector2::new(step.x, step.y);
        r += step.z;
        if step.norm() <= 1e-15 * (1.0 + r) {
            break;
        }
    }
    let np = points.len() as f64;
    let rms_radial = (q.iter().map(|p| ((p - c).norm() - r).powi(2)).sum::<f64>() / np).sqrt();
    let rms_out_of_plane = (points.iter().map(|p| (p - mean).dot(&n).powi(2)).sum::<f64>() / np).sqrt();
    Ok(CircleFit {
        circle: Circle {
            centre: mean + u * c.x + v * c.y,
            radius: r,
            normal: Unit::new_normalize(n),
        },
        rms_out_of_plane,
        rms_radial,
        points: points.len(),
    })
}

/// The paper's Table 6 "offset of center": distance between the fitted and the commanded centre.
pub fn centre_offset(fit: &Circle, commanded_centre: &Vector3<f64>) -> f64 {
    (fit.centre - commanded_centre).norm()
}

/// A mean with the half-width of its 95 % confidence interval (normal approximation,
/// `1.96 s / sqrt(n)` with `s` the sample standard deviation), as the paper's tables give it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanCi {
    pub mean: f64,
    pub ci95: f64,
    pub n: usize,
}

/// Mean and 95 % half-width of `values` (half-width 0 for a single value).
pub fn mean_ci95(values: &[f64]) -> MeanCi {
    let n = values.len();
    if n == 0 {
        return MeanCi {
            mean: f64::NAN,
            ci95: f64::NAN,
            n,
        };
    }
    if n == 1 {
        return MeanCi {
            mean: values[0],
            ci95: 0.0,
            n,
        };
    }
    let (mean, s) = mean_std(values);
    MeanCi {
        mean,
        ci95: 1.96 * s / (n as f64).sqrt(),
        n,
    }
}

/// Mean path error against the ideal circle: the mean over the executed points of their
/// shortest distance to the ideal circle ([`Circle::distance`]), with its 95 % half-width.
pub fn mean_path_error(executed: &[Vector3<f64>], ideal: &Circle) -> MeanCi {
    let d: Vec<f64> = executed.iter().map(|p| ideal.distance(p)).collect();
    mean_ci95(&d)
}

/// Mean error between executed and ideal samples taken at the same instants, `|p_k - i_k|`,
/// with its 95 % half-width: the time-matched reading of the paper's Table 6 "error".
pub fn mean_pointwise_error(executed: &[Vector3<f64>], ideal: &[Vector3<f64>]) -> Result<MeanCi, IsoError> {
    if executed.len() != ideal.len() {
        return Err(IsoError::LengthMismatch {
            what: "pointwise error: ideal samples",
            expected: executed.len(),
            got: ideal.len(),
        });
    }
    let d: Vec<f64> = executed.iter().zip(ideal).map(|(a, b)| (a - b).norm()).collect();
    Ok(mean_ci95(&d))
}

/// The paper's "improvement": `100 (before - after) / before`, in percent.
pub fn improvement_percent(before: f64, after: f64) -> f64 {
    100.0 * (before - after) / before
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-9, "{a} != {b}");
    }

    #[test]
    fn pose_accuracy_and_repeatability() {
        // Commanded (0,0,0); attained (0,0,0), (4,0,0), (1,0,0), (3,0,0).
        // Barycentre (2,0,0): AP = 2, AP_x = 2. l_j = 2, 2, 1, 1: l̄ = 1.5,
        // S_l = sqrt((4 · 0.25) / 3) = sqrt(1/3) = 0.577350..., RP = 1.5 + 3 · 0.57735 = 3.232050...
        let att = [v(0., 0., 0.), v(4., 0., 0.), v(1., 0., 0.), v(3., 0., 0.)];
        let r = pose_characteristics(v(0., 0., 0.), &att).unwrap();
        close(r.ap, 2.0);
        close(r.ap_xyz.x, 2.0);
        close(r.ap_xyz.y, 0.0);
        close(r.l_mean, 1.5);
        close(r.s_l, (1.0f64 / 3.0).sqrt());
        close(r.rp, 1.5 + 3.0 * (1.0f64 / 3.0).sqrt());
        // Offset in every axis: commanded (1,1,1), attained (2,3,1) and (2,3,3): barycentre
        // (2,3,2), AP = sqrt(1 + 4 + 1) = sqrt 6, components (1, 2, 1); l = 1, 1: RP = 1.
        let r = pose_characteristics(v(1., 1., 1.), &[v(2., 3., 1.), v(2., 3., 3.)]).unwrap();
        close(r.ap, 6f64.sqrt());
        assert_eq!(r.ap_xyz, v(1., 2., 1.));
        close(r.rp, 1.0);
        assert!(pose_characteristics(v(0., 0., 0.), &att[..1]).is_err());
    }

    #[test]
    fn distance_accuracy_and_repeatability() {
        // Commanded P1 = (0,0,0), P2 = (3,4,0): D_c = 5, D_c(x,y,z) = (3, 4, 0).
        // Cycles: (0,0,0)->(3,4,0): D = 5; (0,0,0)->(6,8,0): D = 10; (1,0,0)->(1,3,4): D = 5.
        // D̄ = 20/3, AD = 5/3. S_D = sqrt(((5/3)² · 2 + (10/3)²) / 2) = sqrt(25/3) = 2.886751...,
        // RD = 3 S_D = 8.660254...
        // Per axis: D_x = 3, 6, 0 -> mean 3, AD_x = 0, S = 3, RD_x = 9;
        //           D_y = 4, 8, 3 -> mean 5, AD_y = 1, S = sqrt((1 + 9 + 4)/2) = sqrt 7;
        //           D_z = 0, 0, 4 -> mean 4/3, AD_z = 4/3.
        let p1 = [v(0., 0., 0.), v(0., 0., 0.), v(1., 0., 0.)];
        let p2 = [v(3., 4., 0.), v(6., 8., 0.), v(1., 3., 4.)];
        let r = distance_characteristics(v(0., 0., 0.), v(3., 4., 0.), &p1, &p2).unwrap();
        close(r.commanded, 5.0);
        close(r.mean, 20.0 / 3.0);
        close(r.ad, 5.0 / 3.0);
        close(r.s_d, (25.0f64 / 3.0).sqrt());
        close(r.rd, 3.0 * (25.0f64 / 3.0).sqrt());
        close(r.ad_xyz.x, 0.0);
        close(r.ad_xyz.y, 1.0);
        close(r.ad_xyz.z, 4.0 / 3.0);
        close(r.rd_xyz.x, 9.0);
        close(r.rd_xyz.y, 3.0 * 7f64.sqrt());
        assert!(distance_characteristics(v(0., 0., 0.), v(1., 0., 0.), &p1, &p2[..2]).is_err());
    }

    #[test]
    fn path_accuracy_interpolates_crossings_and_takes_the_maximum() {
        // Commanded: the x axis at x = 0..4; normal planes x = x_i. Run A is y = 1, run B is
        // y = 3 + 0.5 x, both sampled at x = -0.5, 0.5, ..., 4.5 (linear, so crossings are exact).
        // At x_i: barycentre y = 2 + 0.25 x_i -> AT_Pi = 2 + 0.25 x_i, max at x = 4: AT = 3.
        // l_Aj = l_Bj = 1 + 0.25 x_i, S = 0 -> RT_Pi = 1 + 0.25 x_i, RT = 2.
        let commanded: Vec<_> = (0..5).map(|i| v(i as f64, 0., 0.)).collect();
        let xs: Vec<f64> = (0..6).map(|k| k as f64 - 0.5).collect();
        let a: Vec<_> = xs.iter().map(|&x| v(x, 1., 0.)).collect();
        let b: Vec<_> = xs.iter().map(|&x| v(x, 3. + 0.5 * x, 0.)).collect();
        let r = path_characteristics(&commanded, &[a, b]).unwrap();
        close(r.at, 3.0);
        close(r.rt, 2.0);
        close(r.points[2].at, 2.5);
        close(r.points[2].barycentre.y, 2.5);
    }

    #[test]
    fn path_repeatability_uses_the_sample_deviation() {
        // Three runs y = 0, y = 0, y = 3 along the x axis: barycentre y = 1 -> AT = 1.
        // l = 1, 1, 2: l̄ = 4/3, S = sqrt(((1/3)² · 2 + (2/3)²) / 2) = sqrt(1/3),
        // RT = 4/3 + 3 sqrt(1/3) = 3.065384...
        let commanded: Vec<_> = (0..3).map(|i| v(i as f64, 0., 0.)).collect();
        let run = |y: f64| (0..3).map(|i| v(i as f64, y, 0.)).collect::<Vec<_>>();
        let r = path_characteristics(&commanded, &[run(0.), run(0.), run(3.)]).unwrap();
        close(r.at, 1.0);
        close(r.rt, 4.0 / 3.0 + 3.0 * (1.0f64 / 3.0).sqrt());
        // A run that stops short never crosses the last normal plane.
        let short = vec![v(0., 0., 0.), v(1., 0., 0.)];
        assert_eq!(
            path_characteristics(&commanded, &[run(0.), short]),
            Err(IsoError::NoIntersection { point: 2, run: 1 })
        );
    }

    #[test]
    fn path_crossings_on_a_circle_ignore_its_far_side() {
        // Commanded: the unit circle about the origin, counter-clockwise, 8 points. Two runs on
        // the circle of radius 1.1 (same centre), each starting 0.05 rad after the commanded
        // start and ending 0.05 rad before a full lap, sampled every 1/1000 of a lap. At the
        // commanded start (1, 0, 0) the normal plane is y = 0 (chord from the 1st to the 2nd
        // point, tangent-ish); the runs cross it forward only near (1.1, 0, 0) — which they
        // never reach, as they start after it and stop before it — and backward at (-1.1, 0, 0),
        // which is not a crossing of the commanded point: so NoIntersection, not AT = 2.1.
        let commanded: Vec<_> = (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 8.0;
                v(a.cos(), a.sin(), 0.)
            })
            .collect();
        let run: Vec<_> = (0..=1000)
            .map(|k| {
                let a = 0.05 + (std::f64::consts::TAU - 0.1) * k as f64 / 1000.0;
                v(1.1 * a.cos(), 1.1 * a.sin(), 0.)
            })
            .collect();
        let r = path_characteristics(&commanded, &[run.clone(), run.clone()]);
        assert_eq!(r, Err(IsoError::NoIntersection { point: 0, run: 0 }));
        // Without the first and last points every plane is crossed forward. At the interior
        // points the normal is the chord through both neighbours, which on an evenly spaced
        // circle is the tangent: the plane holds the radius through the point, and the
        // crossing is at radius 1.1, AT_Pi = 0.1 (not the 2.1 of the far side). Both runs are
        // the same: RT = 0.
        let r = path_characteristics(&commanded[1..7], &[run.clone(), run]).unwrap();
        for p in &r.points[1..5] {
            // (the polyline chords sag by up to 1.1 (2 pi / 1000)² / 8 = 5.4e-6 inside the arc)
            assert!((p.at - 0.1).abs() < 1e-5, "{}", p.at);
        }
        assert!(r.at < 0.2 && r.rt < 1e-12);
    }

    #[test]
    fn circle_through_exact_points() {
        // Centre (1,2,3), radius 2, plane z = 3, counter-clockwise seen from +z:
        // (3,2,3), (1,4,3), (-1,2,3), (1,0,3) -> centre (1,2,3), r = 2, normal +z.
        let pts = [v(3., 2., 3.), v(1., 4., 3.), v(-1., 2., 3.), v(1., 0., 3.)];
        let f = fit_circle(&pts).unwrap();
        assert!((f.circle.centre - v(1., 2., 3.)).norm() < 1e-12);
        close(f.circle.radius, 2.0);
        close(f.circle.normal.z, 1.0);
        close(f.rms_radial, 0.0);
        // Reversed order: clockwise about +z, so the normal flips.
        let rev: Vec<_> = pts.iter().rev().copied().collect();
        close(fit_circle(&rev).unwrap().circle.normal.z, -1.0);
    }

    #[test]
    fn circle_least_squares_with_radial_and_normal_noise() {
        // Radii 2.1, 1.9, 2.1, 1.9 along +x, +y, -x, -y of (1,2,3): symmetric under x -> -x and
        // y -> -y about the centre, so the fit keeps centre (1,2,3) and r = mean = 2.0; every
        // radial residual is ±0.1, RMS 0.1.
        let pts = [v(3.1, 2., 3.), v(1., 3.9, 3.), v(-1.1, 2., 3.), v(1., 0.1, 3.)];
        let f = fit_circle(&pts).unwrap();
        assert!((f.circle.centre - v(1., 2., 3.)).norm() < 1e-9);
        close(f.circle.radius, 2.0);
        close(f.rms_radial, 0.1);
        // Heights 3.1, 2.9, 3.1, 2.9 on the exact circle: the height deviations ±0.1 are
        // uncorrelated with x and y (Σ (x - 1)·dz = 0.2 - 0.2 = 0), so the plane stays z = 3;
        // out-of-plane RMS 0.1, centre (1,2,3), r = 2.
        let pts = [v(3., 2., 3.1), v(1., 4., 2.9), v(-1., 2., 3.1), v(1., 0., 2.9)];
        let f = fit_circle(&pts).unwrap();
        assert!((f.circle.centre - v(1., 2., 3.)).norm() < 1e-9);
        close(f.circle.radius, 2.0);
        close(f.rms_out_of_plane, 0.1);
        close(f.circle.normal.z.abs(), 1.0);
        assert!(fit_circle(&[v(0., 0., 0.), v(1., 0., 0.), v(2., 0., 0.)]).is_err());
    }

    #[test]
    fn tilted_circle_is_recovered() {
        // A radius-0.1 circle about (0.3, 0, 0.2) in the plane with normal (0, 1, 1)/sqrt 2,
        // sampled at 12 angles: the fit reproduces it.
        let n = v(0., 1., 1.).normalize();
        let a = v(1., 0., 0.);
        let b = n.cross(&a);
        let c = v(0.3, 0., 0.2);
        let pts: Vec<_> = (0..12)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 12.0;
                c + (a * t.cos() + b * t.sin()) * 0.1
            })
            .collect();
        let f = fit_circle(&pts).unwrap();
        assert!((f.circle.centre - c).norm() < 1e-12);
        close(f.circle.radius, 0.1);
        assert!((f.circle.normal.into_inner() - n).norm() < 1e-12);
        close(centre_offset(&f.circle, &v(0.3, 0.03, 0.24)), 0.05);
    }

    #[test]
    fn table6_errors() {
        // Ideal circle about the origin, normal +z, r = 1. (2,0,0) is 1 away; (1,0,1) is 1 above
        // the circle; (0.5,0,0) is 0.5 inside: mean (1 + 1 + 0.5)/3 = 0.8333...
        // Sample deviation of (1, 1, 0.5): mean 5/6, S = sqrt((1/36 · 2 + 4/36)/2) = sqrt(1/12),
        // CI = 1.96 sqrt(1/12) / sqrt 3 = 1.96 / 6 = 0.32666...
        let ideal = Circle {
            centre: v(0., 0., 0.),
            radius: 1.0,
            normal: Vector3::z_axis(),
        };
        let e = mean_path_error(&[v(2., 0., 0.), v(1., 0., 1.), v(0.5, 0., 0.)], &ideal);
        close(e.mean, 2.5 / 3.0);
        close(e.ci95, 1.96 / 6.0);
        close(ideal.distance(&v(0., 0., 1.)), 2f64.sqrt());
        let p =
            mean_pointwise_error(&[v(1., 0., 0.), v(0., 3., 4.)], &[v(0., 0., 0.), v(0., 0., 0.)]).unwrap();
        close(p.mean, 3.0);
        // Paper, Table 6: original 36.43 mm, roll 17.12 mm -> 53.0 %.
        assert!((improvement_percent(36.43, 17.12) - 53.0).abs() < 0.05);
    }
}
