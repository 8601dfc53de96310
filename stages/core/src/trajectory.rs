//! The paper's Cartesian trajectory (its Eq. 3): between consecutive waypoints `i` and `i + 1`
//! each axis follows a cubic `s(t) = a0 + a1 τ + a2 τ² + a3 τ³`, `τ = t - t_i`, fixed by the four
//! conditions position and velocity at both ends. With `T = t_{i+1} - t_i` and
//! `Δ = p_{i+1} - p_i` that gives `a0 = p_i`, `a1 = v_i`, `a2 = (3Δ - (2 v_i + v_{i+1}) T) / T²` and
//! `a3 = (-2Δ + (v_i + v_{i+1}) T) / T³`. Position and velocity are continuous at every waypoint;
//! acceleration in general is not. Sampling is on a fixed clock. No I/O.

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

/// Sample `segments` (consecutive, as [`segments`] builds them) at `rate_hz`: times
/// `t_first + k / rate_hz` for `k = 0, 1, ...` up to the last waypoint, plus the last waypoint
/// itself when it does not fall on the clock. Times are computed from `k`, never accumulated.
pub fn sample(segments: &[Cubic], rate_hz: f64) -> Vec<Sample> {
    let (Some(first), Some(last)) = (segments.first(), segments.last()) else {
        return Vec::new();
    };
    let (t_start, t_end) = (first.t0, last.t0 + last.duration);
    let span = (t_end - t_start) * rate_hz;
    let k_max = (span + 1e-9).floor() as usize;
    let mut times: Vec<f64> = (0..=k_max).map(|k| t_start + k as f64 / rate_hz).collect();
    match times.last_mut() {
        Some(t) if (t_end - *t) * rate_hz <= 1e-9 => *t = t_end,
        _ => times.push(t_end),
    }
    let mut seg = 0;
    times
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
        .collect()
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
        let samples = sample(&s, 10.0);
        assert_eq!(samples.len(), 26);
        assert_eq!(samples.last().unwrap().time_s, 3.5);
        assert!((samples.last().unwrap().position.x - 0.4).abs() < 1e-14);
        // At 3 Hz the clock misses 3.5 s (1.0 + 7/3 s is the last tick): 8 ticks + the end.
        let samples = sample(&s, 3.0);
        assert_eq!(samples.len(), 9);
        assert_eq!(samples[7].time_s, 1.0 + 7.0 / 3.0);
        assert_eq!(samples[8].time_s, 3.5);
        // Times must increase.
        assert_eq!(segments(&[wp(0.0, 0.0, 0.0), wp(0.0, 1.0, 0.0)]), Err(1));
    }
}
