//! `dhcal.cavities/1`, written by `dhcal-table` and read by `dhcal-extract`: the rigid
//! registrations of the board and of the robot base in the Vicon frame (with per-marker
//! residuals), the averaged static markers, and every cavity of the board in the robot base
//! frame with its uncertainty.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::artefact::Provenance;

/// Schema tag of a cavities document.
pub const SCHEMA: &str = "dhcal.cavities/1";

/// A rigid transform `x_to = R x_from + t`, with the fit's residuals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Registration {
    /// Frame the points were given in (`board`, `base`).
    pub from: String,
    /// Frame they were measured in (`vicon`).
    pub to: String,
    /// Row-major rotation matrix.
    pub rotation: [[f64; 3]; 3],
    /// The same rotation as `[roll, pitch, yaw]` (`Rz(yaw) Ry(pitch) Rx(roll)`), deg.
    pub rpy_deg: [f64; 3],
    pub translation_m: [f64; 3],
    /// RMS distance between the registered model markers and the measured ones, m.
    pub rms_residual_m: f64,
    /// Per-marker residual distance, m.
    pub residuals_m: BTreeMap<String, f64>,
}

impl Registration {
    /// Rotation as a matrix.
    pub fn r(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.rotation[i][j])
    }
    /// Translation as a vector.
    pub fn t(&self) -> Vector3<f64> {
        Vector3::from(self.translation_m)
    }
    /// Map a point of `to` back into `from`.
    pub fn inverse_apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r().transpose() * (x - self.t())
    }
}

/// A marker averaged over the recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerMean {
    /// Mean position in the Vicon frame, m.
    pub mean_m: [f64; 3],
    /// RMS distance of the samples from the mean, m.
    pub spread_m: f64,
    /// Frames the marker was seen in.
    pub frames: u64,
}

/// A cavity in the robot base frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaseCavity {
    pub id: String,
    pub position_m: [f64; 3],
    /// 1-sigma isotropic uncertainty, m.
    pub sigma_m: f64,
}

/// The document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cavities {
    pub schema: String,
    /// Frame of the cavity positions: always `base`.
    pub frame: String,
    /// The board's name; absent for a base-only registration (no cavities).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board: Option<String>,
    pub registrations: Vec<Registration>,
    pub markers: BTreeMap<String, MarkerMean>,
    pub cavities: Vec<BaseCavity>,
    pub provenance: Provenance,
}

impl Cavities {
    /// The registration from frame `from`.
    pub fn registration(&self, from: &str) -> Option<&Registration> {
        self.registrations.iter().find(|r| r.from == from)
    }
}
