//! Dwell detection: the stretches of a signal during which it stands still. Speed is measured
//! between the means of two adjacent windows (so measurement noise averages out instead of
//! being differentiated), a sample is static below a threshold, and a run of static samples
//! that lasts long enough is a dwell. Gaps (missing samples) neither start nor end a dwell.

/// One dwell: sample index range `[first, last]` and its times, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dwell {
    pub first: usize,
    pub last: usize,
    pub t0: f64,
    pub t1: f64,
}

impl Dwell {
    /// Midpoint time, s.
    pub fn mid(&self) -> f64 {
        0.5 * (self.t0 + self.t1)
    }
}

/// Find the dwells of a signal of `dim` components sampled at `times` (s, increasing):
/// `values` holds `dim` numbers per sample, flat, and `present[i]` says whether sample `i` was
/// measured (a gap's values are ignored). `half_window` samples on each side measure the speed;
/// `max_speed` is in value units per second (the largest component counts); a dwell lasts at
/// least `min_s`. Flat arrays keep the memory at two doubles per value.
// Window arithmetic over prefix sums reads best with explicit indices.
#[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
pub fn find(
    times: &[f64],
    values: &[f64],
    present: &[bool],
    dim: usize,
    half_window: usize,
    max_speed: f64,
    min_s: f64,
) -> Vec<Dwell> {
    let n = times.len();
    assert_eq!(values.len(), n * dim, "values must hold dim numbers per sample");
    assert_eq!(present.len(), n, "present must hold one flag per sample");
    // Prefix sums over present samples, per component, and prefix counts.
    let mut sum = vec![0.0; (n + 1) * dim];
    let mut cnt = vec![0usize; n + 1];
    for i in 0..n {
        cnt[i + 1] = cnt[i] + usize::from(present[i]);
        for k in 0..dim {
            let x = if present[i] { values[i * dim + k] } else { 0.0 };
            sum[(i + 1) * dim + k] = sum[i * dim + k] + x;
        }
    }
    let h = half_window.max(1);
    let mut static_ = vec![None::<bool>; n];
    for i in h..n.saturating_sub(h) {
        let (a, b, c) = (i - h, i, i + h);
        let (na, nb) = (cnt[b] - cnt[a], cnt[c] - cnt[b]);
        if na * 2 < h || nb * 2 < h {
            continue; // too many gaps to tell
        }
        let dt = 0.5 * (times[c - 1] + times[b]) - 0.5 * (times[b - 1] + times[a]);
        let mut speed = 0.0f64;
        for k in 0..dim {
            let m1 = (sum[b * dim + k] - sum[a * dim + k]) / na as f64;
            let m2 = (sum[c * dim + k] - sum[b * dim + k]) / nb as f64;
            speed = speed.max((m2 - m1).abs() / dt.max(1e-12));
        }
        static_[i] = Some(speed < max_speed);
    }
    // Unknown samples take the state before them.
    let mut state = false;
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    for i in 0..n {
        if let Some(s) = static_[i] {
            state = s;
        }
        match (state, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                push(&mut out, times, s, i - 1, min_s);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        push(&mut out, times, s, n - 1, min_s);
    }
    out
}

fn push(out: &mut Vec<Dwell>, times: &[f64], first: usize, last: usize, min_s: f64) {
    if times[last] - times[first] >= min_s {
        out.push(Dwell {
            first,
            last,
            t0: times[first],
            t1: times[last],
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_two_dwells() {
        let times: Vec<f64> = (0..600).map(|i| i as f64 * 0.01).collect();
        let values: Vec<f64> = times
            .iter()
            .map(|&t| {
                if t < 2.0 {
                    0.0
                } else if t < 3.0 {
                    t - 2.0
                } else {
                    1.0
                }
            })
            .collect();
        let present = vec![true; times.len()];
        let d = find(&times, &values, &present, 1, 5, 0.05, 1.0);
        assert_eq!(d.len(), 2);
        assert!(d[0].t1 < 2.0 && d[0].t1 > 1.9);
        assert!(d[1].t0 > 3.0 && d[1].t0 < 3.1);
    }
}
