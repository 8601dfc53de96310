//! The `dhcal.fit/1` report: what was fitted, how the solver went, what each parameter became
//! (in the unit its name carries: `_m` or `_deg`), per-point residuals before and after (mm), and
//! the identifiability analysis at the solution: column-scaled singular values, numerical rank,
//! the null directions as named parameter combinations, the parameters held at nominal and why,
//! weak directions, standard errors, strong correlations and the Borm–Menq index O1.

use std::collections::BTreeMap;

use dhcal_core::artefact::Provenance;
use dhcal_core::identifiability::{split_dependent, svd_summary, Held, EXACT_TOL, WEAK_RELATIVE};
use dhcal_core::point_table::PointTable;
use dhcal_core::{ParamId, Robot};
use nalgebra::DMatrix;
use serde::Serialize;

use crate::problem::{Objective, Problem};
use crate::solver::{Iteration, Outcome, Settings, Status};
use crate::FitOptions;

/// Schema tag of the fit report.
pub const SCHEMA: &str = "dhcal.fit/1";

/// A parameter held at its nominal value.
#[derive(Debug, Clone, Serialize)]
pub struct HeldParam {
    pub name: String,
    pub reason: String,
    /// The combination of solved parameters that mimics it (units of each name), empty when the
    /// parameter does not move the measured point at all.
    pub mimicked_by: BTreeMap<String, f64>,
}

fn clean(v: f64) -> f64 {
    // Values below 1e-12 of their scale are rounding noise; print them as 0 so that reports
    // do not show -0.0 or 1e-17 and stay stable across platforms.
    if v.abs() < 1e-12 {
        0.0
    } else {
        v
    }
}

/// Name a direction `x` (scaled coordinates over `params`) in physical units, normalised so the
/// largest weight is 1 (or so that `pivot` has weight 1), dropping weights below 1e-6.
fn name_direction(
    robot: &Robot,
    params: &[ParamId],
    scale: &[f64],
    x: &[f64],
    pivot: Option<usize>,
) -> BTreeMap<String, f64> {
    let phys: Vec<f64> = params
        .iter()
        .zip(scale)
        .zip(x)
        .map(|((p, s), v)| v * s * p.display_scale())
        .collect();
    let norm = match pivot {
        Some(i) => phys[i],
        None => {
            let m = phys
                .iter()
                .fold(0.0f64, |m, v| if v.abs() > m.abs() { *v } else { m });
            if m == 0.0 {
                1.0
            } else {
                m
            }
        }
    };
    let mut out = BTreeMap::new();
    for (p, v) in params.iter().zip(&phys) {
        let w = v / norm;
        if w.abs() > 1e-6 {
            out.insert(p.name(robot), (w * 1e9).round() / 1e9);
        }
    }
    out
}

impl HeldParam {
    /// Describe held column `h` of the start-point split.
    pub fn new(robot: &Robot, free: &[ParamId], bounds: &[f64], kept: &[usize], h: &Held) -> Self {
        let name = free[h.column].name(robot);
        if h.zero_effect {
            return HeldParam {
                name,
                reason: "does not move the measured point".into(),
                mimicked_by: BTreeMap::new(),
            };
        }
        let mimicked_by = dhcal_core::identifiability::mimicked_by(robot, free, bounds, kept, h);
        let combo: Vec<String> = mimicked_by.iter().map(|(n, w)| format!("{w:+.4} {n}")).collect();
        HeldParam {
            name: name.clone(),
            reason: format!(
                "not identifiable from these points: its effect equals {} (a null direction of the Jacobian)",
                combo.join(" ")
            ),
            mimicked_by,
        }
    }
}

/// One parameter's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct ParamReport {
    /// Parameter name; every value below is in the unit this name carries (m or deg).
    pub name: String,
    /// `fitted` or `held`.
    pub status: &'static str,
    pub nominal: f64,
    pub deviation: f64,
    pub fitted: f64,
    pub bound: f64,
    pub at_bound: bool,
    /// 1-sigma standard error (linearised at the solution); absent for held parameters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub standard_error: Option<f64>,
}

/// Residual of one point before and after: one record of `residuals` in `fit.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PointReport<'a> {
    pub id: &'a str,
    pub residual_before_mm: f64,
    pub residual_after_mm: f64,
}

/// Every point's distance from its prediction before and after the fit (m), beside the points
/// they belong to; written as one [`PointReport`] per point, formed as it is written (a large
/// set's records are not built and freed one by one).
#[derive(Debug, Clone)]
pub struct Residuals<'a> {
    points: &'a PointTable,
    pub before_m: Vec<f64>,
    pub after_m: Vec<f64>,
}

impl<'a> Residuals<'a> {
    /// Point `i`'s record.
    pub fn record(&self, i: usize) -> PointReport<'a> {
        PointReport {
            id: self.points.id(i),
            residual_before_mm: self.before_m[i] * 1e3,
            residual_after_mm: self.after_m[i] * 1e3,
        }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

impl Serialize for Residuals<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((0..self.len()).map(|i| self.record(i)))
    }
}

/// A weak direction at the solution.
#[derive(Debug, Clone, Serialize)]
pub struct WeakDirection {
    /// Named combination (units of each name), largest weight 1.
    pub direction: BTreeMap<String, f64>,
    /// Column-scaled singular value (m).
    pub singular_value: f64,
    /// Singular value over the largest one.
    pub relative: f64,
    /// Predicted 1-sigma of the direction's coefficient, in units of the bounds.
    pub sigma_over_bound: f64,
}

/// A strong correlation between two fitted parameters.
#[derive(Debug, Clone, Serialize)]
pub struct Correlation {
    pub a: String,
    pub b: String,
    pub r: f64,
}

/// The identifiability section.
#[derive(Debug, Clone, Serialize)]
pub struct Identifiability {
    /// Number of free parameters.
    pub parameters: usize,
    /// Numerical rank of the column-scaled Jacobian at the solution.
    pub rank: usize,
    /// Relative tolerance of the rank decision.
    pub rank_tolerance_relative: f64,
    /// Column-scaled singular values at the solution (m; columns scaled by their bounds).
    pub singular_values: Vec<f64>,
    /// Directions the data cannot see at the solution, one per rank deficiency, each naming the
    /// parameter it is solved for with weight 1.
    pub null_space: Vec<BTreeMap<String, f64>>,
    /// Parameters held at nominal (decided at the start point).
    pub held_at_nominal: Vec<String>,
    /// Why each was held.
    pub held: Vec<HeldParam>,
    /// Parameters of a null group pinned on their bound at the solution (the rest of the
    /// combination the data sees is carried by other members of the group).
    pub pinned_at_bound: Vec<String>,
    /// Identifiable but weak directions: relative singular value below `weak_relative`, or a
    /// predicted 1-sigma above the bounds.
    pub weak: Vec<WeakDirection>,
    pub weak_relative: f64,
    /// Pairs of fitted parameters with |correlation| > 0.95.
    pub correlations: Vec<Correlation>,
    /// Borm–Menq O1 over the fitted parameters' scaled Jacobian (m).
    pub observability_o1: f64,
    /// The 1-sigma measurement noise used for standard errors (m), and where it came from.
    pub sigma_m: f64,
    pub sigma_source: &'static str,
}

/// Summary error statistics (mm).
#[derive(Debug, Clone, Serialize)]
pub struct ErrorStats {
    pub mean_mm: f64,
    pub rms_mm: f64,
    pub max_mm: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct FitReport<'a> {
    pub schema: &'static str,
    pub model: String,
    pub objective: Objective,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub huber_delta_m: Option<f64>,
    pub status: Status,
    pub message: String,
    pub points: usize,
    /// The observations' frame: `base`, or `measurement` (registered first; see `registration`).
    pub frame: &'static str,
    /// Objective before and after, in m (sum-norm, Huber) or m^2 (least squares).
    pub objective_before: f64,
    pub objective_after: f64,
    /// The paper's E (sum of distances) and the sum of squares, before and after.
    pub e_before_m: f64,
    pub e_after_m: f64,
    pub sse_before_m2: f64,
    pub sse_after_m2: f64,
    pub error_before: ErrorStats,
    pub error_after: ErrorStats,
    /// Measurement frame: the closed-form registration the fit started from. `error_before`
    /// and every base and tool deviation are then relative to it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub registration: Option<crate::frame::RegistrationReport>,
    /// Ids of the points whose residual after the fit is far beyond the robust scale.
    pub outliers: Vec<&'a str>,
    pub outlier_rule: crate::frame::OutlierRule,
    /// With `--reject-outliers`: the ids left out of this fit (outliers of a first fit on all).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected: Option<Vec<String>>,
    /// What looks wrong without being certainly wrong (also on stderr).
    pub warnings: Vec<String>,
    /// `--target-mean-error-m` and whether the paper's E <= k a holds after the fit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_mean_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_met: Option<bool>,
    pub iterations: Vec<Iteration>,
    pub settings: Settings,
    pub parameters: Vec<ParamReport>,
    pub identifiability: Identifiability,
    pub residuals: Residuals<'a>,
    /// Filled by the binary.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// Mean, RMS and maximum of distances in metres, in mm.
pub fn stats(d: &[f64]) -> ErrorStats {
    let n = d.len().max(1) as f64;
    ErrorStats {
        mean_mm: d.iter().sum::<f64>() / n * 1e3,
        rms_mm: (d.iter().map(|v| v * v).sum::<f64>() / n).sqrt() * 1e3,
        max_mm: d.iter().fold(0.0f64, |m, v| m.max(*v)) * 1e3,
    }
}

/// Assemble the report and the analysis at the solution.
#[allow(clippy::too_many_arguments)]
pub fn build<'a>(
    nominal: &Robot,
    calibrated: &Robot,
    points: &'a PointTable,
    free: &[ParamId],
    bounds: &[f64],
    problem: &Problem,
    outcome: &Outcome,
    held: Vec<HeldParam>,
    r_at_solution: Option<DMatrix<f64>>,
    distances_at_solution: Option<Vec<f64>>,
    opts: &FitOptions,
    notes: &mut Vec<String>,
) -> FitReport<'a> {
    // The same points and trig tables as the solve, at nominal and at the solution.
    let at_nominal = Problem {
        nominal: nominal.clone(),
        params: vec![],
        scale: vec![],
        ..problem.clone()
    };
    let before = at_nominal.distances(&[]);
    let objective_before: f64 = before
        .iter()
        .map(|&d| problem.objective.loss(d, problem.delta))
        .sum();
    let after = distances_at_solution.unwrap_or_else(|| problem.distances(&outcome.x));
    let n = points.len();

    // Identifiability at the solution, over every free parameter.
    // (The rounds usually end with this very factor in hand.)
    let j_all = r_at_solution.unwrap_or_else(|| {
        dhcal_core::identifiability::scaled_jacobian_trig(
            calibrated,
            free,
            bounds,
            &problem.joints,
            &problem.trig,
            problem.approach.as_deref().map(|v| v.as_slice()),
        )
    });
    let summary = svd_summary(&j_all, n);
    let split = split_dependent(&j_all, EXACT_TOL);
    let null_space: Vec<BTreeMap<String, f64>> = split
        .held
        .iter()
        .map(|h| {
            let mut x = vec![0.0; free.len()];
            x[h.column] = 1.0;
            for (k, c) in split.kept.iter().zip(&h.combination) {
                x[*k] = -c;
            }
            name_direction(calibrated, free, bounds, &x, Some(h.column))
        })
        .collect();

    // Noise level for standard errors.
    let fitted_count = problem.params.len();
    let sse: f64 = after.iter().map(|d| d * d).sum();
    let sigmas = points.sigma_m();
    let (sigma, sigma_source) = if sigmas.iter().all(Option::is_some) {
        let s2: f64 = sigmas.iter().flatten().map(|s| s.powi(2)).sum::<f64>() / n as f64;
        (s2.sqrt(), "observations' sigma_m")
    } else {
        let dof = (3 * n).saturating_sub(fitted_count).max(1);
        ((sse / dof as f64).sqrt(), "residuals: sqrt(SSE / (3N - P))")
    };

    let s_max = summary.singular_values.first().copied().unwrap_or(0.0);
    let mut weak = Vec::new();
    for i in 0..summary.rank {
        let s = summary.singular_values[i];
        let relative = s / s_max;
        let sigma_over_bound = sigma / s;
        if relative < WEAK_RELATIVE || sigma_over_bound > 1.0 {
            weak.push(WeakDirection {
                direction: name_direction(calibrated, free, bounds, &summary.directions[i], None),
                singular_value: s,
                relative,
                sigma_over_bound,
            });
        }
    }
    for w in &weak {
        let combo: Vec<String> = w.direction.iter().map(|(n, v)| format!("{v:+.3} {n}")).collect();
        notes.push(format!(
            "weak direction (relative singular value {:.1e}, 1-sigma {:.2} x bound): {}",
            w.relative,
            w.sigma_over_bound,
            combo.join(" ")
        ));
    }

    // Covariance of the fitted parameters (scaled), linearised at the solution.
    // The fitted parameters' columns are a subset of j_all's (same scaling): J_f = Q R[:, f],
    // so the R factor of R[:, f] is J_f's, without another pass over the points.
    let jf = {
        let idx: Vec<usize> = problem
            .params
            .iter()
            .map(|p| {
                free.iter()
                    .position(|f| f == p)
                    .expect("fitted parameters are free")
            })
            .collect();
        dhcal_core::identifiability::select_columns(&j_all, &idx)
    };
    let fitted_summary = svd_summary(&jf, n);
    // jf is the R factor of the scaled Jacobian: R^T R = J^T J.
    let normal = jf.tr_mul(&jf);
    let cov: Option<DMatrix<f64>> = normal.clone().try_inverse().map(|c| c * (sigma * sigma));
    let mut correlations = Vec::new();
    if let Some(c) = &cov {
        for a in 0..fitted_count {
            for b in a + 1..fitted_count {
                let r = c[(a, b)] / (c[(a, a)] * c[(b, b)]).sqrt();
                if r.abs() > 0.95 {
                    correlations.push(Correlation {
                        a: problem.params[a].name(nominal),
                        b: problem.params[b].name(nominal),
                        r,
                    });
                }
            }
        }
    }

    let parameters = free
        .iter()
        .zip(bounds)
        .map(|(p, b)| {
            let scale = p.display_scale();
            let nom = p.get(nominal);
            let fit = p.get(calibrated);
            let solved = problem.params.iter().position(|q| q == p);
            let pinned = solved.is_none() && (fit - nom).abs() > 0.0;
            let at_bound = solved.is_some_and(|i| outcome.x[i].abs() >= 1.0 - 1e-6) || pinned;
            ParamReport {
                name: p.name(nominal),
                status: if solved.is_some() {
                    "fitted"
                } else if pinned {
                    "pinned"
                } else {
                    "held"
                },
                // (As the models are written: the deviation is that of the written values.)
                nominal: clean(p.display(nom)),
                deviation: clean(p.display(fit) - p.display(nom)),
                fitted: p.display(fit),
                bound: p.display(*b),
                at_bound,
                standard_error: solved.and_then(|i| cov.as_ref().map(|c| c[(i, i)].sqrt() * b * scale)),
            }
        })
        .collect();

    let target_met = opts
        .target_mean_error_m
        .map(|a| after.iter().sum::<f64>() <= n as f64 * a);
    FitReport {
        schema: SCHEMA,
        model: nominal.name.clone(),
        objective: opts.objective,
        huber_delta_m: (opts.objective == Objective::Huber).then_some(opts.huber_delta_m),
        status: outcome.status,
        message: outcome.message.clone(),
        points: n,
        frame: points.frame().as_str(),
        objective_before,
        objective_after: outcome.objective_final,
        e_before_m: before.iter().sum(),
        e_after_m: after.iter().sum(),
        sse_before_m2: before.iter().map(|d| d * d).sum(),
        sse_after_m2: sse,
        error_before: stats(&before),
        error_after: stats(&after),
        registration: None,
        outliers: vec![],
        outlier_rule: crate::frame::outliers(&[], 0).1,
        rejected: None,
        warnings: vec![],
        target_mean_error_m: opts.target_mean_error_m,
        target_met,
        iterations: outcome.iterations.clone(),
        settings: opts.settings.clone(),
        parameters,
        identifiability: Identifiability {
            parameters: free.len(),
            rank: summary.rank,
            rank_tolerance_relative: EXACT_TOL,
            singular_values: summary.singular_values.clone(),
            null_space,
            held_at_nominal: held.iter().map(|h| h.name.clone()).collect(),
            held,
            pinned_at_bound: vec![],
            weak,
            weak_relative: WEAK_RELATIVE,
            correlations,
            observability_o1: fitted_summary.observability_o1,
            sigma_m: sigma,
            sigma_source,
        },
        residuals: Residuals {
            points,
            before_m: before,
            after_m: after,
        },
        provenance: None,
    }
}
