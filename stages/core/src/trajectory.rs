//! The paper's Cartesian trajectory (its Eq. 3): between consecutive waypoints `i` and `i + 1`
//! each axis follows a cubic `s(t) = a0 + a1 τ + a2 τ² + a3 τ³`, `τ = t - t_i`, fixed by the four
//! conditions position and velocity at both ends. With `T = t_{i+1} - t_i` and
//! `Δ = p_{i+1} - p_i` that gives `a0 = p_i`, `a1 = v_i`, `a2 = (3Δ - (2 v_i + v_{i+1}) T) / T²` and
//! `a3 = (-2Δ + (v_i + v_{i+1}) T) / T³`. Position and velocity are continuous at every waypoint;
//! acceleration in general is not. Sampling is on a fixed clock, at most [`MAX_SAMPLES`] samples
//! (a longer or faster trajectory is refused before anything is allocated). No I/O.

use nalgebra::Vector3;

/// A waypoint: where the tool point is, how fast it moves there, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Time, s.
    pub time_s: f64,
    /// Position, m.
    pub position: Vector3<f64>,
    /// Velocity, m/s.
    pub velocity: Vector3<f64>,
}

/// One cubic segment, `s(t) = a[0] + a[1] τ + a[2] τ² + a[3] τ³` for `τ = t - t0 ∈ [0, duration]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cubic {
    pub t0: f64,
    pub duration: f64,
    pub a: [Vector3<f64>; 4],
}

impl Cubic {
    /// The segment from `w0` to `w1` (requires `w1.time_s > w0.time_s`).
    pub fn between(w0: &Waypoint, w1: &Waypoint) -> Self {
        let t = w1.time_s - w0.time_s;
        let delta = w1.position - w0.position;
        Cubic {
            t0: w0.time_s,
            duration: t,
            a: [
                w0.position,
                w0.velocity,
                (delta * 3.0 - (w0.velocity * 2.0 + w1.velocity) * t) / (t * t),
                (delta * -2.0 + (w0.velocity + w1.velocity) * t) / (t * t * t),
            ],
        }
    }

    /// Position and velocity at absolute time `t`.
    pub fn eval(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let tau = t - self.t0;
        let [a0, a1, a2, a3] = self.a;
        (
            a0 + (a1 + (a2 + a3 * tau) * tau) * tau,
            a1 + (a2 * 2.0 + a3 * (3.0 * tau)) * tau,
        )
    }
}

/// The trajectory through `waypoints`: one [`Cubic`] per consecutive pair. Times must increase
/// strictly; the error names the first waypoint that breaks this.
pub fn segments(waypoints: &[Waypoint]) -> Result<Vec<Cubic>, usize> {
    if let Some(i) = waypoints
        .windows(2)
        .position(|w| w[1].time_s.partial_cmp(&w[0].time_s) != Some(std::cmp::Ordering::Greater))
    {
        return Err(i + 1);
    }
    Ok(waypoints
        .windows(2)
        .map(|w| Cubic::between(&w[0], &w[1]))
        .collect())
}

/// A sample of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub time_s: f64,
    /// Position, m.
    pub position: Vector3<f64>,
    /// Velocity, m/s.
    pub velocity: Vector3<f64>,
}

/// The most samples [`sample`] makes of one trajectory, and what `dhcal-compensate` allows over
/// all the trajectories of one targets file: one million, e.g. 16.7 min at 1 kHz or 2.8 h at
/// 100 Hz. Every sample becomes a setpoint held in memory and written out (about 370 bytes of
/// JSON and as much memory with the nominal command and encoder counts, and an IK solve of a
/// few microseconds), so the limit keeps one run within about 0.4 GB of memory and output and
/// seconds of work; a longer programme is split into several targets files.
pub const MAX_SAMPLES: usize = 1_000_000;

/// A trajectory that would need more than [`MAX_SAMPLES`] samples at the rate asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TooManySamples {
    /// Time from the first to the last waypoint, s.
    pub duration_s: f64,
    /// The sampling rate, Hz.
    pub rate_hz: f64,
    /// Samples that would be needed (see [`sample_count`]; may be infinite, or NaN for a rate
    /// or duration that is not a number).
    pub samples: f64,
    /// [`MAX_SAMPLES`].
    pub limit: usize,
}

impl std::fmt::Display for TooManySamples {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "a trajectory of {} s sampled at {} Hz needs {:.0} samples, above the limit of {} samples",
            self.duration_s, self.rate_hz, self.samples, self.limit
        )
    }
}

/// How many samples [`sample`] makes of `segments` at `rate_hz`, as a float so that an absurd
/// duration or rate gives a huge (or infinite) count instead of wrapping: the ticks
/// `0..=floor(duration · rate)` plus the last waypoint when it does not fall on the clock.
/// 0 for no segments; NaN when `rate_hz` is not a positive number.
pub fn sample_count(segments: &[Cubic], rate_hz: f64) -> f64 {
    match clock(segments, rate_hz) {
        Some(c) => c.count,
        None if segments.is_empty() => 0.0,
        None => f64::NAN,
    }
}

/// The sampling clock of `segments` at `rate_hz`: first and last time, the last tick and the
/// sample count ([`sample`]'s arithmetic, in one place). `None` without segments or with a rate
/// that is not a positive number.
struct Clock {
    t_start: f64,
    t_end: f64,
    /// The last tick `k` with `t_start + k / rate_hz` not after `t_end` (within 1e-9 ticks).
    k_max: f64,
    /// Whether the last tick is the last waypoint (else that is one more sample).
    ends_on_tick: bool,
    count: f64,
}

fn clock(segments: &[Cubic], rate_hz: f64) -> Option<Clock> {
    let (first, last) = (segments.first()?, segments.last()?);
    if rate_hz.is_nan() || rate_hz <= 0.0 {
        return None;
    }
    let (t_start, t_end) = (first.t0, last.t0 + last.duration);
    let span = (t_end - t_start) * rate_hz;
    // (A NaN span stays NaN: `max` would turn it into 0.)
    let k_max = if span.is_nan() {
        span
    } else {
        (span + 1e-9).floor().max(0.0)
    };
    // Far beyond the limit (or infinite) the end does not matter to the count.
    let ends_on_tick = k_max >= MAX_SAMPLES as f64 || (t_end - (t_start + k_max / rate_hz)) * rate_hz <= 1e-9;
    let count = k_max + if ends_on_tick { 1.0 } else { 2.0 };
    Some(Clock {
        t_start,
        t_end,
        k_max,
        ends_on_tick,
        count,
    })
}

/// Sample `segments` (consecutive, as [`segments`] builds them) at `rate_hz`: times
/// `t_first + k / rate_hz` for `k = 0, 1, ...` up to the last waypoint, plus the last waypoint
/// itself when it does not fall on the clock. Times are computed from `k`, never accumulated.
/// More than [`MAX_SAMPLES`] samples (see [`sample_count`]) are refused before any is made.
pub fn sample(segments: &[Cubic], rate_hz: f64) -> Result<Vec<Sample>, TooManySamples> {
    if segments.is_empty() {
        return Ok(Vec::new());
    }
    let too_many = |count: f64| TooManySamples {
        duration_s: segments[segments.len() - 1].t0 + segments[segments.len() - 1].duration - segments[0].t0,
        rate_hz,
        samples: count,
        limit: MAX_SAMPLES,
    };
    let Some(c) = clock(segments, rate_hz) else {
        return Err(too_many(f64::NAN));
    };
    if c.count.is_nan() || c.count > MAX_SAMPLES as f64 {
        return Err(too_many(c.count));
    }
    let mut times: Vec<f64> = Vec::with_capacity(c.count as usize);
    times.extend((0..=c.k_max as usize).map(|k| c.t_start + k as f64 / rate_hz));
    if c.ends_on_tick {
        *times.last_mut().expect("k = 0 is always a tick") = c.t_end;
    } else {
        times.push(c.t_end);
    }
    let mut seg = 0;
    Ok(times
        .into_iter()
        .map(|t| {
            while seg + 1 < segments.len() && t >= segments[seg + 1].t0 {
                seg += 1;
            }
            let (position, velocity) = segments[seg].eval(t);
            Sample {
                time_s: t,
                position,
                velocity,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(t: f64, x: f64, v: f64) -> Waypoint {
        Waypoint {
            time_s: t,
            position: Vector3::new(x, 0.0, 0.0),
            velocity: Vector3::new(v, 0.0, 0.0),
        }
    }

    #[test]
    fn rest_to_rest_cubic() {
        // p0 = 0, p1 = 1, v0 = v1 = 0, T = 1: a2 = 3, a3 = -2, so s(t) = 3t² - 2t³:
        // s(0.25) = 0.1875 - 0.03125 = 0.15625, s(0.5) = 0.5, s'(0.5) = 6·0.5 - 6·0.25 = 1.5.
        let s = segments(&[wp(0.0, 0.0, 0.0), wp(1.0, 1.0, 0.0)]).unwrap();
        assert_eq!(s[0].a[2].x, 3.0);
        assert_eq!(s[0].a[3].x, -2.0);
        assert!((s[0].eval(0.25).0.x - 0.15625).abs() < 1e-15);
        let (p, v) = s[0].eval(0.5);
        assert!((p.x - 0.5).abs() < 1e-15 && (v.x - 1.5).abs() < 1e-15);
    }

    #[test]
    fn end_conditions_and_sampling() {
        // Two segments with non-zero velocities: each meets its end positions and velocities.
        let w = [wp(1.0, 0.0, 0.2), wp(3.0, 0.5, -0.1), wp(3.5, 0.4, 0.0)];
        let s = segments(&w).unwrap();
        for (k, c) in s.iter().enumerate() {
            let (p0, v0) = c.eval(w[k].time_s);
            let (p1, v1) = c.eval(w[k + 1].time_s);
            assert!((p0 - w[k].position).norm() < 1e-14 && (v0 - w[k].velocity).norm() < 1e-14);
            assert!((p1 - w[k + 1].position).norm() < 1e-14 && (v1 - w[k + 1].velocity).norm() < 1e-14);
        }
        // 2.5 s at 10 Hz: 26 samples from 1.0 to 3.5 s, ending exactly on the last waypoint.
        let samples = sample(&s, 10.0).unwrap();
        assert_eq!(sample_count(&s, 10.0), 26.0);
        assert_eq!(samples.len(), 26);
        assert_eq!(samples.last().unwrap().time_s, 3.5);
        assert!((samples.last().unwrap().position.x - 0.4).abs() < 1e-14);
        // At 3 Hz the clock misses 3.5 s (1.0 + 7/3 s is the last tick): 8 ticks + the end.
        let samples = sample(&s, 3.0).unwrap();
        assert_eq!(sample_count(&s, 3.0), 9.0);
        assert_eq!(samples.len(), 9);
        assert_eq!(samples[7].time_s, 1.0 + 7.0 / 3.0);
        assert_eq!(samples[8].time_s, 3.5);
        // Times must increase.
        assert_eq!(segments(&[wp(0.0, 0.0, 0.0), wp(0.0, 1.0, 0.0)]), Err(1));
    }

    #[test]
    fn sample_count_is_capped_before_anything_is_allocated() {
        // The audit's case: waypoints at 0 s and 1e9 s at 100 Hz would be 1e11 + 1 samples
        // (800 GB of times alone); refused with the numbers, nothing allocated.
        let long = segments(&[wp(0.0, 0.0, 0.0), wp(1e9, 1.0, 0.0)]).unwrap();
        assert_eq!(sample_count(&long, 100.0), 1e11 + 1.0);
        let e = sample(&long, 100.0).unwrap_err();
        assert_eq!(
            e,
            TooManySamples {
                duration_s: 1e9,
                rate_hz: 100.0,
                samples: 1e11 + 1.0,
                limit: MAX_SAMPLES,
            }
        );
        let msg = e.to_string();
        assert!(msg.contains("1000000000 s") && msg.contains("100 Hz"), "{msg}");
        assert!(
            msg.contains("100000000001 samples") && msg.contains("limit of 1000000"),
            "{msg}"
        );
        // An infinite count (a rate that overflows the tick count) and a rate that is not a
        // positive number are refused too.
        let short = segments(&[wp(0.0, 0.0, 0.0), wp(10.0, 1.0, 0.0)]).unwrap();
        assert_eq!(sample_count(&short, 1e308), f64::INFINITY);
        assert!(sample(&short, 1e308).is_err());
        assert!(sample_count(&short, f64::NAN).is_nan());
        assert!(sample(&short, f64::NAN).is_err());
        assert!(sample(&short, 0.0).is_err());
        assert!(sample(&short, -1.0).is_err());
        assert_eq!(sample_count(&[], 100.0), 0.0);
        assert_eq!(sample(&[], 100.0), Ok(Vec::new()));
        // The limit itself is allowed, one more sample is not: (limit - 1) / 1000 s at 1 kHz
        // ends on a tick (`limit` samples); add half a tick and the end is one sample more.
        let at = (MAX_SAMPLES - 1) as f64 / 1000.0;
        let edge = segments(&[wp(0.0, 0.0, 0.0), wp(at, 1.0, 0.0)]).unwrap();
        assert_eq!(sample_count(&edge, 1000.0), MAX_SAMPLES as f64);
        let all = sample(&edge, 1000.0).unwrap();
        assert_eq!(all.len(), MAX_SAMPLES);
        assert_eq!(all.last().unwrap().time_s, at);
        let over = segments(&[wp(0.0, 0.0, 0.0), wp(at + 0.0005, 1.0, 0.0)]).unwrap();
        assert_eq!(sample_count(&over, 1000.0), MAX_SAMPLES as f64 + 1.0);
        assert_eq!(
            sample(&over, 1000.0).unwrap_err().samples,
            MAX_SAMPLES as f64 + 1.0
        );
    }
}
