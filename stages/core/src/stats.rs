//! Small statistics shared by the stages that judge models on held-out points (dhcal-verify's
//! Table 4, dhcal-crossval's pooled folds): Student's t quantile for confidence intervals, and
//! the summary of a set of distances, and the spread check that tells a unit mistake from a
//! calibration error. Pure maths.

use serde::Serialize;

/// Two-sided 95% quantile of Student's t with `df` degrees of freedom (Cornish–Fisher
/// expansion; exact values for df < 4).
pub fn t975(df: usize) -> f64 {
    match df {
        0 => f64::NAN,
        1 => 12.7062,
        2 => 4.3027,
        3 => 3.1824,
        _ => {
            let z: f64 = 1.959964;
            let d = df as f64;
            z + (z.powi(3) + z) / (4.0 * d)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
                + (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / (384.0 * d.powi(3))
        }
    }
}

/// Summary of distances, in mm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DistanceSummary {
    pub n: usize,
    pub mean_mm: f64,
    /// Half-width of the 95% confidence interval of the mean (Student's t), absent for n < 2.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ci95_mm: Option<f64>,
    pub rms_mm: f64,
    pub median_mm: f64,
    /// 95th percentile (nearest rank).
    pub p95_mm: f64,
    pub max_mm: f64,
}

/// Summarise distances given in metres.
pub fn summarize_m(d: &[f64]) -> DistanceSummary {
    let n = d.len();
    let nf = n.max(1) as f64;
    let mm: Vec<f64> = d.iter().map(|v| v * 1e3).collect();
    let mean = mm.iter().sum::<f64>() / nf;
    let var = if n > 1 {
        mm.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let mut sorted = mm.clone();
    sorted.sort_by(f64::total_cmp);
    let rank = |q: f64| -> f64 {
        if sorted.is_empty() {
            0.0
        } else {
            sorted[((q * n as f64).ceil() as usize).clamp(1, n) - 1]
        }
    };
    let median = if n == 0 {
        0.0
    } else if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    };
    DistanceSummary {
        n,
        mean_mm: mean,
        ci95_mm: (n > 1).then(|| t975(n - 1) * var.sqrt() / nf.sqrt()),
        rms_mm: (mm.iter().map(|v| v * v).sum::<f64>() / nf).sqrt(),
        median_mm: median,
        p95_mm: rank(0.95),
        max_mm: sorted.last().copied().unwrap_or(0.0),
    }
}

/// Root mean square distance of points from their centroid.
pub fn spread(p: &[nalgebra::Vector3<f64>]) -> f64 {
    let n = p.len().max(1) as f64;
    let c = p.iter().sum::<nalgebra::Vector3<f64>>() / n;
    (p.iter().map(|x| (x - c).norm_squared()).sum::<f64>() / n).sqrt()
}

/// Why measured positions cannot be of the robot a model describes, judged by their spread
/// against the model's over the same poses: 30 times more or less is no calibration error, and
/// a factor near 1000 is a unit (millimetres read as metres, or a model's lengths in mm). `None`
/// when the spreads agree, or cannot be judged (fewer than three points, a zero or overflowing
/// spread, which a per-point check names better).
pub fn scale_mismatch(
    model: &[nalgebra::Vector3<f64>],
    measured: &[nalgebra::Vector3<f64>],
) -> Option<String> {
    let (sm, sx) = (spread(model), spread(measured));
    if measured.len() < 3 || sm <= 0.0 || sx <= 0.0 || !sx.is_finite() || !sm.is_finite() {
        return None;
    }
    let ratio = sx / sm;
    if (1.0 / 30.0..=30.0).contains(&ratio) {
        return None;
    }
    let hint = if (300.0..3000.0).contains(&ratio) {
        "the positions look like millimetres: expected metres (position_m)"
    } else if (1.0 / 3000.0..1.0 / 300.0).contains(&ratio) {
        "the positions are a thousand times too small for the model: are the model's lengths \
         (d_m, a_m) in millimetres? expected metres"
    } else {
        "expected positions in metres of the robot the model describes"
    };
    Some(format!(
        "the measured positions spread over {sx:.4} m (RMS about their centroid), the nominal \
         model's over the same poses {sm:.4} m, {ratio:.3e} times as much: {hint}"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_and_a_summary() {
        assert!((t975(10) - 2.2281).abs() < 2e-3);
        assert!((t975(1000) - 1.9623).abs() < 1e-3);
        let s = summarize_m(&[0.001, 0.002, 0.003, 0.004]);
        assert_eq!(s.n, 4);
        assert!((s.mean_mm - 2.5).abs() < 1e-12);
        assert!((s.median_mm - 2.5).abs() < 1e-12);
        assert!((s.rms_mm - 7.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.p95_mm, 4.0);
        assert_eq!(s.max_mm, 4.0);
        let ci = s.ci95_mm.expect("n > 1");
        assert!((ci - 3.1824 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_thousandfold_spread_is_a_unit() {
        use nalgebra::Vector3;
        let m: Vec<Vector3<f64>> = (0..5)
            .map(|i| Vector3::new(0.1 * i as f64, 0.05, (i % 2) as f64 * 0.1))
            .collect();
        let mm: Vec<Vector3<f64>> = m.iter().map(|x| x * 1000.0).collect();
        assert!(scale_mismatch(&m, &m).is_none());
        assert!(scale_mismatch(&m, &mm).expect("refused").contains("millimetres"));
        let small: Vec<Vector3<f64>> = m.iter().map(|x| x / 1000.0).collect();
        assert!(scale_mismatch(&m, &small).expect("refused").contains("lengths"));
    }
}
