//! dhcal-simulate: a complete raw calibration session from a truth model and a scenario, in the
//! real input formats, so the whole pipeline can be run and judged against a known answer.
//!
//! The scenario (`dhcal.scenario/1`) places the robot base and the calibration board in the
//! Vicon frame, lays out the board (a circle and a straight line of cavities), lists the
//! recordings (one per table orientation, plus verification), and sets the measurement model:
//! Vicon rate, noise and dropouts; encoder rate, resolution and clock offset; and optional
//! non-geometric effects (approach-dependent joint backlash, gravity-dependent compliance).
//!
//! Physics, sampled on a 1 kHz master clock. Both kinds of recording are motor-driven, the
//! contract's convention (`q_link = q_encoder - s * backlash / 2 + compliance * tau`, the link
//! lagging its motor): in a calibration recording the tool is placed exactly on the Cartesian
//! path into each cavity, so the *link* angles are the truth model's inverse kinematics of it;
//! each link's unloaded angle is that minus its gravity deflection, and its motor (what the
//! encoder reads) leads it by half the play in the direction of the link's last motion (a joint
//! that never moved has no lead; at a reversal the motor jumps across the play within one
//! 1 ms tick while the link stands still). In a verification recording the controller commands
//! the *motor* angles from the nominal model's inverse kinematics, the links follow through the
//! play and sag under gravity, and the tool lands where the truth model puts them. Moves follow the paper's Cartesian cubic (Eq. 3) with zero end
//! velocities, lifting out of one cavity and into the next.

pub mod closed_loop;
pub mod rng;
mod writers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::ik::{IkSettings, IkSolver};
use dhcal_core::robot::rpy_matrix;
use dhcal_core::session::{
    Board, Cavity, EncoderConfig, Encoders, ExtractSettings, FitSpec, NamedPoint, Recording, Session,
    SessionMarkers, TableSettings, Use, BOARD_SCHEMA, SESSION_SCHEMA,
};
use dhcal_core::{Error, Kinematics, Result, Robot};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// Schema tag of a scenario.
pub const SCENARIO_SCHEMA: &str = "dhcal.scenario/1";

/// The master clock of the simulation, Hz. Vicon and encoder rates must divide it.
pub const MASTER_RATE_HZ: u32 = 1000;

/// A rigid placement: translation, then `Rz(yaw) Ry(pitch) Rx(roll)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub xyz_m: [f64; 3],
    #[serde(default)]
    pub rpy_deg: [f64; 3],
}

impl Pose {
    pub(crate) fn rt(&self) -> (Matrix3<f64>, Vector3<f64>) {
        (
            rpy_matrix(Vector3::from(self.rpy_deg).map(f64::to_radians)),
            Vector3::from(self.xyz_m),
        )
    }
}

/// A circle of cavities on the board, board frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircleLayout {
    pub center_m: [f64; 2],
    pub radius_m: f64,
    pub count: usize,
}

/// A straight line of cavities on the board, board frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineLayout {
    pub from_m: [f64; 2],
    pub to_m: [f64; 2],
    pub count: usize,
}

/// The board: its cavity paths and its markers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardLayout {
    pub name: String,
    pub circle: Option<CircleLayout>,
    pub line: Option<LineLayout>,
    /// Board markers, board frame.
    pub markers: Vec<NamedPoint>,
}

/// The motion-capture system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViconSpec {
    pub rate_hz: u32,
    /// 1-sigma noise of each coordinate of each marker sample, m.
    pub noise_m: f64,
    /// Fraction of marker samples lost to gaps.
    #[serde(default)]
    pub dropout_fraction: f64,
    /// Mean length of a gap, frames.
    #[serde(default = "three")]
    pub dropout_mean_frames: f64,
}

fn three() -> f64 {
    3.0
}

/// The encoders and their log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderSpec {
    pub rate_hz: u32,
    /// Encoder clock minus Vicon clock, s.
    pub clock_offset_s: f64,
    pub joints: Vec<EncoderConfig>,
}

/// How the arm moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionSpec {
    /// Peak tool speed of a move, m/s.
    pub speed_m_s: f64,
    /// Shortest move, s.
    pub min_move_s: f64,
    /// Time in each cavity or at each target, s.
    pub dwell_s: f64,
    /// Still time at the start and end of a recording, s.
    pub settle_s: f64,
    /// Height the tool lifts out of a cavity between visits, m (along the board normal).
    pub lift_m: f64,
    /// Seed configuration that picks the inverse-kinematics branch, rad.
    pub ik_reference_rad: Vec<f64>,
    /// 1-sigma per-axis offset of the tool from a cavity's centre (the cavity's clearance), m.
    #[serde(default)]
    pub placement_sigma_m: f64,
    /// The both-sided protocol: the pre-approach points of a calibration recording's visits,
    /// cycled (visit k uses entry k mod the count). Empty: every visit comes straight down the
    /// board normal from `lift_m`, which drives the shoulder and elbow into every cavity the
    /// same way round, so their play cannot be told from their offsets.
    #[serde(default)]
    pub entries: Vec<Entry>,
}

/// Where the tool starts its straight entry into a cavity, relative to the cavity in the
/// cavity's own directions: `out_m` away from the robot (the cavity's horizontal direction from
/// the base's z axis, laid into the board plane), `up_m` along the board normal, `side_m` along
/// normal x out (counter-clockwise seen from above). Leaving is straight up by `lift_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    #[serde(default)]
    pub out_m: f64,
    pub up_m: f64,
    #[serde(default)]
    pub side_m: f64,
}

/// Non-geometric effects of the real arm.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    /// Total play of each joint's gear train, rad (approach-direction dependent).
    #[serde(default)]
    pub backlash_rad: Vec<f64>,
    /// Joint compliance, rad per N m of gravity torque.
    #[serde(default)]
    pub compliance_rad_per_nm: Vec<f64>,
    /// Payload at the tool point that gravity pulls on, kg.
    #[serde(default)]
    pub payload_kg: f64,
}

/// One simulated recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimRecording {
    pub name: String,
    #[serde(rename = "use")]
    pub use_: Use,
    #[serde(default)]
    pub orientation: Option<String>,
    /// Board placement in the robot base frame during this recording.
    pub board_pose: Pose,
    /// Calibration: cavity ids in visiting order (default: all, in board order).
    #[serde(default)]
    pub visits: Option<Vec<String>>,
    /// Verification: targets in the base frame, m.
    #[serde(default)]
    pub targets: Vec<NamedPoint>,
}

/// `dhcal.scenario/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub schema: String,
    pub name: String,
    pub seed: u64,
    /// Nominal `dhcal.robot/1` model the session names (relative to the scenario file).
    pub nominal: String,
    pub board: BoardLayout,
    /// Robot base frame in the Vicon frame.
    pub base_in_vicon: Pose,
    /// Base markers, robot base frame.
    pub base_markers: Vec<NamedPoint>,
    pub end_effector_marker: String,
    pub vicon: ViconSpec,
    pub encoders: EncoderSpec,
    pub motion: MotionSpec,
    #[serde(default)]
    pub effects: Effects,
    pub recordings: Vec<SimRecording>,
    pub fits: Vec<FitSpec>,
    #[serde(default)]
    pub extract: Option<ExtractSettings>,
    #[serde(default)]
    pub table: Option<TableSettings>,
    /// Closed-loop runs: ISO 9283 poses and a circle, commanded with several models.
    #[serde(default)]
    pub closed_loop: Option<closed_loop::ClosedLoopSpec>,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct Summary {
    pub files: Vec<PathBuf>,
    pub frames: usize,
}

/// The board document of a layout: circle cavities first (counter-clockwise from +x), then the
/// line, ids `c01`, `c02`, ...
pub fn board_doc(layout: &BoardLayout) -> Board {
    let mut cavities = Vec::new();
    let push = |p: [f64; 3], path: &str, cavities: &mut Vec<Cavity>| {
        cavities.push(Cavity {
            id: format!("c{:02}", cavities.len() + 1),
            position_m: p,
            path: Some(path.to_string()),
        })
    };
    if let Some(c) = &layout.circle {
        for k in 0..c.count {
            let a = std::f64::consts::TAU * k as f64 / c.count as f64;
            let p = [
                c.center_m[0] + c.radius_m * a.cos(),
                c.center_m[1] + c.radius_m * a.sin(),
                0.0,
            ];
            push(p.map(round_um), "circle", &mut cavities);
        }
    }
    if let Some(l) = &layout.line {
        for k in 0..l.count {
            let s = if l.count > 1 {
                k as f64 / (l.count - 1) as f64
            } else {
                0.0
            };
            let p = [
                l.from_m[0] + s * (l.to_m[0] - l.from_m[0]),
                l.from_m[1] + s * (l.to_m[1] - l.from_m[1]),
                0.0,
            ];
            push(p.map(round_um), "line", &mut cavities);
        }
    }
    Board {
        schema: BOARD_SCHEMA.into(),
        name: layout.name.clone(),
        cavity_sigma_m: 0.0,
        markers: layout.markers.clone(),
        cavities,
        provenance: None,
    }
}

/// Round to a micrometre, so written layouts read as the designer would write them.
fn round_um(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// A Cartesian path: a sequence of timed pieces, each a cubic from `p0` to `p1` with zero end
/// velocities (a dwell has `p0 == p1`).
struct Path3 {
    pieces: Vec<(f64, f64, Vector3<f64>, Vector3<f64>)>,
}

impl Path3 {
    fn new(start: Vector3<f64>) -> Self {
        Path3 {
            pieces: vec![(0.0, 0.0, start, start)],
        }
    }
    fn end(&self) -> (f64, Vector3<f64>) {
        let l = self.pieces.last().expect("non-empty");
        (l.1, l.3)
    }
    fn hold(&mut self, dt: f64) {
        let (t, p) = self.end();
        self.pieces.push((t, t + dt, p, p));
    }
    fn move_to(&mut self, p1: Vector3<f64>, m: &MotionSpec) {
        let (t, p0) = self.end();
        let d = (p1 - p0).norm();
        let dt = (1.5 * d / m.speed_m_s).max(m.min_move_s);
        self.pieces.push((t, t + dt, p0, p1));
    }
    /// Position at `t` (Eq. 3 with s(0) = p0, s(T) = p1, zero end velocities).
    fn at(&self, t: f64, hint: &mut usize) -> Vector3<f64> {
        while *hint + 1 < self.pieces.len() && t > self.pieces[*hint].1 {
            *hint += 1;
        }
        let (t0, t1, p0, p1) = self.pieces[*hint];
        if t1 <= t0 {
            return p1;
        }
        let s = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        p0 + (p1 - p0) * (3.0 * s * s - 2.0 * s * s * s)
    }
}

/// The play operator of a gear train with total play `b`: the driven side follows the driving
/// side `x` only once the play is taken up.
fn play(prev: f64, x: f64, b: f64) -> f64 {
    prev.clamp(x - 0.5 * b, x + 0.5 * b)
}

/// Gravity torque on each joint, N m: the truth model's link masses
/// ([`Kinematics::gravity_torques`], the contract's physics) plus a payload of `kg` at the tool
/// point (`J^T F`).
fn gravity_torque(kin: &Kinematics, q: &[f64], kg: f64) -> Vec<f64> {
    let mut tau = kin.gravity_torques(q);
    if kg != 0.0 {
        let (_, jac) = kin.joint_jacobian(q);
        let f = Vector3::new(0.0, 0.0, -9.81 * kg);
        for (t, p) in tau.iter_mut().zip((jac.transpose() * f).iter()) {
            *t += p;
        }
    }
    tau
}

/// A calibration recording's link motion smaller than this (rad, since the last one counted)
/// does not set the joint's direction of motion: a micrometre at the tool, far below the
/// encoder resolution, and above the inverse kinematics' own jitter.
const LINK_MOTION_EPS_RAD: f64 = 1e-6;

fn effect(v: &[f64], k: usize) -> f64 {
    v.get(k).copied().unwrap_or(0.0)
}

/// The commanded arm: the motors follow their commands exactly; the links follow the motors
/// through the gear play, then sag under gravity (compliance); the tool point is the truth
/// model's FK of the link angles.
pub(crate) struct Drive<'a> {
    kin: &'a Kinematics,
    effects: &'a Effects,
    prev: Option<Vec<f64>>,
}

impl<'a> Drive<'a> {
    pub(crate) fn new(kin: &'a Kinematics, effects: &'a Effects) -> Self {
        Drive {
            kin,
            effects,
            prev: None,
        }
    }

    /// The tool point when the motors are at `motor` (called once per master-clock tick).
    pub(crate) fn tip(&mut self, motor: &[f64]) -> Vector3<f64> {
        let e = self.effects;
        let dof = motor.len();
        let rigid: Vec<f64> = match &self.prev {
            None => motor.to_vec(),
            Some(prev) => (0..dof)
                .map(|j| play(prev[j], motor[j], effect(&e.backlash_rad, j)))
                .collect(),
        };
        let mut link = rigid.clone();
        for _ in 0..3 {
            let tau = gravity_torque(self.kin, &link, e.payload_kg);
            link = (0..dof)
                .map(|j| rigid[j] + effect(&e.compliance_rad_per_nm, j) * tau[j])
                .collect();
        }
        self.prev = Some(rigid);
        self.kin.position(&link)
    }
}

/// Joint-space trajectories of one recording on the master clock.
pub(crate) struct Motion {
    /// Motor-side joint values (what the encoders see), rad.
    pub(crate) motor: Vec<Vec<f64>>,
    /// Tool point of the truth model, base frame, m.
    pub(crate) tip: Vec<Vector3<f64>>,
}

fn input_err(file: &str, what: String) -> Error {
    Error::input(file, "scenario", what)
}

/// A cavity or target and the offset of its pre-approach point, base frame, m.
type Waypoint = (Vector3<f64>, Vector3<f64>);

fn simulate_motion(
    sc: &Scenario,
    truth: &Robot,
    nominal: &Robot,
    waypoints: &[Waypoint],
    lift: Vector3<f64>,
    use_: Use,
    file: &str,
) -> Result<Motion> {
    let m = &sc.motion;
    let mut path = Path3::new(waypoints[0].0 + waypoints[0].1);
    path.hold(m.settle_s);
    // Each waypoint with the offset of its pre-approach point; every exit is `lift`.
    for (i, (w, pre)) in waypoints.iter().enumerate() {
        if i > 0 {
            path.move_to(w + pre, m);
        }
        path.move_to(*w, m);
        path.hold(m.dwell_s);
        path.move_to(w + lift, m);
    }
    path.hold(m.settle_s);
    let (t_end, _) = path.end();
    let n = (t_end * f64::from(MASTER_RATE_HZ)).floor() as usize + 1;

    // Calibration: the truth model's IK gives the link angles; verification: the nominal
    // model's IK gives the commanded motor angles.
    let solver_model = if use_ == Use::Calibration { truth } else { nominal };
    // Each solve starts from the previous solution, which keeps the path on one branch.
    let ik = IkSolver::new(
        solver_model,
        IkSettings {
            tolerance_m: 1e-10,
            ..IkSettings::default()
        },
    );
    let kin_truth = Kinematics::new(truth);
    let dof = truth.dof();
    if m.ik_reference_rad.len() != dof {
        return Err(input_err(
            file,
            format!("motion.ik_reference_rad needs {dof} values"),
        ));
    }
    let e = &sc.effects;
    let mut q = m.ik_reference_rad.clone();
    let mut hint = 0;
    let mut motor = Vec::with_capacity(n);
    let mut tip = Vec::with_capacity(n);
    // Calibration: per joint, the sign of the link's last motion and where the link was when
    // it was last set.
    let mut side = vec![0.0_f64; dof];
    let mut last_link: Option<Vec<f64>> = None;
    let mut drive = Drive::new(&kin_truth, e);
    for k in 0..n {
        let t = k as f64 / f64::from(MASTER_RATE_HZ);
        let p = path.at(t, &mut hint);
        let sol = ik.solve_from(&p, &q);
        let err = sol.error_m;
        if err > 1e-6 {
            return Err(Error::Failed(format!(
                "{file}: the {} model cannot reach ({:.4}, {:.4}, {:.4}) m at t = {t:.3} s (error {:.2} mm)",
                if use_ == Use::Calibration {
                    "truth"
                } else {
                    "nominal"
                },
                p[0],
                p[1],
                p[2],
                err * 1e3
            )));
        }
        q = sol.joints;
        match use_ {
            Use::Calibration => {
                // The links are on the cavity path and the motors drive them (the contract's
                // motor-driven arm): each motor leads its unloaded link by half the play in the
                // direction of the link's last motion, so at a reversal the motor crosses the
                // play within one tick while the link stands still.
                let tau = gravity_torque(&kin_truth, &q, e.payload_kg);
                let unloaded: Vec<f64> = (0..dof)
                    .map(|j| q[j] - effect(&e.compliance_rad_per_nm, j) * tau[j])
                    .collect();
                let last = last_link.get_or_insert_with(|| unloaded.clone());
                for j in 0..dof {
                    let d = unloaded[j] - last[j];
                    if d.abs() > LINK_MOTION_EPS_RAD {
                        side[j] = d.signum();
                        last[j] = unloaded[j];
                    }
                }
                motor.push(
                    (0..dof)
                        .map(|j| unloaded[j] + side[j] * 0.5 * effect(&e.backlash_rad, j))
                        .collect(),
                );
                tip.push(kin_truth.position(&q));
            }
            Use::Verification => {
                tip.push(drive.tip(&q));
                motor.push(q.clone());
            }
        }
    }
    Ok(Motion { motor, tip })
}

/// The pre-approach offset of `entry` into the cavity at `p` (base frame) of a board with
/// normal `n`.
fn entry_offset(p: &Vector3<f64>, n: &Vector3<f64>, entry: &Entry) -> Vector3<f64> {
    let out = Vector3::new(p[0], p[1], 0.0);
    let out = out - n * n.dot(&out);
    let out = if out.norm() > 1e-9 {
        out.normalize()
    } else {
        Vector3::x()
    };
    out * entry.out_m + n * entry.up_m + n.cross(&out) * entry.side_m
}

/// Run the whole simulation; `scenario_path` resolves `nominal`. Writes into `out_dir`.
pub fn run(truth_path: &Path, scenario_path: &Path, out_dir: &Path) -> Result<Summary> {
    let truth = artefact::read_robot(truth_path)?;
    let sc_file = scenario_path.display().to_string();
    let sc: Scenario = artefact::read_json(scenario_path, SCENARIO_SCHEMA)?;
    let nominal_path = Session::resolve(scenario_path, &sc.nominal);
    let nominal_bytes = artefact::read_input(&nominal_path)?;
    let nominal = artefact::read_robot(&nominal_path)?;
    if nominal.dof() != truth.dof() {
        return Err(input_err(
            &sc_file,
            "nominal and truth models differ in joint count".into(),
        ));
    }
    check_scenario(&sc, &sc_file, truth.dof())?;
    if let Some(cl) = &sc.closed_loop {
        closed_loop::check(cl, &sc, &sc_file, truth.dof())?;
    }
    std::fs::create_dir_all(out_dir).map_err(|e| Error::output(out_dir, e))?;

    // The tool's placement scatter in a cavity is the cavity's uncertainty as the board states it.
    let board = Board {
        cavity_sigma_m: sc.motion.placement_sigma_m,
        ..board_doc(&sc.board)
    };
    let mut prov = Provenance::new("dhcal-simulate");
    prov.input_file("truth", truth_path)?;
    prov.input_file("scenario", scenario_path)?;
    prov.input_bytes("nominal", &nominal_path, &nominal_bytes);
    prov.parameters = serde_json::json!({ "seed": sc.seed, "master_rate_hz": MASTER_RATE_HZ });

    let mut files = Vec::new();
    let mut frames = 0;
    let mut rng = Rng::new(sc.seed);
    let mut recordings = Vec::new();
    for rec in &sc.recordings {
        for id in rec.visits.iter().flatten() {
            if !board.cavities.iter().any(|c| &c.id == id) {
                return Err(input_err(
                    &sc_file,
                    format!("recording {}: unknown cavity {id:?}", rec.name),
                ));
            }
        }
        recordings.push(Recording {
            name: rec.name.clone(),
            use_: rec.use_,
            orientation: rec.orientation.clone(),
            vicon: format!("{}/vicon.csv", rec.name),
            encoders: format!("{}/encoders.csv", rec.name),
            visits: match rec.use_ {
                Use::Calibration => rec
                    .visits
                    .clone()
                    .unwrap_or_else(|| board.cavities.iter().map(|c| c.id.clone()).collect()),
                Use::Verification => Vec::new(),
            },
            targets: rec.targets.clone(),
        });
    }
    // The session documents first: the raw recordings are then never older than session.json,
    // which is what make checks for a generated session.
    let prov_value = serde_json::to_value(&prov).map_err(|e| Error::Failed(e.to_string()))?;
    let session = Session {
        schema: SESSION_SCHEMA.into(),
        name: sc.name.clone(),
        robot: "robot.json".into(),
        board: "board.json".into(),
        markers: SessionMarkers {
            base: sc.base_markers.clone(),
            end_effector: sc.end_effector_marker.clone(),
        },
        encoders: Encoders {
            time_column: "time_s".into(),
            joints: sc.encoders.joints.clone(),
        },
        recordings,
        fits: sc.fits.clone(),
        extract: sc.extract.clone().unwrap_or_default(),
        table: sc.table.clone().unwrap_or_default(),
        closed_loop: sc.closed_loop.as_ref().map(closed_loop::session_section),
        provenance: Some(prov_value.clone()),
    };
    let board = Board {
        provenance: Some(prov_value),
        ..board
    };
    // Closed loop: the targets, and the scenario itself, which `--execute` reads again.
    let mut closed_loop_files = Vec::new();
    if let Some(cl) = &sc.closed_loop {
        let targets = closed_loop::targets(cl, &sc.motion.ik_reference_rad, &prov);
        closed_loop_files.push((closed_loop::TARGETS_FILE, artefact::to_json_bytes(&targets)?));
        closed_loop_files.push(("scenario.json", artefact::read_input(scenario_path)?));
    }
    for (name, bytes) in [
        ("session.json", artefact::to_json_bytes(&session)?),
        ("board.json", artefact::to_json_bytes(&board)?),
        ("robot.json", nominal_bytes.clone()),
        ("truth.robot.json", truth_doc(&truth, &sc.effects, truth_path)?),
    ]
    .into_iter()
    .chain(closed_loop_files)
    {
        let p = out_dir.join(name);
        artefact::write_atomic(&p, &bytes)?;
        files.push(p);
    }
    for rec in &sc.recordings {
        let (r_bb, t_bb) = rec.board_pose.rt();
        let to_base = |p: &[f64; 3]| r_bb * Vector3::from(*p) + t_bb;
        let (waypoints, lift): (Vec<Waypoint>, Vector3<f64>) = match rec.use_ {
            Use::Calibration => {
                let ids: Vec<String> = rec
                    .visits
                    .clone()
                    .unwrap_or_else(|| board.cavities.iter().map(|c| c.id.clone()).collect());
                let n = r_bb.column(2).into_owned();
                let lift = n * sc.motion.lift_m;
                let mut w = Vec::new();
                for (k, id) in ids.iter().enumerate() {
                    let c = board.cavities.iter().find(|c| &c.id == id).ok_or_else(|| {
                        input_err(&sc_file, format!("recording {}: unknown cavity {id:?}", rec.name))
                    })?;
                    let jitter =
                        Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sc.motion.placement_sigma_m;
                    let p = to_base(&c.position_m) + jitter;
                    let entries = &sc.motion.entries;
                    let pre = match entries.is_empty() {
                        true => lift,
                        false => entry_offset(&p, &n, &entries[k % entries.len()]),
                    };
                    w.push((p, pre));
                }
                (w, lift)
            }
            // Verification targets are entered the same way (straight down, a joint may reverse by
            // less than its play and leave its link inside the play, which no approach sign says).
            Use::Verification => {
                let n = Vector3::z();
                let lift = n * sc.motion.lift_m;
                let entries = &sc.motion.entries;
                (
                    rec.targets
                        .iter()
                        .enumerate()
                        .map(|(k, t)| {
                            let p = Vector3::from(t.position_m);
                            let pre = match entries.is_empty() {
                                true => lift,
                                false => entry_offset(&p, &n, &entries[k % entries.len()]),
                            };
                            (p, pre)
                        })
                        .collect(),
                    lift,
                )
            }
        };
        let motion = simulate_motion(&sc, &truth, &nominal, &waypoints, lift, rec.use_, &sc_file)?;
        let board_markers: Vec<(String, Vector3<f64>)> = board
            .markers
            .iter()
            .map(|mk| (mk.name.clone(), to_base(&mk.position_m)))
            .collect();
        let (written, n) = write_raw(
            &sc,
            &truth,
            &board_markers,
            &motion,
            &out_dir.join(&rec.name),
            &mut rng,
        )?;
        files.extend(written);
        frames += n;
    }
    Ok(Summary { files, frames })
}

/// The truth model as written for the report: the truth file as given, or, when the scenario
/// has backlash or compliance, the model with them as `backlash_deg` / `compliance_deg_per_nm`
/// of each movable link (the scenario's effects win over any in the file), so fitted play and
/// compliance can be compared against it.
fn truth_doc(truth: &Robot, e: &Effects, path: &Path) -> Result<Vec<u8>> {
    if e.backlash_rad
        .iter()
        .chain(&e.compliance_rad_per_nm)
        .all(|v| *v == 0.0)
    {
        return artefact::read_input(path);
    }
    let mut doc = truth.to_doc();
    let movable = doc
        .links
        .iter_mut()
        .filter(|l| l.joint != dhcal_core::JointKind::Fixed);
    for (j, l) in movable.enumerate() {
        let (b, c) = (effect(&e.backlash_rad, j), effect(&e.compliance_rad_per_nm, j));
        l.backlash_deg = (b > 0.0).then(|| b.to_degrees());
        l.compliance_deg_per_nm = (c > 0.0).then(|| c.to_degrees());
    }
    artefact::to_json_bytes(&doc)
}

/// Write one recording's raw files into `rec_dir`: `vicon.csv` (the board markers, given in the
/// base frame, the base markers and the end-effector marker on the truth tool point, all in the
/// Vicon frame with noise and dropouts) and `encoders.csv` (counts of the motor-side angles on
/// the encoder clock). Returns the files and the Vicon frame count.
pub(crate) fn write_raw(
    sc: &Scenario,
    truth: &Robot,
    board_markers: &[(String, Vector3<f64>)],
    motion: &Motion,
    rec_dir: &Path,
    rng: &mut Rng,
) -> Result<(Vec<PathBuf>, usize)> {
    let (r_vb, t_vb) = sc.base_in_vicon.rt();
    let mut files = Vec::new();
    let mut frames = 0;
    // Vicon: board, base and end-effector markers, in the Vicon frame.
    let mut names = Vec::new();
    let mut fixed = Vec::new();
    for (name, p) in board_markers {
        names.push(name.clone());
        fixed.push(Some(r_vb * p + t_vb));
    }
    for mk in &sc.base_markers {
        names.push(mk.name.clone());
        fixed.push(Some(r_vb * Vector3::from(mk.position_m) + t_vb));
    }
    names.push(sc.end_effector_marker.clone());
    fixed.push(None);
    let step = (MASTER_RATE_HZ / sc.vicon.rate_hz) as usize;
    std::fs::create_dir_all(rec_dir).map_err(|e| Error::output(rec_dir, e))?;
    let vicon_path = rec_dir.join("vicon.csv");
    let mut gaps = vec![false; names.len()];
    let p_end = 1.0 / sc.vicon.dropout_mean_frames.max(1.0);
    let p_start = if sc.vicon.dropout_fraction > 0.0 {
        sc.vicon.dropout_fraction * p_end / (1.0 - sc.vicon.dropout_fraction).max(1e-9)
    } else {
        0.0
    };
    let mut nexus = writers::NexusWriter::create(&vicon_path, sc.vicon.rate_hz, &names)?;
    let mut row = vec![None; names.len()];
    for (f, k) in (0..motion.tip.len()).step_by(step).enumerate() {
        for (i, base) in fixed.iter().enumerate() {
            let truth_p = base.unwrap_or_else(|| r_vb * motion.tip[k] + t_vb);
            gaps[i] = if gaps[i] {
                rng.uniform() >= p_end
            } else {
                rng.uniform() < p_start
            };
            let noisy = truth_p + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sc.vicon.noise_m;
            row[i] = (!gaps[i]).then_some(noisy);
        }
        nexus.frame(f as i64 + 1, &row)?;
        frames += 1;
    }
    nexus.commit()?;
    files.push(vicon_path);

    // Encoders: counts of the motor-side angles, on the encoder clock.
    let step = (MASTER_RATE_HZ / sc.encoders.rate_hz) as usize;
    let enc_path = rec_dir.join("encoders.csv");
    let cols: Vec<String> = sc.encoders.joints.iter().map(|j| j.column.clone()).collect();
    let kinds: Vec<dhcal_core::JointKind> = truth
        .links
        .iter()
        .map(|l| l.joint)
        .filter(|k| *k != dhcal_core::JointKind::Fixed)
        .collect();
    let mut enc = writers::EncoderWriter::create(&enc_path, "time_s", &cols)?;
    for k in (0..motion.motor.len()).step_by(step) {
        let t = k as f64 / f64::from(MASTER_RATE_HZ) + sc.encoders.clock_offset_s;
        let counts: Vec<i64> = sc
            .encoders
            .joints
            .iter()
            .zip(&motion.motor[k])
            .zip(&kinds)
            .map(|((cfg, q), kind)| cfg.encoder.counts(*q, *kind).round() as i64)
            .collect();
        enc.sample(t, &counts)?;
    }
    enc.commit()?;
    files.push(enc_path);
    Ok((files, frames))
}

fn check_scenario(sc: &Scenario, file: &str, dof: usize) -> Result<()> {
    for (what, rate) in [
        ("vicon.rate_hz", sc.vicon.rate_hz),
        ("encoders.rate_hz", sc.encoders.rate_hz),
    ] {
        if rate == 0 || MASTER_RATE_HZ % rate != 0 {
            return Err(Error::input(
                file,
                format!("field {what}"),
                format!("expected a rate that divides {MASTER_RATE_HZ} Hz, got {rate}"),
            ));
        }
    }
    if sc.encoders.joints.len() != dof {
        return Err(Error::input(
            file,
            "field encoders.joints",
            format!("expected {dof} entries"),
        ));
    }
    if sc.recordings.is_empty() {
        return Err(Error::input(
            file,
            "field recordings",
            "expected at least one recording",
        ));
    }
    for (i, r) in sc.recordings.iter().enumerate() {
        if r.use_ == Use::Verification && r.targets.is_empty() {
            return Err(Error::input(
                file,
                format!("field recordings[{i}].targets"),
                "expected targets",
            ));
        }
    }
    let mut by_name = BTreeMap::new();
    for r in &sc.recordings {
        if by_name.insert(r.name.clone(), ()).is_some() {
            return Err(Error::input(
                file,
                "field recordings",
                format!("{:?} appears twice", r.name),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo() -> (Scenario, Robot) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/demo");
        let sc: Scenario = artefact::read_json(&root.join("scenario.json"), SCENARIO_SCHEMA).unwrap();
        let truth = artefact::read_robot(&root.join("truth.robot.json")).unwrap();
        (sc, truth)
    }

    #[test]
    fn demo_board_has_the_papers_33_cavities() {
        let (sc, _) = demo();
        let b = board_doc(&sc.board);
        assert_eq!(b.cavities.len(), 33);
        assert_eq!(
            b.cavities
                .iter()
                .filter(|c| c.path.as_deref() == Some("circle"))
                .count(),
            21
        );
        assert_eq!(b.cavities[0].id, "c01");
        assert_eq!(b.cavities[32].id, "c33");
    }

    #[test]
    fn the_truth_model_reaches_every_verification_target() {
        let (sc, truth) = demo();
        let ik = IkSolver::new(&truth, IkSettings::default());
        for t in &sc.recordings[3].targets {
            let p = Vector3::from(t.position_m);
            let sol = ik.solve_from(&p, &sc.motion.ik_reference_rad);
            assert!(sol.error_m < 1e-9, "{}: {}", t.name, sol.error_m);
            assert!((Kinematics::new(&truth).position(&sol.joints) - p).norm() < 1e-9);
        }
    }

    #[test]
    fn play_takes_up_the_backlash_before_following() {
        let b = 0.01;
        // Driven side at rest at 0; the driver moves +0.004: inside the play, nothing moves.
        assert_eq!(play(0.0, 0.004, b), 0.0);
        // Driver at +0.02: the driven side trails by half the play.
        assert!((play(0.0, 0.02, b) - 0.015).abs() < 1e-15);
        // Reversing to +0.012: inside the play again, the driven side stays.
        assert!((play(0.015, 0.012, b) - 0.015).abs() < 1e-15);
    }

    #[test]
    fn gravity_torque_is_virtual_work() {
        let (_, truth) = demo();
        let kin = Kinematics::new(&truth);
        let q = [-0.6, -0.8, -0.3];
        // The payload's share (the links' own masses are Kinematics::gravity_torques').
        let links = kin.gravity_torques(&q);
        let tau: Vec<f64> = gravity_torque(&kin, &q, 1.0)
            .iter()
            .zip(&links)
            .map(|(t, l)| t - l)
            .collect();
        // Joint 1 turns about the vertical: gravity does no work on it.
        assert!(tau[0].abs() < 1e-9);
        // A small joint motion dq changes the potential energy by -tau . dq.
        let h = 1e-6;
        for j in 1..3 {
            let mut qp = q;
            qp[j] += h;
            let dz = kin.position(&qp)[2] - kin.position(&q)[2];
            assert!((tau[j] - (-9.81 * dz / h)).abs() < 1e-4, "joint {j}");
        }
    }
}
