//! The approach direction of each joint into each dwell (the observations' per-point
//! `approach`): the sign of the joint's last *significant* motion before the dwell's averaged
//! samples, for a backlash model `q_link = q_encoder - s * backlash / 2`.
//!
//! The rule: a joint's motion is significant when it exceeds its threshold
//! `max(NOISE_FACTOR x its encoder noise, MIN_MOTION_RAD)` (`MIN_MOTION_M` for a prismatic
//! joint), the noise being the median over the recording's dwells of the joint's standard
//! deviation within a dwell ([`thresholds`]). The joint's samples, in time order, go through a
//! relay with that hysteresis ([`signs`]): it stays at 0 until the joint has spanned more than
//! the threshold since the recording began, then holds the direction of that motion and flips
//! only when the joint has come back more than the threshold from its farthest point since the
//! last flip. The approach of a dwell is the relay's state at the dwell's last averaged sample:
//! +1 or -1 for the direction of the last excursion larger than the threshold (so the final
//! approach after an overshoot, and the earlier direction kept through any number of dwells
//! the joint stood still in), 0 for a joint that never moved that much. Noise below the
//! threshold, jitter or a creep smaller than it, never flips the sign; motion that adds up to
//! more than it in one direction does.

/// The smallest motion of a revolute joint that is significant, rad: below the gear play of
/// common arms, far above encoder resolution.
pub const MIN_MOTION_RAD: f64 = 2e-3;
/// The smallest motion of a prismatic joint that is significant, m.
pub const MIN_MOTION_M: f64 = 2e-4;
/// A significant motion is also more than this many times the joint's encoder noise (its
/// median standard deviation over a dwell): noise peak to peak stays below the threshold even
/// over millions of samples.
pub const NOISE_FACTOR: f64 = 12.0;

/// Each joint's threshold of significant motion: `max(NOISE_FACTOR x median of spreads[k][j]
/// over the dwells k, minimum[j])`, with `spreads[k]` the standard deviation of every joint
/// over dwell `k` and `minimum[j]` the joint's floor ([`MIN_MOTION_RAD`] or [`MIN_MOTION_M`]).
pub fn thresholds(spreads: &[&[f64]], minimum: &[f64]) -> Vec<f64> {
    minimum
        .iter()
        .enumerate()
        .map(|(j, &floor)| {
            let noise = crate::median(spreads.iter().map(|s| s[j]).filter(|s| s.is_finite()).collect());
            (NOISE_FACTOR * noise).max(floor)
        })
        .collect()
}

/// One joint's relay: 0 until the joint has spanned more than the threshold, then the sign of
/// its last excursion larger than the threshold.
#[derive(Debug, Clone, Copy)]
struct Relay {
    sign: i32,
    /// While 0: the lowest and highest values seen; while +1 the highest since the flip
    /// (`hi`), while -1 the lowest (`lo`).
    lo: f64,
    hi: f64,
}

impl Relay {
    fn new() -> Self {
        Relay {
            sign: 0,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    fn step(&mut self, x: f64, threshold: f64) {
        match self.sign {
            0 => {
                self.lo = self.lo.min(x);
                self.hi = self.hi.max(x);
                if x - self.lo > threshold {
                    (self.sign, self.hi) = (1, x);
                } else if self.hi - x > threshold {
                    (self.sign, self.lo) = (-1, x);
                }
            }
            1 => {
                if x > self.hi {
                    self.hi = x;
                } else if self.hi - x > threshold {
                    (self.sign, self.lo) = (-1, x);
                }
            }
            _ => {
                if x < self.lo {
                    self.lo = x;
                } else if x - self.lo > threshold {
                    (self.sign, self.hi) = (1, x);
                }
            }
        }
    }
}

/// The approach of every joint at each of the sample indices `at` (increasing; a dwell's last
/// averaged sample): `qs` holds `threshold.len()` joint values per sample, flat, in time
/// order. Returns one sign (-1, 0 or +1) per joint for each index of `at`, by the rule of the
/// module doc. A sample that is not a number is skipped.
pub fn signs(qs: &[f64], at: &[usize], threshold: &[f64]) -> Vec<Vec<i32>> {
    let dof = threshold.len();
    assert!(
        dof > 0 && qs.len() % dof == 0,
        "qs must hold one value per joint per sample"
    );
    assert!(at.windows(2).all(|w| w[0] <= w[1]), "at must be increasing");
    let mut relays = vec![Relay::new(); dof];
    let mut out = Vec::with_capacity(at.len());
    let mut next = 0;
    for &i in at {
        for row in qs[next * dof..(i + 1) * dof].chunks(dof) {
            for ((r, &x), &t) in relays.iter_mut().zip(row).zip(threshold) {
                if x.is_finite() {
                    r.step(x, t);
                }
            }
        }
        next = next.max(i + 1);
        out.push(relays.iter().map(|r| r.sign).collect());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 2e-3;

    /// A one-joint log: `hold` samples at each value of `stops`, with `ramp` samples moving
    /// linearly between them, plus deterministic noise of amplitude `noise`. Returns the
    /// samples and the last sample index of each hold.
    fn log(stops: &[f64], hold: usize, ramp: usize, noise: f64) -> (Vec<f64>, Vec<usize>) {
        let mut q = Vec::new();
        let mut ends = Vec::new();
        for (k, &x) in stops.iter().enumerate() {
            if k > 0 {
                let a = stops[k - 1];
                q.extend((1..=ramp).map(|i| a + (x - a) * i as f64 / ramp as f64));
            }
            q.extend(std::iter::repeat_n(x, hold));
            ends.push(q.len() - 1);
        }
        // A fixed pseudo-random sequence in [-noise, noise] (every sample moves).
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for v in &mut q {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *v += noise * (2.0 * (state as f64 / u64::MAX as f64) - 1.0);
        }
        (q, ends)
    }

    fn one(q: &[f64], at: &[usize]) -> Vec<i32> {
        signs(q, at, &[T]).into_iter().map(|s| s[0]).collect()
    }

    #[test]
    fn a_joint_that_moved_up_keeps_plus_through_later_dwells() {
        // Dwell, move +50 mrad, then stand still through three more dwells.
        let (q, ends) = log(&[0.1, 0.15, 0.15, 0.15, 0.15], 100, 30, 2e-5);
        assert_eq!(one(&q, &ends), [0, 1, 1, 1, 1]);
    }

    #[test]
    fn noise_alone_gives_zero() {
        // Noise of +-0.9 mrad (peak to peak 1.8 mrad, under the threshold) over 10 000 samples.
        let (q, ends) = log(&[0.3, 0.3, 0.3], 3000, 500, 0.9e-3);
        assert_eq!(one(&q, &ends), [0, 0, 0]);
    }

    #[test]
    fn a_move_down_after_a_move_up_gives_minus() {
        let (q, ends) = log(&[0.0, 0.04, 0.01, 0.01, 0.03], 100, 30, 1e-5);
        assert_eq!(one(&q, &ends), [0, 1, -1, -1, 1]);
    }

    #[test]
    fn jitter_below_the_threshold_does_not_flip() {
        // Up 30 mrad, then back 1.5 mrad, up 1 mrad, down 1.1 mrad (1.6 mrad under the
        // highest point): all under 2 mrad.
        let (q, ends) = log(&[0.0, 0.03, 0.0285, 0.0295, 0.0284], 100, 20, 5e-5);
        assert_eq!(one(&q, &ends), [0, 1, 1, 1, 1]);
        // A creep of 1.5 mrad per dwell in one direction adds up: significant at the second.
        let (q, ends) = log(&[0.0, 0.03, 0.0285, 0.027], 100, 20, 0.0);
        assert_eq!(one(&q, &ends), [0, 1, 1, -1]);
    }

    #[test]
    fn an_overshoot_gives_the_sign_of_the_final_approach() {
        // Up past the pose by 6 mrad and back down into it; then down past the next and up.
        let (q, ends) = log(&[0.0, 0.036, 0.03, 0.03], 100, 20, 1e-5);
        let mut at = ends.clone();
        at.remove(1); // the overshoot is a turn, not a dwell
        assert_eq!(one(&q, &at), [0, -1, -1]);
        let (q, ends) = log(&[0.1, 0.05, 0.054], 100, 20, 1e-5);
        assert_eq!(one(&q, &[ends[0], ends[2]]), [0, 1]);
        // An overshoot smaller than the threshold keeps the sign of the move.
        let (q, ends) = log(&[0.0, 0.0315, 0.03], 100, 20, 1e-5);
        assert_eq!(one(&q, &[ends[0], ends[2]]), [0, 1]);
    }

    #[test]
    fn joints_are_independent_and_a_repeated_index_repeats_the_signs() {
        // Joint 0 moves up, joint 1 down, joint 2 stands still (noise only).
        let (a, ends) = log(&[0.0, 0.02], 50, 10, 1e-5);
        let (b, _) = log(&[0.5, 0.45], 50, 10, 1e-5);
        let (c, _) = log(&[-0.2, -0.2], 50, 10, 5e-4);
        let qs: Vec<f64> = (0..a.len()).flat_map(|i| [a[i], b[i], c[i]]).collect();
        let s = signs(&qs, &[ends[0], ends[1], ends[1]], &[T, T, T]);
        assert_eq!(s, [vec![0, 0, 0], vec![1, -1, 0], vec![1, -1, 0]]);
    }

    #[test]
    fn thresholds_are_the_noise_times_the_factor_or_the_floor() {
        let d1 = [1e-5, 4e-4, f64::NAN];
        let d2 = [3e-5, 2e-4, 1e-3];
        let d3 = [2e-5, 3e-4, 1e-3];
        let t = thresholds(&[&d1, &d2, &d3], &[MIN_MOTION_RAD, MIN_MOTION_RAD, MIN_MOTION_M]);
        assert_eq!(t[0], MIN_MOTION_RAD);
        assert!((t[1] - NOISE_FACTOR * 3e-4).abs() < 1e-15);
        assert!((t[2] - NOISE_FACTOR * 1e-3).abs() < 1e-15);
        assert_eq!(thresholds(&[], &[MIN_MOTION_RAD]), [MIN_MOTION_RAD]);
    }
}
