//! The report's SVG plots, rendered to strings for inlining into report.html. Not drawn yet:
//! every plot reports itself missing and the page says so.

use dhcal_core::verification::Verification;

/// Why a plot is missing.
pub type PlotError = String;

/// Error bars of every model at every verification point (mm).
pub fn error_bars(_v: &Verification) -> Result<String, PlotError> {
    Err("plots are not drawn yet".into())
}

/// Histogram of per-point residuals after a fit (mm).
pub fn histogram(_residuals_mm: &[f64]) -> Result<String, PlotError> {
    Err("plots are not drawn yet".into())
}
