//! `dhcal.run/1`, one closed-loop run as executed and recorded: written by `dhcal-extract --run`
//! from the run's recordings and the setpoints it executed, read by `dhcal-verify`. It holds,
//! in the robot base frame and in metres, the attained position of every visit to a point
//! target (the end-effector marker averaged over the dwell, one entry per cycle) and, per
//! trajectory, the commanded path and the marker's track during each cycle. Serde types only.

use serde::{Deserialize, Serialize};

use crate::artefact::Provenance;

/// Schema tag of a run document.
pub const RUN_SCHEMA: &str = "dhcal.run/1";

/// One visit to a point target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseVisit {
    /// The point target's id (`dhcal.targets/1`).
    pub id: String,
    /// Cycle, from 1.
    pub cycle: usize,
    /// Commanded position, base frame, m.
    pub commanded_m: [f64; 3],
    /// Attained position: the end-effector marker averaged over the trimmed dwell, base frame, m.
    pub attained_m: [f64; 3],
    /// Marker frames averaged.
    pub frames: usize,
    /// Mean encoder joint values during the dwell, rad.
    pub joints_rad: Vec<f64>,
    /// Dwell start and end on the encoder clock, s.
    pub dwell_s: [f64; 2],
}

/// One execution of a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Traverse {
    /// Cycle, from 1.
    pub cycle: usize,
    /// When the traverse started (end of the dwell before it), encoder clock, s.
    pub start_s: f64,
    /// Time of each marker frame since `start_s`, s.
    pub time_s: Vec<f64>,
    /// The end-effector marker during the traverse (frames where it was seen), base frame, m.
    pub executed_m: Vec<[f64; 3]>,
}

/// A trajectory: what was commanded and every traverse of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathRun {
    /// The trajectory's id (`dhcal.targets/1`).
    pub id: String,
    /// Commanded sample times (from the setpoints), s.
    pub commanded_time_s: Vec<f64>,
    /// Commanded tool-point path (the setpoints' targets), base frame, m.
    pub commanded_m: Vec<[f64; 3]>,
    pub traverses: Vec<Traverse>,
}

/// `dhcal.run/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunDoc {
    pub schema: String,
    /// The run's name in the session.
    pub run: String,
    /// The model that commanded it (`nominal`, a fit's name, or the run's label).
    pub model: String,
    /// Point visits in visiting order.
    pub poses: Vec<PoseVisit>,
    pub paths: Vec<PathRun>,
    pub provenance: Provenance,
}

/// Whether a path that starts at `first` and ends at `last` is closed (ends within 0.1 mm of
/// its start): a closed trajectory is run again without moving back to its start.
pub fn is_closed(first: &[f64; 3], last: &[f64; 3]) -> bool {
    let d: f64 = first.iter().zip(last).map(|(a, b)| (a - b).powi(2)).sum();
    d.sqrt() < 1e-4
}
