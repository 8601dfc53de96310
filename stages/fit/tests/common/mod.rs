//! Helpers the fit's integration tests share: a seeded generator (uniform and Gaussian
//! draws, no dependency) and a link built from human units.

#![allow(dead_code)]

use dhcal_core::robot::{JointKind, Link};

/// A 64-bit linear congruential generator: the same points on every machine.
pub struct Rng(pub u64);

impl Rng {
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / ((1u64 << 53) as f64)
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box-Muller).
    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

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
