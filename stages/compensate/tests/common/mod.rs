//! Targets shared by the compensate tests: the paper's Table 6 circle as a targets document.

use dhcal_core::setpoints::{TargetsDoc, TrajectoryTarget, WaypointDoc};
use nalgebra::Vector3;

/// The paper's Table 6 circle (the demo's closed-loop one): 5 cm about (0.3, 0, 0.2) m in a
/// horizontal plane, 12 waypoints with tangential velocities, 12 s a lap; IK seeded at `seed`.
pub fn circle_targets(seed: Option<Vec<f64>>) -> TargetsDoc {
    let (centre, radius, period) = (Vector3::new(0.3, 0.0, 0.2), 0.05, 12.0);
    let omega = std::f64::consts::TAU / period;
    let waypoints = (0..=12)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 12.0;
            let (s, c) = a.sin_cos();
            WaypointDoc {
                time_s: k as f64,
                position_m: (centre + Vector3::new(c, s, 0.0) * radius).into(),
                velocity_m_s: [-s * radius * omega, c * radius * omega, 0.0],
            }
        })
        .collect();
    TargetsDoc {
        schema: "dhcal.targets/1".into(),
        points: vec![],
        trajectories: vec![TrajectoryTarget {
            id: "circle".into(),
            waypoints,
            seed_joints_rad: seed,
            extra: Default::default(),
        }],
        reference_joints_rad: None,
        extra: Default::default(),
    }
}
