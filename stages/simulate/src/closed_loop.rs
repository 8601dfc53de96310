//! Closed-loop runs in simulation. The scenario's `closed_loop` section names the ISO 9283 pose
//! targets, a circle trajectory (the paper's Table 6 / Fig. 10: waypoints with tangential
//! velocities joined by Eq. 3), the cycle counts and which models command a run. The main
//! simulation writes the targets document (`closed-loop.targets.json`) and lists the runs in
//! `session.json`; once `dhcal-compensate` has turned the targets into setpoints with a run's
//! model, [`execute`] plays those setpoints on the truth arm — motors on the commands, links
//! through the backlash and compliance of the scenario, the same Vicon and encoder models — and
//! writes the run's raw `vicon.csv` and `encoders.csv` following the protocol of
//! `dhcal_core::session::ClosedLoop`. A setpoint with a `pre_target_joints_rad` (a model with
//! play, see `dhcal-compensate`) is reached through that point: a move to it, then a short move
//! (`motion.min_move_s`, no dwell) into the setpoint, so the gear play is taken up on the
//! setpoint's approach side.

use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::closed_loop::is_closed;
use dhcal_core::session::{ClosedLoop, ClosedLoopRun, NamedPoint, Session};
use dhcal_core::setpoints::{
    PointTarget, Setpoint, SetpointsDoc, TargetsDoc, TrajectoryTarget, WaypointDoc, SETPOINTS_SCHEMA,
    TARGETS_SCHEMA,
};
use dhcal_core::{Error, Kinematics, Result};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::{write_raw, Drive, Motion, Pose, Scenario, MASTER_RATE_HZ, SCENARIO_SCHEMA};

/// File name of the generated targets, in the session folder.
pub const TARGETS_FILE: &str = "closed-loop.targets.json";

/// A circle for the tool point to run (counter-clockwise about `normal`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircleSpec {
    #[serde(default = "circle_id")]
    pub id: String,
    /// Centre, robot base frame, m.
    pub centre_m: [f64; 3],
    pub radius_m: f64,
    /// Normal of the circle's plane (need not be unit).
    #[serde(default = "up")]
    pub normal: [f64; 3],
    /// Waypoints on the circle (the first is repeated at the end to close it).
    #[serde(default = "twelve")]
    pub waypoints: usize,
    /// Time for one lap, s.
    pub period_s: f64,
    /// Joint values to start the first sample's IK from, rad.
    #[serde(default)]
    pub seed_joints_rad: Option<Vec<f64>>,
}

fn circle_id() -> String {
    "circle".into()
}
fn up() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}
fn twelve() -> usize {
    12
}

/// The scenario's `closed_loop` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopSpec {
    /// Fits whose calibrated models command one run each (`cl-<fit>`), besides the nominal
    /// model's run (`cl-nominal`).
    pub fits: Vec<String>,
    /// Also a run commanded with the truth model (`cl-truth`): what the non-geometric effects
    /// leave when the geometry is exactly known.
    #[serde(default)]
    pub truth_run: bool,
    pub pose_cycles: usize,
    #[serde(default)]
    pub path_cycles: usize,
    /// Trajectory setpoint rate, Hz.
    #[serde(default = "hundred")]
    pub rate_hz: f64,
    /// ISO 9283 pose targets, base frame, m.
    pub poses: Vec<NamedPoint>,
    #[serde(default)]
    pub circle: Option<CircleSpec>,
    /// Preferred IK configuration of the point targets (default: `motion.ik_reference_rad`).
    #[serde(default)]
    pub reference_joints_rad: Option<Vec<f64>>,
    /// Board placement during the runs (default: the first recording's).
    #[serde(default)]
    pub board_pose: Option<Pose>,
    /// Whether the board's markers are in the runs' recordings (default true); the runs'
    /// registration needs only the base's.
    #[serde(default = "yes")]
    pub board_in_view: bool,
}

fn yes() -> bool {
    true
}

fn hundred() -> f64 {
    100.0
}

/// The targets document of `spec`.
pub fn targets(spec: &ClosedLoopSpec, reference: &[f64], prov: &Provenance) -> TargetsDoc {
    let points = spec
        .poses
        .iter()
        .map(|p| PointTarget {
            id: p.name.clone(),
            position_m: p.position_m,
            seed_joints_rad: None,
            extra: Default::default(),
        })
        .collect();
    let trajectories = spec
        .circle
        .iter()
        .map(|c| {
            let n = Vector3::from(c.normal).normalize();
            // In-plane axes: u is the base x (or y) axis made perpendicular to n; v = n x u.
            let seed = if n.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let u = (seed - n * seed.dot(&n)).normalize();
            let v = n.cross(&u);
            let centre = Vector3::from(c.centre_m);
            let omega = std::f64::consts::TAU / c.period_s;
            let waypoints = (0..=c.waypoints)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / c.waypoints as f64;
                    let (s, co) = a.sin_cos();
                    let p = centre + (u * co + v * s) * c.radius_m;
                    let vel = (v * co - u * s) * (c.radius_m * omega);
                    WaypointDoc {
                        time_s: c.period_s * k as f64 / c.waypoints as f64,
                        position_m: p.map(round_nm).into(),
                        velocity_m_s: vel.map(round_nm).into(),
                    }
                })
                .collect();
            TrajectoryTarget {
                id: c.id.clone(),
                waypoints,
                seed_joints_rad: c.seed_joints_rad.clone(),
                extra: Default::default(),
            }
        })
        .collect();
    let mut extra = std::collections::BTreeMap::new();
    extra.insert(
        "provenance".into(),
        serde_json::to_value(prov).expect("provenance"),
    );
    TargetsDoc {
        schema: TARGETS_SCHEMA.into(),
        points,
        trajectories,
        reference_joints_rad: Some(
            spec.reference_joints_rad
                .clone()
                .unwrap_or_else(|| reference.to_vec()),
        ),
        extra,
    }
}

fn round_nm(v: f64) -> f64 {
    (v * 1e9).round() / 1e9
}

/// The session's `closed_loop` section: one run per commanding model.
pub fn session_section(spec: &ClosedLoopSpec) -> ClosedLoop {
    let run = |model: &str, robot: Option<&str>| {
        let name = format!("cl-{model}");
        ClosedLoopRun {
            vicon: format!("closed-loop/{name}/vicon.csv"),
            encoders: format!("closed-loop/{name}/encoders.csv"),
            name,
            model: model.to_string(),
            robot: robot.map(str::to_string),
        }
    };
    let mut runs = vec![run("nominal", None)];
    runs.extend(spec.fits.iter().map(|f| run(f, None)));
    if spec.truth_run {
        runs.push(run("truth", Some("truth.robot.json")));
    }
    ClosedLoop {
        targets: TARGETS_FILE.into(),
        pose_cycles: spec.pose_cycles,
        path_cycles: spec.path_cycles,
        rate_hz: spec.rate_hz,
        runs,
    }
}

/// Check the section against the scenario (fits exist, cycles, a non-degenerate circle).
pub fn check(spec: &ClosedLoopSpec, sc: &Scenario, file: &str, dof: usize) -> Result<()> {
    let at = |f: &str| format!("field closed_loop.{f}");
    for (i, f) in spec.fits.iter().enumerate() {
        if !sc.fits.iter().any(|s| &s.name == f) {
            return Err(Error::input(
                file,
                at(&format!("fits[{i}]")),
                format!("{f:?} is not a fit of the scenario"),
            ));
        }
    }
    if spec.pose_cycles < 2 || spec.poses.is_empty() {
        return Err(Error::input(
            file,
            at("pose_cycles"),
            "expected at least 2 cycles through at least one pose",
        ));
    }
    if let Some(c) = &spec.circle {
        if spec.path_cycles < 2 {
            return Err(Error::input(
                file,
                at("path_cycles"),
                "expected at least 2 cycles of the circle (ISO 9283 path repeatability)",
            ));
        }
        let ok = c.radius_m > 0.0
            && c.period_s > 0.0
            && c.waypoints >= 3
            && Vector3::from(c.normal).norm() > 0.0
            && c.seed_joints_rad.as_ref().is_none_or(|q| q.len() == dof);
        if !ok {
            return Err(Error::input(
                file,
                at("circle"),
                format!(
                    "expected radius_m > 0, period_s > 0, waypoints >= 3, a non-zero normal and {dof} seed joints"
                ),
            ));
        }
    }
    if spec.reference_joints_rad.as_ref().is_some_and(|q| q.len() != dof) {
        return Err(Error::input(
            file,
            at("reference_joints_rad"),
            format!("expected {dof} values"),
        ));
    }
    Ok(())
}

/// Motor commands on the master clock, appended piece by piece.
struct Commands {
    q: Vec<Vec<f64>>,
}

impl Commands {
    fn ticks(dt: f64) -> usize {
        (dt * f64::from(MASTER_RATE_HZ)).round() as usize
    }
    fn last(&self) -> &[f64] {
        self.q.last().expect("started")
    }
    fn hold(&mut self, dt: f64) {
        let q = self.last().to_vec();
        for _ in 0..Self::ticks(dt) {
            self.q.push(q.clone());
        }
    }
    /// Joint-space rest-to-rest move (`3 s² - 2 s³`) to `q1` in `dt`.
    fn move_to(&mut self, q1: &[f64], dt: f64) {
        let q0 = self.last().to_vec();
        let n = Self::ticks(dt).max(1);
        for k in 1..=n {
            let s = k as f64 / n as f64;
            let w = 3.0 * s * s - 2.0 * s * s * s;
            self.q
                .push(q0.iter().zip(q1).map(|(a, b)| a + (b - a) * w).collect());
        }
    }
    /// Move to setpoint `p` in `dt`: through its pre-target point when it has one (the move to
    /// that takes `dt`, the one on into the setpoint `short`, without stopping between).
    fn visit(&mut self, p: &Setpoint, dt: f64, short: f64) {
        match &p.pre_target_joints_rad {
            Some(pre) => {
                self.move_to(pre, dt);
                self.move_to(&p.joints_rad, short);
            }
            None => self.move_to(&p.joints_rad, dt),
        }
    }
    /// Play timed setpoints, linearly interpolated between samples (the controller's servo
    /// interpolation), from the current tick on.
    fn play(&mut self, times: &[f64], qs: &[&[f64]]) {
        let t0 = times[0];
        let n = Self::ticks(times[times.len() - 1] - t0);
        let mut seg = 0;
        for k in 1..=n {
            let t = t0 + k as f64 / f64::from(MASTER_RATE_HZ);
            while seg + 2 < times.len() && t > times[seg + 1] {
                seg += 1;
            }
            let (ta, tb) = (times[seg], times[seg + 1]);
            let w = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
            self.q.push(
                qs[seg]
                    .iter()
                    .zip(qs[seg + 1])
                    .map(|(a, b)| a + (b - a) * w)
                    .collect(),
            );
        }
    }
}

/// A seed for run `name` of a scenario seeded with `seed` (FNV-1a of the name).
fn run_seed(seed: u64, name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    }) ^ seed
}

/// What [`execute`] needs.
pub struct Execute<'a> {
    pub truth: &'a Path,
    pub scenario: &'a Path,
    pub session: &'a Path,
    pub run: &'a str,
    pub setpoints: &'a Path,
    pub output_dir: &'a Path,
}

/// Execute a run's setpoints on the truth arm and write its raw recordings.
pub fn execute(x: &Execute) -> Result<Vec<PathBuf>> {
    let truth = artefact::read_robot(x.truth)?;
    let sc: Scenario = artefact::read_json(x.scenario, SCENARIO_SCHEMA)?;
    let session = Session::read(x.session)?;
    let sfile = x.session.display().to_string();
    let (cl, _) = session.closed_loop_run(&sfile, x.run)?;
    let spfile = x.setpoints.display().to_string();
    let sp: SetpointsDoc = artefact::read_json(x.setpoints, SETPOINTS_SCHEMA)?;
    let dof = truth.dof();
    for (k, s) in sp
        .points
        .iter()
        .chain(sp.trajectories.iter().flat_map(|t| &t.samples))
        .enumerate()
    {
        if s.joints_rad.len() != dof {
            return Err(Error::input(
                &spfile,
                format!("setpoint {k} field joints_rad"),
                format!("expected {dof} joint values"),
            ));
        }
        if s.pre_target_joints_rad.as_ref().is_some_and(|q| q.len() != dof) {
            return Err(Error::input(
                &spfile,
                format!("setpoint {k} field pre_target_joints_rad"),
                format!("expected {dof} joint values"),
            ));
        }
    }
    if sp.points.is_empty() && sp.trajectories.is_empty() {
        return Err(Error::input(
            &spfile,
            "field points",
            "expected setpoints to execute",
        ));
    }
    let m = &sc.motion;
    let move_time = |a: &[f64; 3], b: &[f64; 3]| {
        let d = (Vector3::from(*a) - Vector3::from(*b)).norm();
        (1.5 * d / m.speed_m_s).max(m.min_move_s)
    };
    let first = sp
        .points
        .last()
        .or_else(|| sp.trajectories[0].samples.first())
        .expect("non-empty");
    let mut cmd = Commands {
        q: vec![first.joints_rad.clone()],
    };
    let mut at = first.target_m;
    cmd.hold(m.settle_s);
    for _ in 0..cl.pose_cycles {
        for p in &sp.points {
            cmd.visit(p, move_time(&at, &p.target_m), m.min_move_s);
            at = p.target_m;
            cmd.hold(m.dwell_s);
        }
    }
    for t in &sp.trajectories {
        let (Some(s0), Some(s1)) = (t.samples.first(), t.samples.last()) else {
            continue;
        };
        let times: Vec<f64> = t.samples.iter().map(|s| s.time_s.unwrap_or(0.0)).collect();
        if times.len() < 2 || times.windows(2).any(|w| w[1] <= w[0]) {
            return Err(Error::input(
                &spfile,
                format!("trajectory {:?} field samples[].time_s", t.id),
                "expected at least two samples at increasing times",
            ));
        }
        let qs: Vec<&[f64]> = t.samples.iter().map(|s| s.joints_rad.as_slice()).collect();
        let closed = is_closed(&s0.target_m, &s1.target_m);
        cmd.visit(s0, move_time(&at, &s0.target_m), m.min_move_s);
        cmd.hold(m.dwell_s);
        for c in 0..cl.path_cycles {
            cmd.play(&times, &qs);
            cmd.hold(m.dwell_s);
            if !closed && c + 1 < cl.path_cycles {
                cmd.visit(s0, move_time(&s1.target_m, &s0.target_m), m.min_move_s);
                cmd.hold(m.dwell_s);
            }
        }
        at = s1.target_m;
    }
    cmd.hold(m.settle_s);

    let kin = Kinematics::new(&truth);
    let mut drive = Drive::new(&kin, &sc.effects);
    // The arm has come to the start (the last point target) the way every cycle comes to it:
    // one unrecorded cycle through the point targets sets the gear play, so that the first
    // recorded visit of each pose is approached like every later one (ISO 9283's cycles
    // assume it). Without it the first visit of the first pose is off by the play, which
    // alone inflated its RP several times over.
    let mut warm = Commands {
        q: vec![first.joints_rad.clone()],
    };
    let mut warm_at = first.target_m;
    for p in &sp.points {
        warm.visit(p, move_time(&warm_at, &p.target_m), m.min_move_s);
        warm_at = p.target_m;
    }
    for q in &warm.q {
        drive.tip(q);
    }
    let tip: Vec<Vector3<f64>> = cmd.q.iter().map(|q| drive.tip(q)).collect();
    let motion = Motion { motor: cmd.q, tip };
    let board_pose = sc
        .closed_loop
        .as_ref()
        .and_then(|c| c.board_pose.clone())
        .unwrap_or_else(|| sc.recordings[0].board_pose.clone());
    let (r_bb, t_bb) = board_pose.rt();
    let board = crate::board_doc(&sc.board);
    let in_view = sc.closed_loop.as_ref().is_none_or(|c| c.board_in_view);
    let board_markers: Vec<(String, Vector3<f64>)> = board
        .markers
        .iter()
        .filter(|_| in_view)
        .map(|mk| (mk.name.clone(), r_bb * Vector3::from(mk.position_m) + t_bb))
        .collect();
    let mut rng = Rng::new(run_seed(sc.seed, x.run));
    let (files, _) = write_raw(&sc, &truth, &board_markers, &motion, x.output_dir, &mut rng)?;
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Effects;

    /// A setpoint with a pre-target point lands the links where its approach side says from
    /// either side, through the same play physics as `execute`; without one it misses by the
    /// play when approached from the other side.
    #[test]
    fn a_pre_target_point_takes_up_the_play_on_the_approach_side() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/demo");
        let truth = artefact::read_robot(&root.join("truth.robot.json")).unwrap();
        let kin = Kinematics::new(&truth);
        let b = [0.003, 0.008, 0.008];
        let effects = Effects {
            backlash_rad: b.to_vec(),
            ..Effects::default()
        };
        // Links wanted at q; approached from below (+1), the motors must stand b/2 above.
        let q = [-0.6, -0.8, -0.3];
        let cmd: Vec<f64> = (0..3).map(|j| q[j] + b[j] / 2.0).collect();
        let pre: Vec<f64> = (0..3).map(|j| cmd[j] - (2.0 * b[j]).max(0.002)).collect();
        let with = Setpoint {
            joints_rad: cmd.clone(),
            pre_target_joints_rad: Some(pre),
            approach: Some(vec![1; 3]),
            ..Setpoint::default()
        };
        let without = Setpoint {
            pre_target_joints_rad: None,
            ..with.clone()
        };
        let land = |p: &Setpoint, from: f64| {
            let mut c = Commands {
                q: vec![q.iter().map(|v| v + from).collect()],
            };
            c.visit(p, 1.0, 0.35);
            let mut drive = Drive::new(&kin, &effects);
            let tip = c.q.iter().map(|m| drive.tip(m)).last().unwrap();
            (tip - kin.position(&q)).norm()
        };
        for from in [-0.05, 0.05] {
            assert!(land(&with, from) < 1e-12, "from {from}: {}", land(&with, from));
        }
        assert!(land(&without, -0.05) < 1e-12);
        // From above without the pre-target the links stop b/2 above q instead of b/2 below.
        assert!(land(&without, 0.05) > 1e-3, "{}", land(&without, 0.05));
    }
}
