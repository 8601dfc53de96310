//! The quadratic model cached at an iterate (`ModelCache`) and the curvature it takes beyond
//! the problem's own: a secant along a rejected step, the residuals' own curvature in a crawl.

use nalgebra::{DMatrix, DVector};

use super::Settings;
use crate::problem::{Kink, Problem};

/// Secant curvature corrections one quadratic model takes (see [`add_secant_curvature`])
/// before rejected steps are met by damping alone.
pub(super) const SECANTS_PER_MODEL: usize = 2;

/// Put the curvature the objective shows along a rejected step `s` into the cached model: the
/// parabola through f(x), the exact slope g.s there and f(x + s) has curvature
/// c = 2 (f(x + s) - f(x) - g.s); where that exceeds the model's own s^T H s, H gains
/// (c - s^T H s) s s^T / |s|^4, so that the model agrees with the objective along s and is
/// unchanged across it. Only for a smooth model (no kink points, whose cones carry their own
/// curvature) and a step along which the objective is convex; `false` (nothing changed)
/// otherwise, or when the model already curves as much.
pub(super) fn add_secant_curvature(cache: &mut ModelCache, s: &[f64], f: f64, f_trial: f64) -> bool {
    let ModelCache {
        gradient: g,
        hessian: h,
        kinks,
        ..
    } = cache;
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
pub(super) const CURVED_AFTER: usize = 100;

/// `h += S` made positive semidefinite: the sum's eigenvalues replaced by their magnitudes
/// (a direction of negative curvature is as long a step as one of positive curvature, never an
/// unbounded one), so that the box QP stays convex.
pub(super) fn add_residual_curvature(h: &mut DMatrix<f64>, s: &DMatrix<f64>) {
    let sum = &*h + s;
    let eig = nalgebra::SymmetricEigen::new((&sum + sum.transpose()) * 0.5);
    let lam = eig.eigenvalues.map(f64::abs);
    let v = &eig.eigenvectors;
    *h = v * DMatrix::from_diagonal(&lam) * v.transpose();
    *h = (&*h + h.transpose()) * 0.5;
}

/// A quadratic model cached at an iterate.
#[derive(Debug, Clone)]
pub(super) struct ModelCache {
    /// The objective at the iterate (to the bit: the model build is the evaluation).
    pub value: f64,
    pub gradient: DVector<f64>,
    /// The model's Hessian, with the whisper of damping (`Settings::damping`) on its diagonal.
    pub hessian: DMatrix<f64>,
    /// The points held as exact cones (see `kink_cones`), when the model was built with a
    /// kink threshold.
    pub kinks: Vec<Kink>,
    /// Whether a point sits at its kink at the iterate.
    pub kink_at: bool,
}

/// The cache of a model just built.
pub(super) fn model_cache_of(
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
    ModelCache {
        value: m.value,
        gradient: m.gradient,
        hessian: h,
        kinks,
        kink_at: problem.kink_at(&m.kink),
    }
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
        let cache = |h: DMatrix<f64>| -> ModelCache {
            ModelCache {
                value: f(&x),
                gradient: g.clone(),
                hessian: h,
                kinks: Vec::new(),
                kink_at: false,
            }
        };
        let s = [-0.5, -0.5];
        let trial = [x[0] + s[0], x[1] + s[1]];
        let mut c = cache(h.clone());
        assert!(add_secant_curvature(&mut c, &s, f(&x), f(&trial)));
        // Along s the corrected model is the objective (a quadratic: exactly)...
        let sv = DVector::from_column_slice(&s);
        let predicted = f(&x) + g.dot(&sv) + 0.5 * sv.dot(&(&c.hessian * &sv));
        assert!(
            (predicted - f(&trial)).abs() < 1e-12,
            "{predicted} vs {}",
            f(&trial)
        );
        // ... across it unchanged, and it stays symmetric.
        let u = DVector::from_vec(vec![1.0, -1.0]);
        assert!((u.dot(&(&c.hessian * &u)) - u.dot(&(&h * &u))).abs() < 1e-12);
        assert!((c.hessian[(0, 1)] - c.hessian[(1, 0)]).abs() < 1e-15);
        // Nothing when the model already curves as much along s, when the objective is
        // concave along it, for a zero step, or with kink points in the model.
        let mut exact = cache(DMatrix::from_row_slice(2, 2, &[6.0, 4.0, 4.0, 5.0]));
        assert!(!add_secant_curvature(&mut exact, &s, f(&x), f(&trial)));
        let mut c = cache(h.clone());
        assert!(!add_secant_curvature(&mut c, &s, f(&x), f(&x) + g.dot(&sv) - 1.0));
        assert!(!add_secant_curvature(&mut c, &[0.0, 0.0], f(&x), f(&x)));
        assert_eq!(c.hessian, h);
        let mut kinked = cache(h.clone());
        kinked
            .kinks
            .push((nalgebra::Vector3::zeros(), nalgebra::Matrix3xX::zeros(2)));
        assert!(!add_secant_curvature(&mut kinked, &s, f(&x), f(&trial)));
        assert_eq!(kinked.hessian, h);
    }
}
