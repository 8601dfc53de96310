//! dhcal-compensate: the paper's fourth step. Given a calibrated model and targets for the tool
//! point (static points, or trajectories through waypoints with velocities that become the
//! paper's Eq. 3 Cartesian cubic, sampled on a clock), find the joint commands that put the
//! *calibrated* model's tool point on each target: damped least-squares inverse kinematics
//! (`dhcal_core::ik`) started from the nominal model's solution, within the joint limits. The
//! commands go out as `dhcal.setpoints/1` JSON, in radians and, when the encoder scales are known
//! (a `dhcal.encoders/1` file, the session's `encoders` section, or the robot's per-link
//! `encoder` fields), in encoder counts; trajectories can also go out as MCAP (`/setpoints`, one
//! message per sample, with the same provenance in its `dhcal` metadata record).
//!
//! **Joint model.** When the calibrated model has play (`backlash_deg`) or compliance
//! (`compliance_deg_per_nm`), inverse kinematics of its geometric chain gives the wanted *link*
//! angles `q_link`, and the command is the encoder angle `q_enc` whose link angles
//! (`Kinematics::link_angles(q_enc, s)`, the model's own joint model) are `q_link` for the
//! approach side `s` the command is executed with: the compliance part `q_b + c tau(q_b) =
//! q_link` is solved by fixed-point iteration `q_b <- q_link - c tau(q_b)` from `q_b = q_link`
//! (a contraction with factor `c |dtau/dq|`, about 1e-2 for real arms; iterated until the
//! residual is below [`INVERSION_TOLERANCE_RAD`], at most [`INVERSION_ITERATIONS`] times,
//! typically 4-6), then `q_enc = q_b + s b / 2`. The residual `|link_angles(q_enc, s) - q_link|`
//! is checked for every setpoint (above 1e-9 rad the run fails) and its largest value is in the
//! summary (`max_joint_model_residual_rad`).
//!
//! **Approach (play only).** Every static target is approached from a fixed side per joint
//! (`s = +1` for every joint unless `--approach` says otherwise, e.g. `+1,-1,+1`): its setpoint
//! carries `approach` and a `pre_target_joints_rad`, the command overshot against the approach
//! by [`pre_target_overshoot`] `= max(2 b, 2 mrad)` on every joint with play `b > 0` (a joint
//! whose pre-target would fall outside its limits is approached from the other side) (`q_enc - s
//! max(2b, 2 mrad)`; joints without play keep the target's value), which the arm passes through
//! just before the target so that the last motion of each joint into it is in direction `s` and
//! the play is taken up on that side. A trajectory's samples are compensated one by one: the
//! compliance deflection at each sample's pose, and the play in the direction the joint is
//! commanded to move into the sample (the sign of the link-angle change from the previous
//! sample; a joint that moves less than [`STILL_RAD`] keeps its previous sign; the first sample
//! takes the sign of the joint's first motion, or the static side for a joint that never
//! moves), and the first sample carries a pre-target point so the trajectory starts with the
//! play taken up in its direction of motion. At a reversal the command steps across the play
//! between two samples. A model without play or compliance gives the same setpoints as ever
//! (no new fields).
//!
//! A target the calibrated model cannot reach fails the run (exit 1) with every such target
//! named; a trajectory that would need more than [`trajectory::MAX_SAMPLES`] samples is refused
//! before any is made (exit 2). Nothing is written then, and neither output is left without the
//! other.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, AtomicFile, Provenance};
use dhcal_core::encoder::{self, Encoder, EncoderConfig};
use dhcal_core::ik::{IkSettings, IkSolution, IkSolver, IkStatus};
use dhcal_core::mcap_io::{self, Stream, StreamWriter};
use dhcal_core::robot::{RobotDoc, SCHEMA as ROBOT_SCHEMA};
use dhcal_core::session::{Session, SESSION_SCHEMA};
use dhcal_core::setpoints::{
    Setpoint, SetpointsDoc, SetpointsSummary, TargetsDoc, TrajectorySetpoints, SETPOINTS_SCHEMA,
    TARGETS_SCHEMA,
};
use dhcal_core::trajectory;
use dhcal_core::{Error, JointKind, Kinematics, Result, Robot};
use nalgebra::Vector3;

/// Stage name, as in messages and provenance.
pub const STAGE: &str = "dhcal-compensate";

/// What a run needs; `main.rs` builds it from the flags.
#[derive(Debug, Clone)]
pub struct Options {
    /// Calibrated `dhcal.robot/1` model: the commands are for it.
    pub robot: PathBuf,
    /// `dhcal.targets/1` document.
    pub targets: PathBuf,
    /// `dhcal.setpoints/1` output (`-` = stdout).
    pub output: PathBuf,
    /// Nominal model: its IK solution starts the calibrated one and is reported beside it.
    pub nominal: Option<PathBuf>,
    /// `dhcal.encoders/1` scales (else the session's, else the robot's per-link `encoder`
    /// fields, if any).
    pub encoders: Option<PathBuf>,
    /// `dhcal.session/1`: the encoder scales of its `encoders` section (not with `encoders`).
    pub session: Option<PathBuf>,
    /// MCAP output of the trajectory setpoints.
    pub output_mcap: Option<PathBuf>,
    /// Trajectory sampling rate, Hz.
    pub rate_hz: f64,
    /// Inverse kinematics settings.
    pub ik: IkSettings,
    /// Side each joint approaches static targets from (+1 or -1 per movable joint); `None`:
    /// +1 for every joint. Used only when the calibrated model has play.
    pub approach: Option<Vec<i8>>,
}

/// Largest number of fixed-point iterations inverting the compliance.
pub const INVERSION_ITERATIONS: usize = 20;

/// The compliance inversion stops once `|q_b + c tau(q_b) - q_link|` is below this, rad.
pub const INVERSION_TOLERANCE_RAD: f64 = 1e-13;

/// A joint inverted with a larger residual than this fails the run, rad.
const INVERSION_FAIL_RAD: f64 = 1e-9;

/// Smallest pre-target overshoot, rad (2 mrad).
pub const MIN_OVERSHOOT_RAD: f64 = 2e-3;

/// A trajectory joint whose link angle changes less than this between samples keeps its
/// previous motion direction, rad.
pub const STILL_RAD: f64 = 1e-9;

/// How far the pre-target point lies before a target against the approach, for a joint with
/// total play `b` (rad): `max(2 b, 2 mrad)`, more than the play so that the last motion into the
/// target takes it up on the approach side; 0 for a joint without play.
pub fn pre_target_overshoot(b: f64) -> f64 {
    if b > 0.0 {
        (2.0 * b).max(MIN_OVERSHOOT_RAD)
    } else {
        0.0
    }
}

/// Parse `--approach`: one `+1` or `-1` (or `1`) per movable joint, comma-separated.
pub fn parse_approach(text: &str) -> std::result::Result<Vec<i8>, String> {
    text.split(',')
        .map(|v| match v.trim() {
            "+1" | "1" => Ok(1),
            "-1" => Ok(-1),
            other => Err(format!("expected +1 or -1 per joint, got {other:?}")),
        })
        .collect()
}

/// Read a robot model, hashing its bytes into `prov` under `role`.
fn read_robot(path: &Path, role: &str, prov: &mut Provenance) -> Result<Robot> {
    let bytes = artefact::read_input(path)?;
    prov.input_bytes(role, path, &bytes);
    let file = path.display().to_string();
    let doc: RobotDoc = artefact::decode_json(&file, &bytes, ROBOT_SCHEMA)?;
    Robot::from_doc(doc, &file)
}

/// Run the stage.
pub fn run(opts: &Options) -> Result<()> {
    if !(opts.rate_hz.is_finite() && opts.rate_hz > 0.0) {
        return Err(Error::usage(format!(
            "--rate-hz: expected a positive rate in Hz, got {}",
            opts.rate_hz
        )));
    }
    if !(opts.ik.tolerance_m.is_finite() && opts.ik.tolerance_m > 0.0) {
        return Err(Error::usage(format!(
            "--tolerance-m: expected a positive distance in m, got {}",
            opts.ik.tolerance_m
        )));
    }
    if opts.encoders.is_some() && opts.session.is_some() {
        return Err(Error::usage(
            "--encoders and --session both give the encoder scales; give one of them",
        ));
    }
    let mut inputs: Vec<&Path> = vec![&opts.robot, &opts.targets];
    inputs.extend(opts.nominal.as_deref());
    inputs.extend(opts.encoders.as_deref());
    inputs.extend(opts.session.as_deref());
    artefact::check_output_not_input(&opts.output, &inputs)?;
    if let Some(m) = &opts.output_mcap {
        artefact::check_output_not_input(m, &inputs)?;
        if m == &opts.output {
            return Err(Error::usage("--output and --output-mcap name the same file"));
        }
        if m.as_os_str() == "-" {
            return Err(Error::usage(
                "--output-mcap needs a file (MCAP is written with seeks), not stdout",
            ));
        }
    }

    let mut prov = Provenance::new(STAGE);
    let robot = read_robot(&opts.robot, "robot", &mut prov)?;
    let nominal = match &opts.nominal {
        Some(path) => {
            let nominal = read_robot(path, "nominal", &mut prov)?;
            check_same_joints(&robot, &nominal, &path.display().to_string())?;
            Some(nominal)
        }
        None => None,
    };
    let encoders = match (&opts.encoders, &opts.session) {
        (Some(path), _) => {
            let bytes = artefact::read_input(path)?;
            prov.input_bytes("encoders", path, &bytes);
            let file = path.display().to_string();
            let config: EncoderConfig = artefact::decode_json(&file, &bytes, encoder::SCHEMA)?;
            Some(config.for_robot(&robot, &file)?)
        }
        (None, Some(path)) => {
            let bytes = artefact::read_input(path)?;
            prov.input_bytes("session", path, &bytes);
            let file = path.display().to_string();
            let session: Session = artefact::decode_json(&file, &bytes, SESSION_SCHEMA)?;
            session.check(&file)?;
            Some(session_encoders(&session, &robot, &file)?)
        }
        (None, None) => encoder::from_robot(&robot, &opts.robot.display().to_string())?,
    };
    let bytes = artefact::read_input(&opts.targets)?;
    prov.input_bytes("targets", &opts.targets, &bytes);
    let file = opts.targets.display().to_string();
    let targets: TargetsDoc = artefact::decode_json(&file, &bytes, TARGETS_SCHEMA)?;
    targets.validate(&file, robot.dof())?;
    check_sample_budget(&targets, opts.rate_hz, &file)?;

    let mut comp = Compensator::new(&robot, nominal.as_ref(), encoders, opts.ik.clone());
    if let Some(a) = &opts.approach {
        comp.set_approach(a)?;
    }
    prov.parameters = serde_json::json!({
        "rate_hz": opts.rate_hz,
        "tolerance_m": opts.ik.tolerance_m,
        "max_iterations": opts.ik.max_iterations,
        "initial_damping": opts.ik.initial_damping,
        "seeds": opts.ik.seeds,
    });
    if comp.has_play() {
        prov.parameters["approach"] = serde_json::json!(comp.approach);
    }
    let doc = comp.compensate(&targets, opts.rate_hz, prov)?;

    // Both outputs or neither: the MCAP is written whole to its temporary file first (a
    // failure there, or a missing folder, stops the run before the JSON exists), then the JSON
    // (a failure drops the MCAP's temporary file), and the MCAP is renamed into place last.
    let mcap = match &opts.output_mcap {
        Some(m) => Some(stage_mcap(m, &doc)?),
        None => None,
    };
    artefact::write_json_atomic(&opts.output, &doc)?;
    match mcap {
        Some(m) => m.commit(),
        None => Ok(()),
    }
}

/// The encoder of every movable joint of `robot`, in joint order, from the session's
/// `encoders.joints` (matched by link name: the scales `dhcal-ingest-encoders` turned the
/// recorded counts into joint values with, so commands and recordings count alike). Every
/// movable joint needs exactly one entry, and every entry must name a movable joint.
pub fn session_encoders(session: &Session, robot: &Robot, file: &str) -> Result<Vec<Encoder>> {
    let entries: Vec<(&str, Encoder)> = session
        .encoders
        .joints
        .iter()
        .map(|e| (e.joint.as_str(), e.encoder))
        .collect();
    dhcal_core::encoder::by_joint(&entries, robot, file, "encoders.joints", "joint")
}

/// Refuse targets whose trajectories would need more than [`trajectory::MAX_SAMPLES`] samples
/// at `rate_hz`, alone or together (every sample is a setpoint held in memory and written),
/// before any is made; `file` names the targets document. `targets` must be validated.
pub fn check_sample_budget(targets: &TargetsDoc, rate_hz: f64, file: &str) -> Result<()> {
    let limit = trajectory::MAX_SAMPLES;
    let advice = "shorten the trajectory, lower --rate-hz, or split the targets over several files";
    let mut total = 0.0;
    for (i, t) in targets.trajectories.iter().enumerate() {
        let waypoints: Vec<_> = t.waypoints.iter().map(|w| w.to_waypoint()).collect();
        let Ok(segments) = trajectory::segments(&waypoints) else {
            continue; // (validation refuses it, naming the waypoint)
        };
        let n = trajectory::sample_count(&segments, rate_hz);
        let last = t.waypoints.len() - 1;
        let (t0, t1) = (t.waypoints[0].time_s, t.waypoints[last].time_s);
        if n.is_nan() || n > limit as f64 {
            return Err(Error::input(
                file,
                format!("field trajectories[{i}].waypoints[{last}].time_s"),
                format!(
                    "trajectory {:?} lasts {} s (waypoints from {t0} s to {t1} s): at --rate-hz {rate_hz} \
                     that is {n:.0} samples, above the limit of {limit} samples per run; {advice}",
                    t.id,
                    t1 - t0
                ),
            ));
        }
        total += n;
        if total > limit as f64 {
            return Err(Error::input(
                file,
                format!("field trajectories[{i}]"),
                format!(
                    "the trajectories up to this one ({:?}, {} s) need {total:.0} samples together \
                     at --rate-hz {rate_hz}, above the limit of {limit} samples per run; {advice}",
                    t.id,
                    t1 - t0
                ),
            ));
        }
    }
    Ok(())
}

/// The nominal model must drive the same joints as the calibrated one.
fn check_same_joints(robot: &Robot, nominal: &Robot, file: &str) -> Result<()> {
    let names = |r: &Robot| -> Vec<(String, JointKind)> {
        r.links
            .iter()
            .filter(|l| l.joint != JointKind::Fixed)
            .map(|l| (l.name.clone(), l.joint))
            .collect()
    };
    if names(robot) != names(nominal) {
        return Err(Error::input(
            file,
            "field links",
            format!(
                "the nominal model's movable links {:?} differ from the calibrated model's {:?}",
                names(nominal),
                names(robot)
            ),
        ));
    }
    Ok(())
}

/// The solving part of the stage, free of files.
pub struct Compensator {
    robot_name: String,
    joint_names: Vec<String>,
    kinds: Vec<JointKind>,
    calibrated: IkSolver,
    nominal: Option<IkSolver>,
    encoders: Option<Vec<Encoder>>,
    /// The calibrated model's joint model, when it has play or compliance.
    joint_model: Option<JointModel>,
    /// Side each joint approaches static targets from.
    approach: Vec<i8>,
}

/// The calibrated model's play and compliance, for inverting its joint model.
struct JointModel {
    kin: Kinematics,
    /// Total play per movable joint, rad (0 without).
    backlash: Vec<f64>,
    /// Compliance per movable joint, rad/(N m) (0 without).
    compliance: Vec<f64>,
    /// Joint limits per movable joint, if known (the pre-target must respect them too).
    limits: Vec<Option<[f64; 2]>>,
}

impl JointModel {
    fn new(robot: &Robot) -> Option<Self> {
        let kin = Kinematics::new(robot);
        if !kin.has_joint_errors() {
            return None;
        }
        let movable = robot.links.iter().filter(|l| l.joint != JointKind::Fixed);
        Some(JointModel {
            kin,
            backlash: movable.clone().map(|l| l.backlash.unwrap_or(0.0)).collect(),
            compliance: movable.clone().map(|l| l.compliance.unwrap_or(0.0)).collect(),
            limits: movable.map(|l| l.limits).collect(),
        })
    }

    /// The approach sides for a static target with link angles `q_link`: `s`, except that a
    /// joint whose pre-target would fall outside its limits (a target within the overshoot of a
    /// limit) is approached from the other side, where the pre-target lies inside.
    fn sides_within_limits(&self, q_link: &[f64], s: &[i8]) -> Vec<i8> {
        let (q_enc, _) = self.encoder_angles(q_link, s);
        let pre = self.pre_target(&q_enc, s);
        s.iter()
            .enumerate()
            .map(|(k, &side)| match self.limits[k] {
                Some([lo, hi]) if self.backlash[k] > 0.0 && !(lo..=hi).contains(&pre[k]) => -side,
                _ => side,
            })
            .collect()
    }

    fn has_play(&self) -> bool {
        self.backlash.iter().any(|b| *b > 0.0)
    }

    /// The encoder angles whose link angles are `q_link` when approached with `s`, and the
    /// residual `max |link_angles(q_enc, s) - q_link|` (see the module doc).
    fn encoder_angles(&self, q_link: &[f64], s: &[i8]) -> (Vec<f64>, f64) {
        let mut q_b = q_link.to_vec();
        if self.compliance.iter().any(|c| *c != 0.0) {
            for _ in 0..INVERSION_ITERATIONS {
                let tau = self.kin.gravity_torques(&q_b);
                let mut worst: f64 = 0.0;
                for j in 0..q_b.len() {
                    let c = self.compliance[j] * tau[j];
                    worst = worst.max((q_b[j] + c - q_link[j]).abs());
                    q_b[j] = q_link[j] - c;
                }
                if worst <= INVERSION_TOLERANCE_RAD {
                    break;
                }
            }
        }
        let q_enc: Vec<f64> = q_b
            .iter()
            .zip(&self.backlash)
            .zip(s)
            .map(|((q, b), s)| q + f64::from(*s) * b * 0.5)
            .collect();
        let back = self.kin.link_angles(&q_enc, Some(s));
        let residual = back
            .iter()
            .zip(q_link)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        (q_enc, residual)
    }

    /// The pre-target point of a command `q_enc` approached with `s`.
    fn pre_target(&self, q_enc: &[f64], s: &[i8]) -> Vec<f64> {
        q_enc
            .iter()
            .zip(&self.backlash)
            .zip(s)
            .map(|((q, b), s)| q - f64::from(*s) * pre_target_overshoot(*b))
            .collect()
    }
}

/// The previous sample's commands, which a trajectory's next sample starts from.
struct Previous {
    calibrated: Vec<f64>,
    nominal: Option<Vec<f64>>,
}

/// A target that could not be reached.
struct Miss {
    what: String,
    target: Vector3<f64>,
    error_m: f64,
}

/// Solve from `start` when given and good; else search every seed, preferring `reference`.
fn track(solver: &IkSolver, x: &Vector3<f64>, start: Option<&[f64]>, reference: &[f64]) -> IkSolution {
    if let Some(s) = start {
        let sol = solver.solve_from(x, s);
        if sol.status == IkStatus::Converged {
            return sol;
        }
    }
    solver.solve(x, start, Some(reference))
}

impl Compensator {
    /// Prepare the calibrated `robot` (and the `nominal` one, if given) with `settings`.
    pub fn new(
        robot: &Robot,
        nominal: Option<&Robot>,
        encoders: Option<Vec<Encoder>>,
        settings: IkSettings,
    ) -> Self {
        let movable = robot.links.iter().filter(|l| l.joint != JointKind::Fixed);
        Compensator {
            robot_name: robot.name.clone(),
            joint_names: movable.clone().map(|l| l.name.clone()).collect(),
            kinds: movable.map(|l| l.joint).collect(),
            calibrated: IkSolver::new(robot, settings.clone()),
            nominal: nominal.map(|n| IkSolver::new(n, settings)),
            encoders,
            joint_model: JointModel::new(robot),
            approach: vec![1; robot.dof()],
        }
    }

    /// Approach static targets from side `approach` (+1 or -1 per movable joint) instead of +1.
    pub fn set_approach(&mut self, approach: &[i8]) -> Result<()> {
        if approach.len() != self.joint_names.len() || approach.iter().any(|s| s.abs() != 1) {
            return Err(Error::usage(format!(
                "--approach: expected +1 or -1 for each of the {} joints {:?}, got {approach:?}",
                self.joint_names.len(),
                self.joint_names
            )));
        }
        self.approach = approach.to_vec();
        Ok(())
    }

    /// Whether the calibrated model has play (then setpoints carry approach and pre-targets).
    pub fn has_play(&self) -> bool {
        self.joint_model.as_ref().is_some_and(JointModel::has_play)
    }

    /// Whether the calibrated model has play or compliance (then commands are inverted).
    pub fn has_joint_model(&self) -> bool {
        self.joint_model.is_some()
    }

    fn counts(&self, q: &[f64]) -> Option<Vec<i64>> {
        self.encoders.as_ref().map(|enc| {
            enc.iter()
                .zip(q)
                .zip(&self.kinds)
                .map(|((e, q), k)| e.counts(*q, *k).round() as i64)
                .collect()
        })
    }

    /// Turn `sp`'s link angles into the commands that give them when approached with `s`
    /// (with a pre-target point when `pre`); returns the inversion residual, rad.
    fn apply_joint_model(&self, sp: &mut Setpoint, s: &[i8], pre: bool) -> f64 {
        let Some(jm) = &self.joint_model else {
            return 0.0;
        };
        let play = jm.has_play();
        let s: Vec<i8> = match (play, pre) {
            (false, _) => vec![0; s.len()],
            (true, true) => jm.sides_within_limits(&sp.joints_rad, s),
            (true, false) => s.to_vec(),
        };
        let (q_enc, residual) = jm.encoder_angles(&sp.joints_rad, &s);
        sp.link_joints_rad = Some(std::mem::replace(&mut sp.joints_rad, q_enc));
        sp.encoder_counts = self.counts(&sp.joints_rad);
        if play {
            if pre {
                let q_pre = jm.pre_target(&sp.joints_rad, &s);
                sp.pre_target_encoder_counts = self.counts(&q_pre);
                sp.pre_target_joints_rad = Some(q_pre);
            }
            sp.approach = Some(s);
        }
        residual
    }

    /// One setpoint: the nominal solution (if a nominal model was given), then the calibrated
    /// one started from it. A trajectory sample starts from the `previous` sample instead of
    /// `start`, and unlimited joints stay on the previous sample's turn.
    fn solve(
        &self,
        x: &Vector3<f64>,
        start: Option<&[f64]>,
        reference: &[f64],
        previous: Option<&Previous>,
    ) -> (IkSolution, Option<IkSolution>) {
        let nominal = self.nominal.as_ref().map(|solver| {
            let prev = previous.and_then(|p| p.nominal.as_deref());
            let mut sol = track(solver, x, prev.or(start), reference);
            solver.nearest_turn(&mut sol.joints, prev.unwrap_or(reference));
            sol
        });
        let prev = previous.map(|p| p.calibrated.as_slice());
        let from_nominal = nominal
            .as_ref()
            .filter(|n| n.status == IkStatus::Converged)
            .map(|n| n.joints.as_slice());
        let mut sol = track(&self.calibrated, x, from_nominal.or(prev).or(start), reference);
        self.calibrated
            .nearest_turn(&mut sol.joints, from_nominal.or(prev).unwrap_or(reference));
        (sol, nominal)
    }

    fn setpoint(&self, x: Vector3<f64>, sol: &IkSolution, nominal: Option<&IkSolution>) -> Setpoint {
        Setpoint {
            id: None,
            time_s: None,
            target_m: x.into(),
            velocity_m_s: None,
            joints_rad: sol.joints.clone(),
            fk_error_m: sol.error_m,
            iterations: sol.iterations,
            encoder_counts: self.counts(&sol.joints),
            nominal_joints_rad: nominal.map(|n| n.joints.clone()),
            ..Setpoint::default()
        }
    }

    /// Setpoints for every target; a target out of reach of the calibrated model is an
    /// [`Error::Failed`] naming it (all of them, if several). Trajectories needing more than
    /// [`trajectory::MAX_SAMPLES`] samples are refused first ([`check_sample_budget`]).
    pub fn compensate(
        &self,
        targets: &TargetsDoc,
        rate_hz: f64,
        provenance: Provenance,
    ) -> Result<SetpointsDoc> {
        check_sample_budget(targets, rate_hz, "targets")?;
        let default_reference = self.calibrated.reference();
        let reference = targets
            .reference_joints_rad
            .as_deref()
            .unwrap_or(&default_reference);
        let mut misses = Vec::new();
        let mut note = |what: String, x: &Vector3<f64>, sol: &IkSolution| {
            if sol.status != IkStatus::Converged {
                misses.push(Miss {
                    what,
                    target: *x,
                    error_m: sol.error_m,
                });
            }
        };

        let mut residual: f64 = 0.0;
        let mut points = Vec::with_capacity(targets.points.len());
        for p in &targets.points {
            let x = Vector3::from(p.position_m);
            let seed = p.seed_joints_rad.as_deref();
            let (sol, nominal) = self.solve(&x, seed, seed.unwrap_or(reference), None);
            note(format!("point {:?}", p.id), &x, &sol);
            let mut sp = self.setpoint(x, &sol, nominal.as_ref());
            sp.id = Some(p.id.clone());
            residual = residual.max(self.apply_joint_model(&mut sp, &self.approach, true));
            points.push(sp);
        }

        let mut trajectories = Vec::with_capacity(targets.trajectories.len());
        for t in &targets.trajectories {
            let waypoints: Vec<_> = t.waypoints.iter().map(|w| w.to_waypoint()).collect();
            let segments = trajectory::segments(&waypoints).expect("validated: waypoint times increase");
            let clock = trajectory::sample(&segments, rate_hz)
                .map_err(|e| Error::usage(format!("trajectory {:?}: {e}", t.id)))?;
            let mut samples = Vec::with_capacity(clock.len());
            let mut previous: Option<Previous> = None;
            for (k, s) in clock.iter().enumerate() {
                let start = t.seed_joints_rad.as_deref();
                let reference = previous
                    .as_ref()
                    .map(|p| p.calibrated.as_slice())
                    .or(start)
                    .unwrap_or(reference);
                let (sol, nominal) = self.solve(&s.position, start, reference, previous.as_ref());
                note(
                    format!("trajectory {:?} sample {k} (t = {} s)", t.id, s.time_s),
                    &s.position,
                    &sol,
                );
                let mut sp = self.setpoint(s.position, &sol, nominal.as_ref());
                sp.time_s = Some(s.time_s);
                sp.velocity_m_s = Some(s.velocity.into());
                previous = Some(Previous {
                    calibrated: sol.joints,
                    nominal: nominal.map(|n| n.joints),
                });
                samples.push(sp);
            }
            if self.joint_model.is_some() {
                for (k, s) in self.motion_signs(&samples).iter().enumerate() {
                    residual = residual.max(self.apply_joint_model(&mut samples[k], s, k == 0));
                }
            }
            trajectories.push(TrajectorySetpoints {
                id: t.id.clone(),
                rate_hz,
                samples,
            });
        }

        if residual > INVERSION_FAIL_RAD {
            return Err(Error::Failed(format!(
                "the joint model of {:?} could not be inverted: its link angles miss the wanted ones \
                 by up to {residual:e} rad (above {INVERSION_FAIL_RAD:e} rad) after \
                 {INVERSION_ITERATIONS} fixed-point iterations; is the compliance plausible?",
                self.robot_name
            )));
        }

        if !misses.is_empty() {
            let shown: Vec<String> = misses
                .iter()
                .take(10)
                .map(|m| {
                    format!(
                        "{} at [{}, {}, {}] m (closest reach {:.6} m away)",
                        m.what, m.target.x, m.target.y, m.target.z, m.error_m
                    )
                })
                .collect();
            let more = if misses.len() > 10 {
                format!(" and {} more", misses.len() - 10)
            } else {
                String::new()
            };
            return Err(Error::Failed(format!(
                "{} target(s) out of reach of model {:?} (tolerance {:e} m): {}{more}",
                misses.len(),
                self.robot_name,
                self.calibrated.settings().tolerance_m,
                shown.join("; ")
            )));
        }

        let all = || points.iter().chain(trajectories.iter().flat_map(|t| &t.samples));
        let summary = SetpointsSummary {
            setpoints: all().count(),
            max_fk_error_m: all().map(|s| s.fk_error_m).fold(0.0, f64::max),
            max_compensation_rad: self.nominal.as_ref().map(|_| {
                all()
                    .filter_map(|s| {
                        let n = s.nominal_joints_rad.as_ref()?;
                        Some(
                            s.joints_rad
                                .iter()
                                .zip(n)
                                .map(|(a, b)| (a - b).abs())
                                .fold(0.0, f64::max),
                        )
                    })
                    .fold(0.0, f64::max)
            }),
            max_joint_model_residual_rad: self.joint_model.as_ref().map(|_| residual),
        };
        Ok(SetpointsDoc {
            schema: SETPOINTS_SCHEMA.to_string(),
            robot: self.robot_name.clone(),
            joints: self.joint_names.clone(),
            points,
            trajectories,
            summary,
            provenance,
        })
    }
}

impl Compensator {
    /// The direction of each joint's motion into every sample of a trajectory (from the IK's
    /// link angles in `samples[k].joints_rad`): the sign of the change from the previous
    /// sample, kept while the joint moves less than [`STILL_RAD`]; the first sample takes the
    /// sign of the joint's first motion (the static approach side for a joint that never
    /// moves). All zeros for a model without play.
    fn motion_signs(&self, samples: &[Setpoint]) -> Vec<Vec<i8>> {
        let dof = self.joint_names.len();
        if !self.has_play() {
            return vec![vec![0; dof]; samples.len()];
        }
        let step = |k: usize, j: usize| samples[k].joints_rad[j] - samples[k - 1].joints_rad[j];
        let sign = |d: f64| if d > 0.0 { 1 } else { -1 };
        let mut current: Vec<i8> = (0..dof)
            .map(|j| {
                (1..samples.len())
                    .map(|k| step(k, j))
                    .find(|d| d.abs() > STILL_RAD)
                    .map_or(self.approach[j], sign)
            })
            .collect();
        let mut out = Vec::with_capacity(samples.len());
        out.push(current.clone());
        for k in 1..samples.len() {
            for (j, c) in current.iter_mut().enumerate() {
                let d = step(k, j);
                if d.abs() > STILL_RAD {
                    *c = sign(d);
                }
            }
            out.push(current.clone());
        }
        out
    }
}

/// One `/setpoints` MCAP message (see `schemas/setpoint.v1.schema.json`).
#[derive(serde::Serialize)]
struct SetpointMessage<'a> {
    trajectory: &'a str,
    #[serde(flatten)]
    setpoint: &'a Setpoint,
}

/// The trajectory setpoints as MCAP, by the convention of every dhcal MCAP
/// ([`dhcal_core::mcap_io`]): channel `/setpoints` with the jsonschema `dhcal.setpoint/1`, JSON
/// messages, `log_time` = sample time in ns, zstd chunks compressed single-threaded (the bytes do
/// not depend on the machine), and a `dhcal` metadata record holding the schema tag and `doc`'s
/// provenance, the same as in setpoints.json. The channel metadata holds the model (`robot`),
/// the joint order of every vector (`joints`, a JSON array) and the sampling rate (`rate_hz`,
/// when there are trajectories). Written whole into a temporary file beside `path`, which
/// [`AtomicFile::commit`] renames into place (dropped, it is removed).
pub fn stage_mcap(path: &Path, doc: &SetpointsDoc) -> Result<AtomicFile> {
    let mut meta = BTreeMap::from([
        ("robot".to_string(), doc.robot.clone()),
        (
            "joints".to_string(),
            serde_json::to_string(&doc.joints).expect("names"),
        ),
    ]);
    if let Some(t) = doc.trajectories.first() {
        meta.insert("rate_hz".to_string(), t.rate_hz.to_string());
    }
    let mut w: StreamWriter<AtomicFile> =
        mcap_io::create_file(path, Stream::Setpoints, &meta, &doc.provenance)?;
    for t in &doc.trajectories {
        for s in &t.samples {
            let msg = SetpointMessage {
                trajectory: &t.id,
                setpoint: s,
            };
            w.write(mcap_io::time_ns(s.time_s.unwrap_or(0.0)), &msg)?;
        }
    }
    let mut file = w.finish()?;
    // Out of the buffer now, so that a full disk shows here and not after the JSON is written.
    file.flush().map_err(|e| file.error(e))?;
    Ok(file)
}

/// Write the trajectory setpoints as MCAP to `path` ([`stage_mcap`], then renamed into place).
pub fn write_mcap(path: &Path, doc: &SetpointsDoc) -> Result<()> {
    stage_mcap(path, doc)?.commit()
}
