//! `dhcal.verification/1`, written by `dhcal-verify` and read by `dhcal-report`: per
//! verification point and model the error in mm (mean, 95% confidence half-width, spread and
//! largest over the frames of the dwell), and per model the average and the improvement over the
//! nominal model — the paper's Table 4 as data.

use serde::{Deserialize, Serialize};

use crate::artefact::Provenance;

/// Schema tag of a verification document.
pub const SCHEMA: &str = "dhcal.verification/1";

/// The listed model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelRef {
    pub name: String,
    pub role: String,
    pub file: String,
}

/// One model's error at one point, mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointError {
    pub model: String,
    /// Mean over the frames of the dwell, mm.
    pub mean_mm: f64,
    /// 95% confidence half-width of that mean, mm (null with a single frame).
    pub ci95_mm: Option<f64>,
    pub sd_mm: f64,
    pub max_mm: f64,
    /// Error of the dwell's mean position, mm.
    pub error_of_mean_mm: f64,
}

/// One verification point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointResult {
    pub id: String,
    /// Commanded target, base frame, m (when the observations record it).
    pub target_m: Option<[f64; 3]>,
    /// Measured position (mean), base frame, m.
    pub measured_m: [f64; 3],
    pub frames: usize,
    pub errors: Vec<PointError>,
}

/// One model over all points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSummary {
    pub model: String,
    /// Average of the point means, mm.
    pub average_mm: f64,
    /// Largest point mean, mm.
    pub worst_mm: f64,
    /// `100 (nominal - model) / nominal` of the averages, %.
    pub improvement_percent: f64,
}

/// `dhcal.verification/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    pub schema: String,
    pub models: Vec<ModelRef>,
    pub points: Vec<PointResult>,
    pub summary: Vec<ModelSummary>,
    pub provenance: Provenance,
}
