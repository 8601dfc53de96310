//! One seeded generator for the tests: the 64-bit LCG (Knuth's MMIX constants) the fit and core
//! tests used, so a failure replays on every machine without a dependency. Uniform draws in
//! (0, 1) (cell centres, never 0: safe under `ln`) or [0, 1), ranges and Box-Muller normals.

/// A 64-bit linear congruential generator; the state is the seed.
#[derive(Debug, Clone)]
pub struct Rng(pub u64);

impl Rng {
    /// The next 64-bit state.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0
    }

    /// Uniform in (0, 1): the centre of one of 2^53 cells.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / ((1u64 << 53) as f64)
    }

    /// Uniform in [0, 1): a multiple of 2^-53.
    pub fn unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64) / ((1u64 << 53) as f64)
    }

    /// Uniform in (lo, hi), from [`Rng::uniform`].
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform in [lo, hi), from [`Rng::unit`].
    pub fn unit_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Standard normal (Box-Muller on two [`Rng::uniform`] draws).
    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_replay_and_stay_in_their_intervals() {
        let (mut a, mut b) = (Rng(7), Rng(7));
        for _ in 0..1000 {
            let u = a.uniform();
            assert_eq!(u, b.uniform());
            assert!(u > 0.0 && u < 1.0);
            let w = a.unit();
            assert_eq!(w, b.unit());
            assert!((0.0..1.0).contains(&w));
            assert!(a.gauss().is_finite());
            b.gauss();
        }
    }
}
