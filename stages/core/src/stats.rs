//! Small statistics shared by the stages that judge models on held-out points (dhcal-verify's
//! Table 4, dhcal-crossval's pooled folds): Student's t quantile for confidence intervals, and
//! the summary of a set of distances. Pure maths.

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
}
