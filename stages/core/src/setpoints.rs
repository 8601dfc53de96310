//! The two documents of compensation: `dhcal.targets/1`, what the user wants the tool point to
//! do (static points, and trajectories given by waypoints with velocities), and
//! `dhcal.setpoints/1`, the joint commands `dhcal-compensate` found for them with the calibrated
//! model (radians, and encoder counts when the scales are known). Serde types only, plus the
//! checks a reader needs; the solving lives in the compensate stage.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::artefact::Provenance;
use crate::error::{Error, Result};
use crate::trajectory::Waypoint;

/// Schema tag of a targets document.
pub const TARGETS_SCHEMA: &str = "dhcal.targets/1";
/// Schema tag of a setpoints document.
pub const SETPOINTS_SCHEMA: &str = "dhcal.setpoints/1";

/// A static target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointTarget {
    pub id: String,
    /// Wanted tool-point position in the base (measurement) frame, m.
    pub position_m: [f64; 3],
    /// Joint values to start the search from and to prefer among several solutions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_joints_rad: Option<Vec<f64>>,
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// A waypoint of a trajectory as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WaypointDoc {
    /// When the tool point passes the waypoint, s (>= 0).
    pub time_s: f64,
    /// Position in the base frame, m.
    pub position_m: [f64; 3],
    /// Velocity there, m/s; at rest when absent.
    #[serde(default)]
    pub velocity_m_s: [f64; 3],
}

impl WaypointDoc {
    /// The maths form.
    pub fn to_waypoint(&self) -> Waypoint {
        Waypoint {
            time_s: self.time_s,
            position: self.position_m.into(),
            velocity: self.velocity_m_s.into(),
        }
    }
}

/// A trajectory: the paper's Eq. 3 cubic through its waypoints, sampled on a clock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryTarget {
    pub id: String,
    pub waypoints: Vec<WaypointDoc>,
    /// Joint values to start the first sample from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_joints_rad: Option<Vec<f64>>,
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// The `dhcal.targets/1` document. Positions are in the robot's base (measurement) frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetsDoc {
    pub schema: String,
    #[serde(default)]
    pub points: Vec<PointTarget>,
    #[serde(default)]
    pub trajectories: Vec<TrajectoryTarget>,
    /// Configuration to prefer among several IK solutions (default: zero, or mid-limits).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_joints_rad: Option<Vec<f64>>,
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

fn check_finite(file: &str, field: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(Error::input(
            file,
            format!("field {field}[{k}]"),
            "expected a finite number",
        )),
        None => Ok(()),
    }
}

fn check_joints(file: &str, field: &str, q: &Option<Vec<f64>>, dof: usize) -> Result<()> {
    if let Some(q) = q {
        if q.len() != dof {
            return Err(Error::input(
                file,
                format!("field {field}"),
                format!(
                    "expected {dof} joint values (one per movable link), got {}",
                    q.len()
                ),
            ));
        }
        check_finite(file, field, q)?;
    }
    Ok(())
}

impl TargetsDoc {
    /// Check ids (non-empty, unique across points and trajectories), numbers, joint vector
    /// lengths (`dof`), and that every trajectory has two or more waypoints at increasing times.
    pub fn validate(&self, file: &str, dof: usize) -> Result<()> {
        if self.points.is_empty() && self.trajectories.is_empty() {
            return Err(Error::input(
                file,
                "field points",
                "expected at least one point or trajectory",
            ));
        }
        check_joints(file, "reference_joints_rad", &self.reference_joints_rad, dof)?;
        let mut ids = BTreeSet::new();
        let mut unique = |id: &str, field: String| -> Result<()> {
            if id.is_empty() {
                return Err(Error::input(file, field, "expected a non-empty id"));
            }
            if !ids.insert(id.to_string()) {
                return Err(Error::input(file, field, format!("id {id:?} is used twice")));
            }
            Ok(())
        };
        for (i, p) in self.points.iter().enumerate() {
            unique(&p.id, format!("field points[{i}].id"))?;
            check_finite(file, &format!("points[{i}].position_m"), &p.position_m)?;
            check_joints(
                file,
                &format!("points[{i}].seed_joints_rad"),
                &p.seed_joints_rad,
                dof,
            )?;
        }
        for (i, t) in self.trajectories.iter().enumerate() {
            unique(&t.id, format!("field trajectories[{i}].id"))?;
            check_joints(
                file,
                &format!("trajectories[{i}].seed_joints_rad"),
                &t.seed_joints_rad,
                dof,
            )?;
            if t.waypoints.len() < 2 {
                return Err(Error::input(
                    file,
                    format!("field trajectories[{i}].waypoints"),
                    format!("expected at least two waypoints, got {}", t.waypoints.len()),
                ));
            }
            for (k, w) in t.waypoints.iter().enumerate() {
                let at = format!("trajectories[{i}].waypoints[{k}]");
                check_finite(file, &format!("{at}.time_s"), &[w.time_s])?;
                if w.time_s < 0.0 {
                    return Err(Error::input(
                        file,
                        format!("field {at}.time_s"),
                        format!("expected a time >= 0 s, got {}", w.time_s),
                    ));
                }
                check_finite(file, &format!("{at}.position_m"), &w.position_m)?;
                check_finite(file, &format!("{at}.velocity_m_s"), &w.velocity_m_s)?;
                if k > 0 && w.time_s <= t.waypoints[k - 1].time_s {
                    return Err(Error::input(
                        file,
                        format!("field {at}.time_s"),
                        format!(
                            "waypoint times must increase: {} s follows {} s",
                            w.time_s,
                            t.waypoints[k - 1].time_s
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// One joint command.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Setpoint {
    /// The point target's id (static points only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// Sample time (trajectories only), s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_s: Option<f64>,
    /// Wanted tool-point position, m.
    pub target_m: [f64; 3],
    /// Wanted tool-point velocity (trajectories only), m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_m_s: Option<[f64; 3]>,
    /// Joint command from the calibrated model, rad (m for prismatic joints).
    pub joints_rad: Vec<f64>,
    /// `|FK_calibrated(joints_rad) - target_m|`, m.
    pub fk_error_m: f64,
    /// Damped least-squares iterations on the calibrated model.
    pub iterations: usize,
    /// `joints_rad` as encoder counts (rounded), when the encoder scales are known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_counts: Option<Vec<i64>>,
    /// The command the nominal model would give (uncompensated), when a nominal model was given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nominal_joints_rad: Option<Vec<f64>>,
    /// The link angles the calibrated model's inverse kinematics asks for, when the model has
    /// play or compliance (then `joints_rad` are the encoder angles that give them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_joints_rad: Option<Vec<f64>>,
    /// The side each joint must come from into this setpoint (+1 moving up, -1 moving down, 0
    /// either), when the model has play: `joints_rad` hold only when approached so.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach: Option<Vec<i8>>,
    /// The joint command to pass through just before this setpoint (an overshoot against
    /// `approach`, larger than the play), so that the last motion of every joint into it is in
    /// the direction of `approach`; rad (m for prismatic joints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pre_target_joints_rad: Option<Vec<f64>>,
    /// `pre_target_joints_rad` as encoder counts (rounded), when the encoder scales are known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pre_target_encoder_counts: Option<Vec<i64>>,
}

/// The setpoints of one trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectorySetpoints {
    pub id: String,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    pub samples: Vec<Setpoint>,
}

/// Totals over every setpoint.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SetpointsSummary {
    pub setpoints: usize,
    /// Largest `fk_error_m`, m.
    pub max_fk_error_m: f64,
    /// Largest `|joints_rad - nominal_joints_rad|` over all joints and setpoints, rad (when a
    /// nominal model was given): how much compensation changes the commands.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_compensation_rad: Option<f64>,
    /// Largest `|link_angles(joints_rad, approach) - link_joints_rad|` over all joints and
    /// setpoints, rad: how exactly the joint model was inverted (when it has play or compliance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_joint_model_residual_rad: Option<f64>,
}

/// The `dhcal.setpoints/1` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetpointsDoc {
    pub schema: String,
    /// Name of the (calibrated) model the commands are for.
    pub robot: String,
    /// Names of the movable links, the order of every joint vector.
    pub joints: Vec<String>,
    pub points: Vec<Setpoint>,
    pub trajectories: Vec<TrajectorySetpoints>,
    pub summary: SetpointsSummary,
    pub provenance: Provenance,
}
