//! Dwell detection: the stretches of a signal during which it stands still. Speed is measured
//! between the means of two adjacent windows (so measurement noise averages out instead of
//! being differentiated), a sample is static below a threshold, and a run of static samples
//! that lasts long enough is a dwell. Gaps (missing samples) neither start nor end a dwell.
//!
//! A dwell also says whether it touches an end of the recording (the signal was already still
//! when the recording began, or still when it stopped): a real arm rests before and after its
//! visits, and [`match_count`] drops such edge dwells when that, and only that, makes the count
//! of dwells the count of visits.

/// One dwell: sample index range `[first, last]` and its times, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dwell {
    pub first: usize,
    pub last: usize,
    pub t0: f64,
    pub t1: f64,
    /// No sample before the dwell was seen moving: the recording starts at rest (the first
    /// samples, whose speed cannot be measured, are part of the same stillness).
    pub at_start: bool,
    /// The dwell lasts to the last sample: the recording ends at rest.
    pub at_end: bool,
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
    // The current run of static samples: its first index and whether nothing moved before it.
    let mut start: Option<(usize, bool)> = None;
    let mut moved = false;
    for i in 0..n {
        if let Some(s) = static_[i] {
            state = s;
            moved |= !s;
        }
        match (state, start) {
            (true, None) => start = Some((i, !moved)),
            (false, Some((s, at_start))) => {
                push(&mut out, times, (s, i - 1), (at_start, false), min_s);
                start = None;
            }
            _ => {}
        }
    }
    if let Some((s, at_start)) = start {
        push(&mut out, times, (s, n - 1), (at_start, true), min_s);
    }
    out
}

fn push(out: &mut Vec<Dwell>, times: &[f64], (first, last): (usize, usize), edges: (bool, bool), min_s: f64) {
    if times[last] - times[first] >= min_s {
        out.push(Dwell {
            first,
            last,
            t0: times[first],
            t1: times[last],
            at_start: edges.0,
            at_end: edges.1,
        });
    }
}

/// How a recording's dwells meet the number of visits it should make.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Count {
    /// These dwells are the visits; `dropped_first` / `dropped_last` say whether a dwell at the
    /// recording's start / end was dropped as the rest before / after them.
    Match {
        keep: std::ops::Range<usize>,
        dropped_first: bool,
        dropped_last: bool,
    },
    /// One dwell too many, and both the first and the last touch an end of the recording:
    /// either may be the rest, so which one is not a visit cannot be told.
    Ambiguous,
    /// The counts differ, and dropping edge dwells does not make them agree.
    Mismatch,
}

/// Match `dwells` to `expected` visits. A dwell touching the recording's first or last sample
/// is not a visit when there are more dwells than visits: the first and/or the last is dropped
/// when that makes the counts equal. An interior dwell is never dropped.
pub fn match_count(dwells: &[Dwell], expected: usize) -> Count {
    let n = dwells.len();
    let matched = |keep: std::ops::Range<usize>| Count::Match {
        dropped_first: keep.start > 0,
        dropped_last: keep.end < n,
        keep,
    };
    if n == expected {
        return matched(0..n);
    }
    let (Some(first), Some(last)) = (dwells.first(), dwells.last()) else {
        return Count::Mismatch;
    };
    if n == 1 && expected == 0 && (first.at_start || last.at_end) {
        return matched(0..0);
    }
    match (n.checked_sub(expected), first.at_start, last.at_end) {
        (Some(2), true, true) => matched(1..n - 1),
        (Some(1), true, false) => matched(1..n),
        (Some(1), false, true) => matched(0..n - 1),
        (Some(1), true, true) => Count::Ambiguous,
        _ => Count::Mismatch,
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
        // The signal is still from its first sample and to its last.
        assert!(d[0].at_start && !d[0].at_end);
        assert!(!d[1].at_start && d[1].at_end);
    }

    /// Still for 1 s at each of `stops` (values), moving 0.5 s between them; `lead` / `tail`
    /// add rest at the first / last value before / after.
    fn stops(stops: &[f64], lead: bool, tail: bool) -> Vec<Dwell> {
        let mut v = Vec::new();
        let rate = 100.0;
        let hold = |v: &mut Vec<f64>, x: f64, s: f64| v.extend(std::iter::repeat_n(x, (s * rate) as usize));
        if !lead {
            // Arrive at the first stop moving.
            for i in 0..50 {
                v.push(stops[0] - 0.5 + i as f64 / 100.0);
            }
        }
        for (k, &x) in stops.iter().enumerate() {
            hold(&mut v, x, if k == 0 && lead { 3.0 } else { 1.5 });
            if let Some(&y) = stops.get(k + 1) {
                for i in 0..50 {
                    v.push(x + (y - x) * i as f64 / 50.0);
                }
            }
        }
        let last = stops[stops.len() - 1];
        if !tail {
            for i in 1..=50 {
                v.push(last + i as f64 / 100.0);
            }
        } else {
            hold(&mut v, last, 1.5);
        }
        let times: Vec<f64> = (0..v.len()).map(|i| i as f64 / rate).collect();
        find(&times, &v, &vec![true; v.len()], 1, 5, 0.05, 1.0)
    }

    #[test]
    fn edge_flags_follow_the_recording_ends() {
        let d = stops(&[0.0, 1.0, 2.0], false, false);
        assert_eq!(d.len(), 3);
        assert!(d.iter().all(|d| !d.at_start && !d.at_end), "{d:?}");
        let d = stops(&[0.0, 1.0, 2.0], true, true);
        assert_eq!(d.len(), 3);
        assert!(d[0].at_start && !d[0].at_end && !d[1].at_start && !d[1].at_end);
        assert!(!d[2].at_start && d[2].at_end);
    }

    #[test]
    fn edge_dwells_are_dropped_only_when_that_makes_the_count() {
        // Rest, three visits, rest.
        let d = stops(&[0.0, 1.0, 2.0, 3.0, 4.0], true, true);
        assert_eq!(d.len(), 5);
        let m = |keep, f, l| Count::Match {
            keep,
            dropped_first: f,
            dropped_last: l,
        };
        assert_eq!(match_count(&d, 3), m(1..4, true, true));
        assert_eq!(match_count(&d, 5), m(0..5, false, false));
        // Rest at one end only: that end's dwell goes.
        assert_eq!(match_count(&d[..4], 3), m(1..4, true, false));
        assert_eq!(match_count(&d[1..], 3), m(0..3, false, true));
        // Rest at the start, and the recording stopped during the last visit: either end may be
        // the extra one.
        let mut stopped = d[..4].to_vec();
        stopped[3].at_end = true;
        assert_eq!(match_count(&stopped, 3), Count::Ambiguous);
        // An interior dwell is never dropped: one extra in the middle stays an error.
        assert_eq!(match_count(&d, 2), Count::Mismatch);
        assert_eq!(match_count(&d[1..4], 2), Count::Mismatch);
        assert_eq!(match_count(&d, 4), Count::Ambiguous);
        assert_eq!(match_count(&d, 6), Count::Mismatch);
        assert_eq!(match_count(&[], 1), Count::Mismatch);
    }
}
