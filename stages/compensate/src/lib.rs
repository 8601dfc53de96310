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
use dhcal_core::{Error, JointKind, Result, Robot};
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

    prov.parameters = serde_json::json!({
        "rate_hz": opts.rate_hz,
        "tolerance_m": opts.ik.tolerance_m,
        "max_iterations": opts.ik.max_iterations,
        "initial_damping": opts.ik.initial_damping,
        "seeds": opts.ik.seeds,
    });
    let comp = Compensator::new(&robot, nominal.as_ref(), encoders, opts.ik.clone());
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
        }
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
            encoder_counts: self.encoders.as_ref().map(|enc| {
                enc.iter()
                    .zip(&sol.joints)
                    .zip(&self.kinds)
                    .map(|((e, q), k)| e.counts(*q, *k).round() as i64)
                    .collect()
            }),
            nominal_joints_rad: nominal.map(|n| n.joints.clone()),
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

        let mut points = Vec::with_capacity(targets.points.len());
        for p in &targets.points {
            let x = Vector3::from(p.position_m);
            let seed = p.seed_joints_rad.as_deref();
            let (sol, nominal) = self.solve(&x, seed, seed.unwrap_or(reference), None);
            note(format!("point {:?}", p.id), &x, &sol);
            let mut sp = self.setpoint(x, &sol, nominal.as_ref());
            sp.id = Some(p.id.clone());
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
            trajectories.push(TrajectorySetpoints {
                id: t.id.clone(),
                rate_hz,
                samples,
            });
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
