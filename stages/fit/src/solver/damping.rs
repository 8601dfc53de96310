//! The damping rule of the quadratic subproblem: Levenberg–Marquardt damping `mu` relative to
//! each diagonal entry of the model's Hessian, updated by the gain ratio of each step as Nielsen
//! does (with a faster release after a well-predicted step), harder after a wrong prediction,
//! and lifted for a second, all but undamped look before a point is called optimal. The cone
//! subproblem has the box trust region instead (`State::radius`).

use nalgebra::DMatrix;

/// Damping factor after a step the model predicted within 10 %.
const MU_FAST: f64 = 1e-3;

/// Above this damping no step the model proposes is worth trying: the solve has collapsed.
const MU_CEILING: f64 = 1e12;

/// Above this damping the quadratic model is failing (many points at their kink, e.g. exact
/// data): `Auto` finishes with the exact cone subproblem where affordable.
const MU_FAILING: f64 = 1e6;

/// Undamped second looks (see [`Damping::undamp`]) per kind of model.
const UNDAMPED_LOOKS: usize = 3;

/// The damping state of one solve.
#[derive(Debug, Clone)]
pub(super) struct Damping {
    /// The damping, relative to each diagonal entry of the model's Hessian.
    pub mu: f64,
    /// Nielsen's growth factor: doubled at each rejection, reset by an acceptance.
    nu: f64,
    /// Undamped looks taken since the model last changed kind.
    undamped_looks: usize,
}

impl Damping {
    pub fn new(initial: f64) -> Self {
        Damping {
            mu: initial,
            nu: 2.0,
            undamped_looks: 0,
        }
    }

    /// The damped Hessian `H + mu diag(H)` (a zero diagonal entry counted as the smallest
    /// positive number).
    pub fn apply(&self, h: &DMatrix<f64>) -> DMatrix<f64> {
        let mut hd = h.clone();
        for i in 0..hd.ncols() {
            hd[(i, i)] += self.mu * h[(i, i)].max(f64::MIN_POSITIVE);
        }
        hd
    }

    /// Whether [`Damping::harder`] may still raise the damping.
    pub fn below_ceiling(&self) -> bool {
        self.mu < MU_CEILING
    }

    /// After a clearly negative prediction (an inaccurate subproblem solve): at least 1e-6, and
    /// growing faster each time.
    pub fn harder(&mut self) {
        self.mu = (self.mu * self.nu).max(1e-6);
        self.nu *= 2.0;
    }

    /// Whether a small prediction may be a product of damping (curvature far below the diagonal
    /// hides weak directions) that an undamped look would uncover.
    pub fn may_hide_descent(&self) -> bool {
        self.mu > 1e-15 && self.undamped_looks < UNDAMPED_LOOKS
    }

    /// Look again with the model all but undamped.
    pub fn undamp(&mut self) {
        self.undamped_looks += 1;
        self.mu = 1e-16;
        self.nu = 2.0;
    }

    /// A new kind of model (kink points as exact cones) gets its own undamped looks.
    pub fn new_model_kind(&mut self) {
        self.undamped_looks = 0;
    }

    /// After an accepted step with gain ratio `rho`. A model that predicts well is trusted fast
    /// (Nielsen's rule would take a factor 3 per step, a crawl along weak directions); once the
    /// models are Newton's (`curved`: a crawl already), a factor 10, so that one good step in a
    /// bent valley does not undo the damping its rejected long steps built up.
    pub fn accepted(&mut self, rho: f64, curved: bool) {
        self.mu *= if rho > 0.9 && !curved {
            MU_FAST
        } else if rho > 0.75 {
            0.1
        } else {
            (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))
        };
        self.mu = self.mu.max(1e-16);
        self.nu = 2.0;
    }

    /// After a rejected step that no secant correction explains.
    pub fn rejected(&mut self) {
        self.mu *= self.nu;
        self.nu *= 2.0;
    }

    /// Whether the quadratic model keeps failing (see [`MU_FAILING`]).
    pub fn failing(&self) -> bool {
        self.mu > MU_FAILING
    }

    /// Whether no step is worth trying any more (see [`MU_CEILING`]).
    pub fn collapsed(&self) -> bool {
        self.mu > MU_CEILING
    }

    /// After a valley jump was taken: its sub-solve ended next to an optimum.
    pub fn after_jump(&mut self) {
        self.mu = self.mu.min(1e-6);
    }
}
