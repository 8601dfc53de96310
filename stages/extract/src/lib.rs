//! dhcal-extract: static poses out of a recording, as `dhcal.observations/1`.
//!
//! The dwells are found in `joints.mcap` (every joint slower than a threshold for a minimum
//! time), trimmed at both ends and averaged. They are paired in order with the recording's
//! cavity visiting order (calibration) or its targets (verification), and every pair is checked
//! against the nominal model: a dwell whose nominal position is farther than the tolerance from
//! its cavity is an error naming the dwell's time and the cavity, as is a dwell too many or too
//! few.
//!
//! The end-effector marker, when a `mocap.mcap` is given, is averaged over the same dwells (a
//! calibration recording may lack it; a verification recording may not). The
//! encoder and Vicon clocks differ by an unknown offset, so the marker's own dwells are found
//! too and the offset is the median difference of the paired dwell midpoints. A calibration
//! point's measured position is its cavity (the paper's table method); a verification point's
//! is the marker, with every frame of the dwell kept (`frames_m`) so that `dhcal-verify` can give
//! the per-frame mean and confidence interval of the paper's Table 4.
//!
//! `--merge` pools observation files (ids are `<recording>/<cavity>` and so stay unique).

pub mod dwell;
mod run;

pub use run::{run_closed_loop, RunInputs};

use std::collections::BTreeMap;
use std::path::Path;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::cavities::{self, Cavities};
use dhcal_core::mcap_io::{JointMsg, MarkerMsg, Stream, StreamReader};
use dhcal_core::session::{ExtractSettings, Session, Use};
use dhcal_core::{Error, JointKind, Kinematics, Observation, Observations, Result};
use nalgebra::Vector3;
use serde_json::{json, Value};

use crate::dwell::Dwell;

/// The files of one extraction.
pub struct Inputs<'a> {
    pub session: &'a Path,
    pub recording: &'a str,
    pub robot: &'a Path,
    pub joints: &'a Path,
    pub cavities: &'a Path,
    pub mocap: Option<&'a Path>,
}

pub(crate) fn round_nano(v: f64) -> f64 {
    // To the nanometre / nanoradian: far below any measurement, and it keeps artefacts readable.
    (v * 1e9).round() / 1e9
}

fn mean_sd(rows: &[&[f64]]) -> (Vec<f64>, Vec<f64>) {
    let n = rows.len() as f64;
    let dim = rows[0].len();
    let mean: Vec<f64> = (0..dim)
        .map(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n)
        .collect();
    let sd: Vec<f64> = (0..dim)
        .map(|k| (rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt())
        .collect();
    (mean, sd)
}

/// The indices `[i0, i1]` of `times` inside a dwell trimmed by `trim` at both ends.
fn trimmed(times: &[f64], d: &Dwell, trim: f64) -> (usize, usize) {
    let (a, b) = (d.t0 + trim, d.t1 - trim);
    let i0 = times.partition_point(|t| *t < a);
    let i1 = times.partition_point(|t| *t <= b);
    (i0, i1)
}

/// A recording's joint samples (all in memory: a few doubles per sample, and dwell finding
/// needs look-ahead) and their dwells.
pub(crate) struct JointLog {
    pub(crate) times: Vec<f64>,
    /// Flat: `dof` joint values per sample.
    pub(crate) qs: Vec<f64>,
    pub(crate) dof: usize,
    pub(crate) dwells: Vec<Dwell>,
    pub(crate) file: String,
}

impl JointLog {
    pub(crate) fn read(path: &Path, robot: &dhcal_core::Robot, settings: &ExtractSettings) -> Result<Self> {
        let jfile = path.display().to_string();
        let reader: StreamReader<_, JointMsg> = StreamReader::open(path, Stream::Joints)?;
        let names = reader.names("joints")?;
        let movable: Vec<&str> = robot
            .links
            .iter()
            .filter(|l| l.joint != JointKind::Fixed)
            .map(|l| l.name.as_str())
            .collect();
        if names != movable {
            return Err(Error::input(
                &jfile,
                "channel /joints metadata field joints",
                format!("joints {names:?} do not match the movable links {movable:?} of the robot model"),
            ));
        }
        let mut times = Vec::new();
        let dof = movable.len();
        let mut qs: Vec<f64> = Vec::new();
        for item in reader {
            let (_, m) = item?;
            if m.joints_rad.len() != movable.len() {
                return Err(Error::input(
                    &jfile,
                    format!("sample at {} s", m.time_s),
                    format!("expected {} joint values", movable.len()),
                ));
            }
            times.push(m.time_s);
            qs.extend_from_slice(&m.joints_rad);
        }
        let rate = if times.len() > 1 {
            (times.len() - 1) as f64 / (times[times.len() - 1] - times[0])
        } else {
            1.0
        };
        let hw = ((0.05 * rate).round() as usize).max(1);
        let all_present = vec![true; times.len()];
        let dwells = dwell::find(
            &times,
            &qs,
            &all_present,
            dof,
            hw,
            settings.max_joint_speed_rad_s,
            settings.min_dwell_s,
        );
        Ok(JointLog {
            times,
            qs,
            dof,
            dwells,
            file: jfile,
        })
    }

    /// Mean and spread of the joints over dwell `k` (numbered from 1 in messages) trimmed by
    /// `trim` s at both ends.
    /// Also returns the number of samples averaged.
    pub(crate) fn dwell_mean(&self, k: usize, d: &Dwell, trim: f64) -> Result<(Vec<f64>, Vec<f64>, usize)> {
        let (i0, i1) = trimmed(&self.times, d, trim);
        if i1 <= i0 + 1 {
            return Err(Error::input(
                &self.file,
                format!("dwell {} at {:.2}-{:.2} s", k + 1, d.t0, d.t1),
                "too short once trimmed; expected a longer dwell",
            ));
        }
        let rows: Vec<&[f64]> = self.qs[i0 * self.dof..i1 * self.dof].chunks(self.dof).collect();
        let (mean, sd) = mean_sd(&rows);
        Ok((mean, sd, i1 - i0))
    }
}

/// Extract one recording.
pub fn run(inp: &Inputs, output: &Path) -> Result<()> {
    let mut all_inputs = vec![inp.session, inp.robot, inp.joints, inp.cavities];
    all_inputs.extend(inp.mocap);
    artefact::check_output_not_input(output, &all_inputs)?;
    let session = Session::read(inp.session)?;
    let sfile = inp.session.display().to_string();
    let (rec_idx, rec) = session
        .recordings
        .iter()
        .enumerate()
        .find(|(_, r)| r.name == inp.recording)
        .ok_or_else(|| Error::usage(format!("recording {:?} is not in {sfile}", inp.recording)))?;
    let robot = artefact::read_robot(inp.robot)?;
    let kin = Kinematics::new(&robot);
    let cav: Cavities = artefact::read_json(inp.cavities, cavities::SCHEMA)?;
    let cfile = inp.cavities.display().to_string();
    let settings = &session.extract;

    let log = JointLog::read(inp.joints, &robot, settings)?;
    let (times, qs, dof, dwells, jfile) = (&log.times, &log.qs, log.dof, &log.dwells, &log.file);

    // What the dwells should be, in order.
    if rec.use_ == Use::Calibration && cav.board.is_none() {
        return Err(Error::input(
            &cfile,
            "field board",
            "a base-only registration (dhcal-table --base-only) has no cavities; a calibration recording \
             needs the board's: register it with --board",
        ));
    }
    let expected: Vec<(String, Vector3<f64>, Option<f64>)> = match rec.use_ {
        Use::Calibration => rec
            .visits
            .iter()
            .enumerate()
            .map(|(k, id)| {
                let c = cav.cavities.iter().find(|c| &c.id == id).ok_or_else(|| {
                    Error::input(
                        &sfile,
                        format!("field recordings[{rec_idx}].visits[{k}]"),
                        format!("cavity {id:?} is not on the board of {cfile}"),
                    )
                })?;
                Ok((id.clone(), Vector3::from(c.position_m), Some(c.sigma_m)))
            })
            .collect::<Result<_>>()?,
        Use::Verification => rec
            .targets
            .iter()
            .map(|t| (t.name.clone(), Vector3::from(t.position_m), None))
            .collect(),
    };
    let list = |ds: &[Dwell]| {
        ds.iter()
            .map(|d| format!("{:.2}-{:.2}", d.t0, d.t1))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if dwells.len() != expected.len() {
        return Err(Error::input(
            jfile,
            "dwells",
            format!(
                "found {} dwells (at {} s on the encoder clock) but recording {:?} visits {} {}: a dwell \
                 is missing or extra (thresholds: {} rad/s for at least {} s)",
                dwells.len(),
                list(dwells),
                rec.name,
                expected.len(),
                if rec.use_ == Use::Calibration {
                    "cavities"
                } else {
                    "targets"
                },
                settings.max_joint_speed_rad_s,
                settings.min_dwell_s
            ),
        ));
    }

    // The end-effector marker, in the base frame, with the clock offset to the encoders.
    let marker = match inp.mocap {
        Some(p) => read_marker(p, &session, &cav, &cfile, settings, dwells, rec.use_)?,
        None if rec.use_ == Use::Verification => {
            return Err(Error::usage(
                "a verification recording needs --mocap (the end-effector marker)",
            ))
        }
        None => None,
    };

    let mut points = Vec::new();
    for (k, (d, (id, pos, sigma))) in dwells.iter().zip(&expected).enumerate() {
        let (q, spread, samples) = log.dwell_mean(k, d, settings.trim_s)?;
        let nominal = kin.position(&q);
        let off = (nominal - pos).norm();
        if off > settings.pair_tolerance_m {
            return Err(Error::input(
                jfile,
                format!("dwell {} at {:.2}-{:.2} s (encoder clock)", k + 1, d.t0, d.t1),
                format!(
                    "the nominal model puts this pose {:.1} mm from {} {id:?}, more than the tolerance of {:.1} mm: \
                     is the visiting order right?",
                    off * 1e3,
                    if rec.use_ == Use::Calibration { "cavity" } else { "target" },
                    settings.pair_tolerance_m * 1e3
                ),
            ));
        }
        // Approach direction of each joint: the sign of its motion into the dwell.
        let before = times.partition_point(|t| *t < d.t0 - 0.3).min(d.first);
        let qb = &qs[before * dof..(before + 1) * dof];
        let approach: Vec<i32> = qb.iter().zip(&q).map(|(a, b)| (b - a).signum() as i32).collect();
        let mut extra = BTreeMap::new();
        extra.insert("recording".into(), json!(rec.name));
        extra.insert("samples".into(), json!(samples));
        extra.insert(
            "joint_spread_rad".into(),
            json!(spread.iter().map(|v| round_nano(*v)).collect::<Vec<_>>()),
        );
        extra.insert("dwell_s".into(), json!([round_nano(d.t0), round_nano(d.t1)]));
        extra.insert("approach".into(), json!(approach));
        let mut position = *pos;
        let mut sigma_m = *sigma;
        if let Some(mk) = &marker {
            let frames = mk.dwell_frames(
                d,
                k,
                settings.trim_s,
                &session.markers.end_effector,
                &inp.mocap.expect("mocap").display().to_string(),
            )?;
            let rows: Vec<&[f64]> = frames.iter().map(|p| p.as_slice()).collect();
            let (m, sd) = mean_sd(&rows);
            let m = Vector3::new(m[0], m[1], m[2]);
            extra.insert(
                "marker_m".into(),
                json!(m.iter().map(|v| round_nano(*v)).collect::<Vec<_>>()),
            );
            extra.insert("marker_frames".into(), json!(frames.len()));
            if rec.use_ == Use::Verification {
                position = m;
                let s = (sd.iter().map(|v| v * v).sum::<f64>() / 3.0).sqrt() / (frames.len() as f64).sqrt();
                sigma_m = Some(s.max(1e-9));
                extra.insert("target_m".into(), json!(pos.iter().copied().collect::<Vec<_>>()));
                let fr: Vec<Value> = frames.iter().map(|p| json!(p.map(round_nano))).collect();
                extra.insert("frames_m".into(), Value::Array(fr));
            }
        }
        points.push(Observation {
            id: format!("{}/{id}", rec.name),
            joints_rad: q.iter().map(|v| round_nano(*v)).collect(),
            position_m: position.map(round_nano).into(),
            sigma_m: sigma_m.filter(|s| *s > 0.0),
            extra,
        });
    }

    let mut inputs = vec![
        ("session", inp.session),
        ("robot", inp.robot),
        ("joints", inp.joints),
        ("cavities", inp.cavities),
    ];
    inputs.extend(inp.mocap.map(|m| ("mocap", m)));
    let (mut prov, mut params) = provenance(&inputs, settings)?;
    params["recording"] = json!(rec.name);
    params["use"] = json!(rec.use_);
    if let Some(mk) = &marker {
        params["clock_offset_s"] = json!(round_nano(mk.offset_s));
    }
    prov.parameters = params;
    let mut doc = Observations::new(points);
    doc.extra.insert(
        "provenance".into(),
        serde_json::to_value(&prov).expect("provenance"),
    );
    artefact::write_json_atomic(output, &doc)
}

/// The provenance of an extraction from `inputs` (role, file), and its parameters so far: the
/// session's extraction settings.
pub(crate) fn provenance(
    inputs: &[(&str, &Path)],
    settings: &ExtractSettings,
) -> Result<(Provenance, Value)> {
    let mut prov = Provenance::new("dhcal-extract");
    for (role, path) in inputs {
        prov.input_file(role, path)?;
    }
    let params = serde_json::to_value(settings).map_err(|e| Error::Failed(e.to_string()))?;
    Ok((prov, params))
}

/// The end-effector marker track in the base frame and the encoder-minus-Vicon clock offset.
pub(crate) struct MarkerTrack {
    pub(crate) times: Vec<f64>,
    pub(crate) pos: Vec<Option<Vector3<f64>>>,
    pub(crate) offset_s: f64,
}

impl MarkerTrack {
    /// The index range of the frames from `t0` to `t1` on the encoder clock.
    pub(crate) fn range(&self, t0: f64, t1: f64) -> std::ops::Range<usize> {
        let (a, b) = (t0 - self.offset_s, t1 - self.offset_s);
        self.times.partition_point(|t| *t < a)..self.times.partition_point(|t| *t <= b)
    }

    /// The positions seen during dwell `k` (0-based) with `trim_s` cut from both ends; fewer
    /// than three is an input error naming the marker file, the marker and the dwell.
    pub(crate) fn dwell_frames(
        &self,
        d: &Dwell,
        k: usize,
        trim_s: f64,
        marker: &str,
        file: &str,
    ) -> Result<Vec<[f64; 3]>> {
        let frames = self.frames(d.t0 + trim_s, d.t1 - trim_s);
        if frames.len() < 3 {
            return Err(Error::input(
                file,
                format!(
                    "marker {marker} during dwell {} ({:.2}-{:.2} s encoder clock)",
                    k + 1,
                    d.t0,
                    d.t1
                ),
                format!("seen in {} frames; expected at least 3", frames.len()),
            ));
        }
        Ok(frames)
    }

    /// The positions seen from `t0` to `t1` on the encoder clock.
    pub(crate) fn frames(&self, t0: f64, t1: f64) -> Vec<[f64; 3]> {
        self.pos[self.range(t0, t1)]
            .iter()
            .flatten()
            .map(|p| (*p).into())
            .collect()
    }
}

pub(crate) fn read_marker(
    path: &Path,
    session: &Session,
    cav: &Cavities,
    cfile: &str,
    settings: &dhcal_core::session::ExtractSettings,
    joint_dwells: &[Dwell],
    use_: Use,
) -> Result<Option<MarkerTrack>> {
    let file = path.display().to_string();
    let base = cav.registration("base").ok_or_else(|| {
        Error::input(
            cfile,
            "field registrations",
            "no registration from the base frame",
        )
    })?;
    let reader: StreamReader<_, MarkerMsg> = StreamReader::open(path, Stream::Markers)?;
    let names = reader.names("markers")?;
    let ee = &session.markers.end_effector;
    // A calibration recording does not need the end-effector marker (the cavities are the
    // measurement), so one without it is fine; a verification recording cannot do without.
    if use_ == Use::Calibration && !names.iter().any(|n| n == ee) {
        return Ok(None);
    }
    let col = names.iter().position(|n| n == ee).ok_or_else(|| {
        Error::input(
            &file,
            format!("marker {ee}"),
            format!(
                "missing: the recording has no end-effector marker {ee:?} (it has {})",
                names.join(", ")
            ),
        )
    })?;
    let mut times = Vec::new();
    let mut pos = Vec::new();
    for item in reader {
        let (_, m) = item?;
        times.push(m.time_s);
        pos.push(
            m.positions_m
                .get(col)
                .copied()
                .flatten()
                .map(|p| base.inverse_apply(&Vector3::from(p))),
        );
    }
    if use_ == Use::Calibration && pos.iter().all(Option::is_none) {
        return Ok(None);
    }
    let rate = if times.len() > 1 {
        (times.len() - 1) as f64 / (times[times.len() - 1] - times[0])
    } else {
        1.0
    };
    let values: Vec<f64> = pos
        .iter()
        .flat_map(|p| p.map(|v| [v[0], v[1], v[2]]).unwrap_or([0.0; 3]))
        .collect();
    let present: Vec<bool> = pos.iter().map(Option::is_some).collect();
    let hw = ((0.25 * rate).round() as usize).max(1);
    let md = dwell::find(
        &times,
        &values,
        &present,
        3,
        hw,
        settings.max_marker_speed_m_s,
        settings.min_dwell_s,
    );
    if md.len() != joint_dwells.len() {
        return Err(Error::input(
            &file,
            format!("marker {ee}"),
            format!(
                "found {} end-effector dwells but {} joint dwells, so the Vicon and encoder clocks cannot be \
                 aligned (threshold {} m/s for at least {} s)",
                md.len(),
                joint_dwells.len(),
                settings.max_marker_speed_m_s,
                settings.min_dwell_s
            ),
        ));
    }
    let mut diffs: Vec<f64> = joint_dwells
        .iter()
        .zip(&md)
        .map(|(j, m)| j.mid() - m.mid())
        .collect();
    diffs.sort_by(f64::total_cmp);
    let offset_s = diffs[diffs.len() / 2];
    if let Some(bad) = diffs.iter().find(|d| (*d - offset_s).abs() > 0.3) {
        return Err(Error::input(
            &file,
            format!("marker {ee}"),
            format!(
                "the end-effector dwells do not line up with the joint dwells (clock offsets {:.2} and {:.2} s)",
                offset_s, bad
            ),
        ));
    }
    Ok(Some(MarkerTrack { times, pos, offset_s }))
}

/// Pool observation files into one (points in file order).
pub fn merge(inputs: &[&Path], output: &Path) -> Result<()> {
    artefact::check_output_not_input(output, inputs)?;
    let mut points = Vec::new();
    let mut prov = Provenance::new("dhcal-extract");
    let mut seen = BTreeMap::new();
    for (k, p) in inputs.iter().enumerate() {
        let o = artefact::read_observations(p, None)?;
        for (i, pt) in o.points.into_iter().enumerate() {
            if seen.insert(pt.id.clone(), ()).is_some() {
                return Err(Error::input(
                    p,
                    format!("field points[{i}].id"),
                    format!(
                        "id {:?} is already in an earlier file; expected unique ids",
                        pt.id
                    ),
                ));
            }
            points.push(pt);
        }
        prov.input_file(&format!("observations[{k}]"), p)?;
    }
    prov.parameters = json!({ "merge": true });
    let mut doc = Observations::new(points);
    doc.extra.insert(
        "provenance".into(),
        serde_json::to_value(&prov).expect("provenance"),
    );
    artefact::write_json_atomic(output, &doc)
}
