//! The two human-written inputs of a calibration session: `session.json` (`dhcal.session/1`:
//! which robot model, board, recordings, encoders and markers make up a session) and
//! `board.json` (`dhcal.board/1`: the calibration board's markers and cavities in the board's own
//! frame). Both are read with the field path in every error, then checked for the cross
//! references serde cannot see (unknown recording in a fit, duplicate names, ...).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::encoder::Encoder;
use crate::error::{Error, Result};
use crate::names::first_repeat;

/// Schema tag of a session document.
pub const SESSION_SCHEMA: &str = "dhcal.session/1";
/// Schema tag of a board document.
pub const BOARD_SCHEMA: &str = "dhcal.board/1";

/// A named point, m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NamedPoint {
    /// Marker name (`Subject:Marker`) or cavity / target id.
    #[serde(alias = "id")]
    pub name: String,
    /// Position, m.
    pub position_m: [f64; 3],
}

/// One cavity of the board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cavity {
    pub id: String,
    /// Where the tool point sits when the tool is in the cavity, board frame, m.
    pub position_m: [f64; 3],
    /// Which path of the board the cavity belongs to (`circle`, `line`, ...), informative.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
}

/// `dhcal.board/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Board {
    pub schema: String,
    pub name: String,
    /// 1-sigma uncertainty of each cavity position in the board frame (machining), m.
    #[serde(default)]
    pub cavity_sigma_m: f64,
    /// Markers fixed to the board, board frame, m (at least three, not collinear).
    pub markers: Vec<NamedPoint>,
    pub cavities: Vec<Cavity>,
    /// Where the document came from, when a tool wrote it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<serde_json::Value>,
}

/// The markers a session relies on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionMarkers {
    /// Markers fixed to the robot base, with their positions in the robot base frame, m.
    pub base: Vec<NamedPoint>,
    /// The end-effector marker, which sits at the model's tool point.
    pub end_effector: String,
}

/// One joint's encoder in the session: which log column holds its counts, and its scale (the
/// fields of [`crate::encoder::Encoder`], shared with `dhcal.encoders/1` and a link's `encoder`:
/// `counts_per_rev`, `gear_ratio`, `zero_counts`, `sign`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    /// Link name of the joint (in `robot`).
    pub joint: String,
    /// CSV column holding this joint's counts.
    pub column: String,
    /// The scale from counts to the joint value.
    #[serde(flatten)]
    pub encoder: Encoder,
    /// Anything else: refused by [`Session::check`] (a misspelt `zero_counts` must not read as 0).
    #[serde(flatten, skip_serializing)]
    pub unknown: BTreeMap<String, serde_json::Value>,
}

/// The encoder log's layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Encoders {
    /// Column with the sample time on the encoder clock, s.
    #[serde(default = "time_col")]
    pub time_column: String,
    /// One entry per movable joint, in link order.
    pub joints: Vec<EncoderConfig>,
}

fn time_col() -> String {
    "time_s".into()
}

/// What a recording is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Use {
    /// The arm visits board cavities; the cavities are the measured positions.
    Calibration,
    /// The arm is commanded to targets; the end-effector marker is the measured position.
    Verification,
}

/// One recording: a Vicon export and an encoder log taken together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    /// Name, also the output folder (`out/<session>/<name>/`); `[A-Za-z0-9_-]+`.
    pub name: String,
    #[serde(rename = "use")]
    pub use_: Use,
    /// Table orientation during this recording (`normal`, `roll`, `pitch`), informative.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<String>,
    /// Vicon Nexus CSV export, relative to the session folder.
    pub vicon: String,
    /// Encoder log CSV, relative to the session folder.
    pub encoders: String,
    /// Calibration: the cavity ids in the order the arm visited them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub visits: Vec<String>,
    /// Verification: the commanded targets in the robot base frame, in visiting order, m.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub targets: Vec<NamedPoint>,
}

/// One identification run: which calibration recordings it pools, and which parameters it
/// frees or fixes beyond dhcal-fit's default set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitSpec {
    /// Name, also the output folder (`out/<session>/fit-<name>/`).
    pub name: String,
    pub recordings: Vec<String>,
    /// As dhcal-fit's `--free` (names or globs, e.g. `*.backlash_deg`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub free: Vec<String>,
    /// As dhcal-fit's `--fix`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fix: Vec<String>,
}

impl FitSpec {
    /// The dhcal-fit flags of this fit, each a shell word quoted for a make recipe.
    pub fn flags(&self) -> Vec<String> {
        let free = self.free.iter().map(|v| format!("--free '{v}'"));
        free.chain(self.fix.iter().map(|v| format!("--fix '{v}'")))
            .collect()
    }

    /// Every `free` / `fix` pattern must match a parameter of `robot` (the session's nominal
    /// model), so a typo never silently frees or fixes nothing; `i` is the fit's index.
    pub fn check_patterns(&self, i: usize, robot: &crate::Robot, file: &str) -> Result<()> {
        for (field, values) in [("free", &self.free), ("fix", &self.fix)] {
            for (k, v) in values.iter().enumerate() {
                if let Err(e) = crate::params::select(v, robot) {
                    return Err(Error::input(
                        file,
                        format!("field fits[{i}].{field}[{k}]"),
                        e.to_string(),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Dwell detection and pairing settings of `dhcal-extract`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtractSettings {
    /// A sample is static when every joint moves slower than this, rad/s.
    #[serde(default = "d_speed")]
    pub max_joint_speed_rad_s: f64,
    /// The end-effector marker is static when it moves slower than this, m/s.
    #[serde(default = "d_mspeed")]
    pub max_marker_speed_m_s: f64,
    /// A dwell lasts at least this long, s.
    #[serde(default = "d_min")]
    pub min_dwell_s: f64,
    /// Time cut off both ends of a dwell before averaging, s.
    #[serde(default = "d_trim")]
    pub trim_s: f64,
    /// A dwell farther than this from its cavity or target under the nominal model is an error, m.
    #[serde(default = "d_tol")]
    pub pair_tolerance_m: f64,
}

fn d_speed() -> f64 {
    0.002
}
fn d_mspeed() -> f64 {
    0.005
}
fn d_min() -> f64 {
    1.0
}
fn d_trim() -> f64 {
    0.2
}
fn d_tol() -> f64 {
    0.06
}

impl Default for ExtractSettings {
    fn default() -> Self {
        ExtractSettings {
            max_joint_speed_rad_s: d_speed(),
            max_marker_speed_m_s: d_mspeed(),
            min_dwell_s: d_min(),
            trim_s: d_trim(),
            pair_tolerance_m: d_tol(),
        }
    }
}

/// Registration settings of `dhcal-table`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableSettings {
    /// Largest accepted RMS residual of a rigid registration, m.
    #[serde(default = "d_res")]
    pub max_residual_m: f64,
}

fn d_res() -> f64 {
    0.001
}

impl Default for TableSettings {
    fn default() -> Self {
        TableSettings {
            max_residual_m: d_res(),
        }
    }
}

/// `dhcal.session/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Session {
    pub schema: String,
    pub name: String,
    /// Nominal `dhcal.robot/1` model, relative to the session folder.
    pub robot: String,
    /// `dhcal.board/1` layout, relative to the session folder.
    pub board: String,
    pub markers: SessionMarkers,
    pub encoders: Encoders,
    pub recordings: Vec<Recording>,
    pub fits: Vec<FitSpec>,
    #[serde(default)]
    pub extract: ExtractSettings,
    #[serde(default)]
    pub table: TableSettings,
    /// Closed-loop verification: runs commanded with the nominal and with calibrated models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<ClosedLoop>,
    /// Where the document came from, when a tool wrote it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<serde_json::Value>,
}

/// Closed-loop verification: the same targets (ISO 9283 poses and trajectories, a
/// `dhcal.targets/1` file) commanded through `dhcal-compensate` with several models, each run
/// executed on the arm and recorded like any other recording.
///
/// The protocol of a run, which the recording must follow (and `dhcal-simulate execute` does):
/// start at the last point target; `pose_cycles` times visit every point target in order, each
/// ending in a dwell; then for each trajectory in order: move to its first sample and dwell, then
/// `path_cycles` times run the trajectory's setpoints and dwell at its end (moving back to the
/// first sample and dwelling again between cycles when the trajectory is not closed). A setpoint
/// with a `pre_target_joints_rad` (a model with play) is reached through that point, without a
/// dwell there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoop {
    /// `dhcal.targets/1` document, relative to the session folder.
    pub targets: String,
    /// Cycles through the point targets (ISO 9283 `n`; at least 2).
    pub pose_cycles: usize,
    /// Runs of each trajectory (at least 2 when there are trajectories).
    #[serde(default)]
    pub path_cycles: usize,
    /// Trajectory setpoint rate of `dhcal-compensate`, Hz.
    #[serde(default = "d_rate")]
    pub rate_hz: f64,
    pub runs: Vec<ClosedLoopRun>,
}

fn d_rate() -> f64 {
    100.0
}

/// One closed-loop run: which model commanded it and where its recordings are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopRun {
    /// Name, also the output folder (`out/<session>/<name>/`); distinct from the recordings.
    pub name: String,
    /// The commanding model: `nominal`, the name of a fit of this session, or any label when
    /// `robot` names the model file.
    pub model: String,
    /// A `dhcal.robot/1` file outside the session's fits (e.g. a simulation's truth), relative
    /// to the session folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// Vicon Nexus CSV export, relative to the session folder.
    pub vicon: String,
    /// Encoder log CSV, relative to the session folder.
    pub encoders: String,
}

fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

impl Session {
    /// Read and check `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let s: Session = crate::artefact::read_json(path, SESSION_SCHEMA)?;
        s.check(&path.display().to_string())?;
        Ok(s)
    }

    /// Cross-reference checks.
    pub fn check(&self, file: &str) -> Result<()> {
        let mut names = BTreeSet::new();
        for (i, r) in self.recordings.iter().enumerate() {
            let at = |f: &str| format!("field recordings[{i}].{f}");
            if !valid_name(&r.name) {
                return Err(Error::input(
                    file,
                    at("name"),
                    "expected a name of letters, digits, '_' or '-'",
                ));
            }
            if !names.insert(r.name.clone()) {
                return Err(Error::input(
                    file,
                    at("name"),
                    format!("recording {:?} appears twice", r.name),
                ));
            }
            match r.use_ {
                Use::Calibration if r.visits.is_empty() => {
                    return Err(Error::input(
                        file,
                        at("visits"),
                        "a calibration recording needs its cavity visiting order",
                    ))
                }
                Use::Verification if r.targets.is_empty() => {
                    return Err(Error::input(
                        file,
                        at("targets"),
                        "a verification recording needs its targets",
                    ))
                }
                _ => {}
            }
        }
        if self.fits.is_empty() {
            return Err(Error::input(file, "field fits", "expected at least one fit"));
        }
        let mut fit_names = BTreeSet::new();
        for (i, f) in self.fits.iter().enumerate() {
            if !valid_name(&f.name) || !fit_names.insert(f.name.clone()) {
                return Err(Error::input(
                    file,
                    format!("field fits[{i}].name"),
                    "expected a unique name of letters, digits, '_' or '-'",
                ));
            }
            for (field, values) in [("free", &f.free), ("fix", &f.fix)] {
                if let Some(k) = values.iter().position(|v| !crate::pose_session::make_safe(v)) {
                    return Err(Error::input(
                        file,
                        format!("field fits[{i}].{field}[{k}]"),
                        format!(
                            "{:?}: expected a parameter name or glob without spaces, quotes, $ # % : or \\",
                            values[k]
                        ),
                    ));
                }
            }
            for (k, r) in f.recordings.iter().enumerate() {
                match self.recording(r) {
                    Some(rec) if rec.use_ == Use::Calibration => {}
                    _ => {
                        return Err(Error::input(
                            file,
                            format!("field fits[{i}].recordings[{k}]"),
                            format!("{r:?} is not a calibration recording of this session"),
                        ))
                    }
                }
            }
        }
        if let Some(cl) = &self.closed_loop {
            self.check_closed_loop(cl, file, &names)?;
        }
        self.check_thresholds(file)?;
        if self.markers.base.len() < 3 {
            return Err(Error::input(
                file,
                "field markers.base",
                "expected at least three base markers",
            ));
        }
        let base = &self.markers.base;
        if let Some((i, j)) = first_repeat(base.iter().map(|m| m.name.as_str())) {
            return Err(Error::input(
                file,
                format!("field markers.base[{j}].name"),
                format!(
                    "base marker {:?} appears twice: markers.base[{i}] at {} and markers.base[{j}] at {}; \
                     expected unique names (each names one marker of the recording)",
                    base[j].name,
                    xyz(&base[i].position_m),
                    xyz(&base[j].position_m)
                ),
            ));
        }
        if self.encoders.joints.is_empty() {
            return Err(Error::input(
                file,
                "field encoders.joints",
                "expected one entry per movable joint",
            ));
        }
        for (i, e) in self.encoders.joints.iter().enumerate() {
            e.encoder.validate(file, &format!("encoders.joints[{i}]"))?;
            if let Some(k) = e.unknown.keys().next() {
                return Err(Error::input(
                    file,
                    format!("field encoders.joints[{i}].{k}"),
                    "unknown field; expected joint, column, counts_per_rev, gear_ratio, zero_counts, sign",
                ));
            }
        }
        Ok(())
    }

    /// The numeric settings of `extract` and `table`, refused here where session.json is first
    /// read (a negative tolerance would otherwise surface later as a fault of the recordings).
    fn check_thresholds(&self, file: &str) -> Result<()> {
        let e = &self.extract;
        let t = &self.table;
        for (field, v, zero_ok, unit) in [
            (
                "extract.max_joint_speed_rad_s",
                e.max_joint_speed_rad_s,
                false,
                "rad/s",
            ),
            (
                "extract.max_marker_speed_m_s",
                e.max_marker_speed_m_s,
                false,
                "m/s",
            ),
            ("extract.min_dwell_s", e.min_dwell_s, false, "s"),
            ("extract.trim_s", e.trim_s, true, "s"),
            ("extract.pair_tolerance_m", e.pair_tolerance_m, false, "m"),
            ("table.max_residual_m", t.max_residual_m, false, "m"),
        ] {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                let range = if zero_ok { ">= 0" } else { "> 0" };
                return Err(Error::input(
                    file,
                    format!("field {field}"),
                    format!("expected a finite number of {unit} {range}, got {v}"),
                ));
            }
        }
        Ok(())
    }

    fn check_closed_loop(&self, cl: &ClosedLoop, file: &str, recordings: &BTreeSet<String>) -> Result<()> {
        if cl.pose_cycles < 2 {
            return Err(Error::input(
                file,
                "field closed_loop.pose_cycles",
                format!(
                    "expected at least 2 cycles (ISO 9283 repeatability), got {}",
                    cl.pose_cycles
                ),
            ));
        }
        if !(cl.rate_hz.is_finite() && cl.rate_hz > 0.0) {
            return Err(Error::input(
                file,
                "field closed_loop.rate_hz",
                format!("expected a positive rate in Hz, got {}", cl.rate_hz),
            ));
        }
        if cl.runs.is_empty() {
            return Err(Error::input(
                file,
                "field closed_loop.runs",
                "expected at least one run",
            ));
        }
        let mut names = BTreeSet::new();
        for (i, r) in cl.runs.iter().enumerate() {
            let at = |f: &str| format!("field closed_loop.runs[{i}].{f}");
            if !valid_name(&r.name) || r.name.starts_with("fit-") {
                return Err(Error::input(
                    file,
                    at("name"),
                    "expected a name of letters, digits, '_' or '-' not starting with \"fit-\"",
                ));
            }
            if recordings.contains(&r.name) || !names.insert(r.name.clone()) {
                return Err(Error::input(
                    file,
                    at("name"),
                    format!("{:?} is already the name of a recording or another run", r.name),
                ));
            }
            let known = r.model == "nominal" || self.fits.iter().any(|f| f.name == r.model);
            if r.robot.is_none() && !known {
                return Err(Error::input(
                    file,
                    at("model"),
                    format!(
                        "{:?} is neither \"nominal\" nor a fit of this session; name the model file in \"robot\"",
                        r.model
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The closed-loop section and its run called `name` (`file` names this session in errors).
    pub fn closed_loop_run(&self, file: &str, name: &str) -> Result<(&ClosedLoop, &ClosedLoopRun)> {
        let cl = self.closed_loop.as_ref().ok_or_else(|| {
            Error::input(
                file,
                "field closed_loop",
                "missing: the session has no closed-loop runs",
            )
        })?;
        let run = cl
            .runs
            .iter()
            .find(|r| r.name == name)
            .ok_or_else(|| Error::usage(format!("--run: {name:?} is not a closed-loop run of {file}")))?;
        Ok((cl, run))
    }

    /// The recording called `name`.
    pub fn recording(&self, name: &str) -> Option<&Recording> {
        self.recordings.iter().find(|r| r.name == name)
    }

    /// A session-relative path resolved against the folder of `session_path`.
    pub fn resolve(session_path: &Path, rel: &str) -> PathBuf {
        match session_path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.join(rel),
            _ => PathBuf::from(rel),
        }
    }
}

impl Board {
    /// Read and check `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let b: Board = crate::artefact::read_json(path, BOARD_SCHEMA)?;
        b.check(&path.display().to_string())?;
        Ok(b)
    }

    /// The checks of a layout the schema cannot make, `file` naming it in errors: a finite
    /// `cavity_sigma_m` of 0 m (the default: exact machining) or more, at least three markers,
    /// and no marker name or cavity id used twice (both entries named: a repeated name would
    /// pair one recorded marker with two layout points, showing only as a baffling
    /// registration residual).
    pub fn check(&self, file: &str) -> Result<()> {
        let sigma = self.cavity_sigma_m;
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(Error::input(
                file,
                "field cavity_sigma_m",
                format!(
                    "expected the cavities' 1-sigma machining uncertainty, a finite number of m >= 0 \
                     (0 when exact), got {sigma}"
                ),
            ));
        }
        if self.markers.len() < 3 {
            return Err(Error::input(
                file,
                "field markers",
                "expected at least three board markers",
            ));
        }
        let m = &self.markers;
        if let Some((i, j)) = first_repeat(m.iter().map(|m| m.name.as_str())) {
            return Err(Error::input(
                file,
                format!("field markers[{j}].name"),
                format!(
                    "marker {:?} appears twice: markers[{i}] at {} and markers[{j}] at {}; \
                     expected unique names (each names one marker of the recording)",
                    m[j].name,
                    xyz(&m[i].position_m),
                    xyz(&m[j].position_m)
                ),
            ));
        }
        let c = &self.cavities;
        if let Some((i, j)) = first_repeat(c.iter().map(|c| c.id.as_str())) {
            return Err(Error::input(
                file,
                format!("field cavities[{j}].id"),
                format!(
                    "cavity {:?} appears twice: cavities[{i}] at {} and cavities[{j}] at {}; \
                     expected unique ids",
                    c[j].id,
                    xyz(&c[i].position_m),
                    xyz(&c[j].position_m)
                ),
            ));
        }
        Ok(())
    }
}

/// A position for a message: `[x, y, z] m`.
fn xyz(p: &[f64; 3]) -> String {
    format!("[{}, {}, {}] m", p[0], p[1], p[2])
}
