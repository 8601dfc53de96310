//! `dhcal.verification/1`, written by `dhcal-verify` and read by `dhcal-report`: per
//! verification point and model the error in mm (mean, 95% confidence half-width, spread and
//! largest over the frames of the dwell), and per model the average and the improvement over the
//! nominal model — the paper's Table 4 as data. With closed-loop runs (`closed_loop`), per run
//! the ISO 9283 figures (AP and RP per pose, AD and RD per pose pair, AT and RT per trajectory)
//! and the paper's Table 6 (circle fitted to the executed trajectory, centre offset, mean path
//! error, improvement over the run commanded with the nominal model).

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
    /// Closed-loop runs, when the session has them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<Vec<RunResult>>,
    pub provenance: Provenance,
}

/// ISO 9283 pose accuracy and repeatability at one commanded pose of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseResult {
    pub id: String,
    pub commanded_m: [f64; 3],
    /// Barycentre of the attained positions, m.
    pub barycentre_m: [f64; 3],
    pub cycles: usize,
    /// `AP_P = |barycentre - commanded|`, mm.
    pub ap_mm: f64,
    /// `(AP_x, AP_y, AP_z)`, mm.
    pub ap_xyz_mm: [f64; 3],
    /// `RP_l = l̄ + 3 S_l`, mm.
    pub rp_mm: f64,
}

/// ISO 9283 distance accuracy and repeatability between two consecutive poses of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceResult {
    pub from: String,
    pub to: String,
    /// Commanded distance `D_c`, mm.
    pub commanded_mm: f64,
    /// Mean attained distance `D̄`, mm.
    pub mean_mm: f64,
    /// `AD_P = D̄ - D_c`, mm.
    pub ad_mm: f64,
    /// `RD = ±3 S_D` as the half-width `3 S_D`, mm.
    pub rd_mm: f64,
    pub cycles: usize,
}

/// The paper's Table 6 for one trajectory of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CircleResult {
    /// Centre of the circle fitted to the commanded path (the ideal centre), m.
    pub commanded_centre_m: [f64; 3],
    pub commanded_radius_mm: f64,
    /// Least-squares circle of every executed frame: centre (m), radius (mm), plane normal.
    pub centre_m: [f64; 3],
    pub radius_mm: f64,
    pub normal: [f64; 3],
    /// RMS distance of the executed frames from the fitted plane, mm.
    pub rms_out_of_plane_mm: f64,
    /// `|centre - commanded_centre|`, mm.
    pub centre_offset_mm: f64,
    /// Mean over the executed frames of their distance to the ideal circle, mm.
    pub mean_path_error_mm: f64,
    /// 95 % half-width of that mean (1.96 s / sqrt(n), as the paper), mm.
    pub ci95_mm: f64,
    /// Executed frames.
    pub frames: usize,
    /// `100 (nominal - this) / nominal` of the mean path errors against the run commanded with
    /// the nominal model, %; null for that run, or when the session has none.
    pub improvement_percent: Option<f64>,
}

/// Data of the trajectory plots (the paper's Figs. 6, 7, 10): the commanded path and the first
/// traverse, thinned to at most a few hundred points each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathPlot {
    pub commanded_m: Vec<[f64; 3]>,
    /// Time since the traverse started, s.
    pub time_s: Vec<f64>,
    pub executed_m: Vec<[f64; 3]>,
    /// Distance of each executed point to the commanded path (polyline), mm.
    pub error_mm: Vec<f64>,
}

/// ISO 9283 path figures and Table 6 for one trajectory of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathResult {
    pub id: String,
    pub cycles: usize,
    /// Commanded points at which the normal planes of ISO 9283 §8 are set up.
    pub points: usize,
    /// `AT_P = max_i |barycentre_i - commanded_i|`, mm.
    pub at_mm: f64,
    /// `RT_P = max_i (l̄_i + 3 S_li)`, mm.
    pub rt_mm: f64,
    /// Table 6, when the commanded path is a circle (its fit leaves under 1 mm RMS).
    pub circle: Option<CircleResult>,
    pub plot: PathPlot,
}

/// One run over its poses and paths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Mean of `AP_P` over the poses, mm.
    pub mean_ap_mm: Option<f64>,
    /// Largest `RP_l`, mm.
    pub max_rp_mm: Option<f64>,
    /// Largest `|AD_P|`, mm.
    pub max_abs_ad_mm: Option<f64>,
    /// Largest `AT_P` and `RT_P` over the trajectories, mm.
    pub max_at_mm: Option<f64>,
    pub max_rt_mm: Option<f64>,
    /// `100 (nominal - this) / nominal` of `mean_ap_mm` against the nominal-commanded run, %.
    pub ap_improvement_percent: Option<f64>,
}

/// One closed-loop run judged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub run: String,
    /// The commanding model.
    pub model: String,
    pub file: String,
    pub poses: Vec<PoseResult>,
    pub distances: Vec<DistanceResult>,
    pub paths: Vec<PathResult>,
    pub summary: RunSummary,
}
