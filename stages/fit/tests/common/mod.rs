//! Helpers the fit's integration tests share: a link built from human units and the solver
//! status assertion every fit test makes (the seeded generator is the test kit's,
//! `dhcal_testkit::Rng`).

#![allow(dead_code)]

use dhcal_core::robot::{JointKind, Link};
use dhcal_fit::{Fit, Status};

/// A link from d (m), theta (deg), a (m), alpha (deg).
pub fn link(name: &str, joint: JointKind, d: f64, th_deg: f64, a: f64, al_deg: f64) -> Link {
    Link {
        name: name.into(),
        joint,
        d,
        theta: th_deg.to_radians(),
        a,
        alpha: al_deg.to_radians(),
        limits: None,
        mass: None,
        com: None,
        backlash: None,
        compliance: None,
        extra: Default::default(),
    }
}

/// The fit ended at a KKT point (`Status::Converged`); `what` names the case in the message,
/// with the solver's own.
#[track_caller]
pub fn assert_converged(f: &Fit, what: &str) {
    assert_eq!(
        f.status,
        Status::Converged,
        "{what}: {} after {} iterations",
        f.report.message,
        f.report.iterations.len()
    );
}
