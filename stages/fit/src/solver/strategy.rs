//! The engine's strategy switches, named: each iteration passes named checkpoints (at its
//! start, at its step's prediction, after a rejection, after the damping grew) where the
//! state may call for a change of strategy — another model, another subproblem, another
//! damping, another trust radius — which `State::switch` makes.

use super::model::CURVED_AFTER;
use super::state::State;
use super::{Subproblem, NEGLIGIBLE};

/// A change of strategy, with the checkpoint that calls for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Strategy {
    /// Start of an iteration past [`CURVED_AFTER`] (a crawl along a curved weak valley): the
    /// models take the residuals' own curvature, Newton's model rather than Gauss–Newton's.
    NewtonModels,
    /// Prediction: the third clearly negative prediction in a row (the quadratic subproblem
    /// solved inaccurately again and again): `Auto` finishes with the exact cone subproblem
    /// where affordable.
    ConeAfterWrongPredictions,
    /// Prediction: a clearly negative one (s = 0 is feasible and better, so the subproblem
    /// solve was inaccurate): damp harder and solve again rather than call this optimal.
    DampHarder,
    /// Prediction: small, but the cone subproblem's trust region cut the step short: widen it
    /// and solve again.
    WidenRegion,
    /// Prediction: small under damping, which hides weak directions (curvature far below the
    /// diagonal): before calling the point optimal, look again with the model all but
    /// undamped.
    Undamp,
    /// Prediction: small at the smooth model's optimum (`Auto`) while a point sits (nearly) at
    /// its kink |r| = 0, where that model is blind: finish with the kink points as exact cones.
    KinksAtOptimum,
    /// Rejection: a smooth step rejected next to a point at its kink, whose 1/|r| curvature
    /// is what misleads the model: from now on treat such points exactly.
    KinksAfterRejection,
    /// Damping: grown past its failing level (many points at their kink, e.g. exact data):
    /// `Auto` finishes with the exact cone subproblem where affordable.
    ConeAfterDamping,
}

impl Strategy {
    /// What the switch does, for the trace.
    fn describe(self) -> &'static str {
        match self {
            Strategy::NewtonModels => "the models take the residuals' own curvature from now on",
            Strategy::ConeAfterWrongPredictions => {
                "three wrong predictions in a row: the cone subproblem from now on"
            }
            Strategy::DampHarder => "a wrong prediction: damp harder",
            Strategy::WidenRegion => "the trust region cut a small step short: widen it",
            Strategy::Undamp => "a small prediction under damping: look again undamped",
            Strategy::KinksAtOptimum => {
                "at the smooth optimum a point sits at its kink: kink points as cones"
            }
            Strategy::KinksAfterRejection => "a rejection next to a kink: kink points as cones",
            Strategy::ConeAfterDamping => "the damping keeps growing: the cone subproblem from now on",
        }
    }

    /// Checkpoint at the start of iteration `it`.
    pub fn at_start(s: &State, it: usize) -> Option<Strategy> {
        (s.jumps && !s.curved && !s.majorize && it > CURVED_AFTER && s.mode != Subproblem::Cone)
            .then_some(Strategy::NewtonModels)
    }

    /// Checkpoint at a step's prediction (`small`: [`State::small`]); every switch here
    /// solves the iteration's subproblem again. Counts negative predictions in a row.
    pub fn at_prediction(s: &mut State, predicted: f64, step_norm: f64, small: bool) -> Option<Strategy> {
        let quadratic = s.mode != Subproblem::Cone;
        let auto = s.settings.subproblem == Subproblem::Auto;
        if quadratic && predicted < -NEGLIGIBLE * s.f.abs() && step_norm > 0.0 {
            s.negative_in_a_row += 1;
            if s.negative_in_a_row >= 3 && auto && s.cone_allowed {
                return Some(Strategy::ConeAfterWrongPredictions);
            }
            if s.damping.below_ceiling() {
                return Some(Strategy::DampHarder);
            }
        } else {
            s.negative_in_a_row = 0;
        }
        // A small predicted decrease only means optimality when the trust region (or heavy
        // damping) did not cut the step short.
        let region_binding = s.mode == Subproblem::Cone && step_norm >= 0.999 * s.radius && s.radius < 1.0;
        if small && region_binding {
            return Some(Strategy::WidenRegion);
        }
        if small && quadratic && s.damping.may_hide_descent() {
            return Some(Strategy::Undamp);
        }
        if small && auto && !s.use_kinks && s.has_kink() {
            return Some(Strategy::KinksAtOptimum);
        }
        None
    }

    /// Checkpoint after a rejected step.
    pub fn after_rejection(s: &State) -> Option<Strategy> {
        (!s.use_kinks && s.settings.subproblem == Subproblem::Auto && s.has_kink())
            .then_some(Strategy::KinksAfterRejection)
    }

    /// Checkpoint after the damping grew at a rejection.
    pub fn after_damping(s: &State) -> Option<Strategy> {
        (s.damping.failing() && s.settings.subproblem == Subproblem::Auto && s.cone_allowed)
            .then_some(Strategy::ConeAfterDamping)
    }
}

impl State<'_> {
    /// Make the switch `strategy` calls for at iteration `it` (`step_norm`: the length of the
    /// step that called for it; the cone subproblem's first trust radius).
    pub fn switch(&mut self, strategy: Strategy, it: usize, step_norm: f64) {
        if self.settings.trace {
            eprintln!("it {it}: {}", strategy.describe());
        }
        match strategy {
            Strategy::NewtonModels => {
                self.curved = true;
                self.model_cache = None;
            }
            Strategy::ConeAfterWrongPredictions => self.switch_to_cone(step_norm.max(1e-3)),
            Strategy::DampHarder => self.damping.harder(),
            Strategy::WidenRegion => self.radius *= 4.0,
            Strategy::Undamp => self.damping.undamp(),
            Strategy::KinksAtOptimum => {
                self.use_kinks = true;
                self.model_cache = None;
                self.damping.new_model_kind();
            }
            Strategy::KinksAfterRejection => {
                self.use_kinks = true;
                self.model_cache = None;
            }
            Strategy::ConeAfterDamping => self.switch_to_cone(step_norm.max(1e-6)),
        }
    }

    /// The cone subproblem from now on, with trust radius `radius`.
    fn switch_to_cone(&mut self, radius: f64) {
        self.mode = Subproblem::Cone;
        self.cone_cache = None;
        self.radius = radius;
    }
}
