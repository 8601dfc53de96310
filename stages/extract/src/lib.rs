//! dhcal-extract: static poses out of a recording, as `dhcal.observations/1`.
//!
//! The dwells are found in `joints.mcap` (every joint slower than a threshold for a minimum
//! time), trimmed at both ends and averaged. They are paired in order with the recording's
//! cavity visiting order (calibration) or its targets (verification), and every pair is checked
//! against the nominal model: a dwell whose nominal position is farther than the tolerance from
//! its cavity is an error naming the dwell's time and the cavity, as is a dwell too many or too
//! few. A dwell touching the first or last sample is the arm's rest before or after the visits
//! when there is one dwell too many at that end ([`dwell::match_count`]): it is dropped, with a
//! note on stderr. A visiting order naming a cavity twice is refused.
//!
//! Neighbouring cavities are closer together than the nominal model's error, so the tolerance
//! cannot see two visits swapped. That error is systematic and smooth over the board, though:
//! with the median error of the recording's pairs taken off, every dwell must be nearest its
//! own cavity of all the board's, or the visiting order is refused naming the visit, the
//! cavity it is nearest to and both distances.
//!
//! The end-effector marker, when a `mocap.mcap` is given, is averaged over the same dwells (a
//! calibration recording may lack it; a verification recording may not). The
//! encoder and Vicon clocks differ by an unknown offset, so the marker's own dwells are found
//! too and the offset is the median difference of the paired dwell midpoints. A calibration
//! point's measured position is its cavity (the paper's table method); a verification point's
//! is the marker, with every frame of the dwell kept (`frames_m`) so that `dhcal-verify` can give
//! the per-frame mean and confidence interval of the paper's Table 4.
//!
//! Every point, calibration or verification, carries `approach`: per joint the sign (-1, 0, +1)
//! of its last significant motion up to the dwell, for a backlash model `q_link = q_encoder -
//! s * backlash / 2` ([`approach`]: a motion is significant above the larger of 12 x the
//! joint's encoder noise and 2 mrad; a joint keeps its sign through dwells it stood still in,
//! and is 0 until it first moves that much).
//!
//! `--merge` pools observation files (ids are `<recording>/<cavity>` and so stay unique).

pub mod approach;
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

use crate::dwell::{Count, Dwell};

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
    /// Each joint's floor of significant motion ([`approach::MIN_MOTION_RAD`] or, prismatic,
    /// [`approach::MIN_MOTION_M`]).
    pub(crate) min_motion: Vec<f64>,
}

impl JointLog {
    pub(crate) fn read(path: &Path, robot: &dhcal_core::Robot, settings: &ExtractSettings) -> Result<Self> {
        let jfile = path.display().to_string();
        let reader: StreamReader<_, JointMsg> = StreamReader::open(path, Stream::Joints)?;
        let names = reader.names("joints")?;
        let links: Vec<&dhcal_core::Link> = robot
            .links
            .iter()
            .filter(|l| l.joint != JointKind::Fixed)
            .collect();
        let movable: Vec<&str> = links.iter().map(|l| l.name.as_str()).collect();
        let min_motion = links
            .iter()
            .map(|l| match l.joint {
                JointKind::Prismatic => approach::MIN_MOTION_M,
                _ => approach::MIN_MOTION_RAD,
            })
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
            min_motion,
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

/// Dwell times for messages: `t0-t1, ...`, s.
pub(crate) fn list_dwells(ds: &[Dwell]) -> String {
    ds.iter()
        .map(|d| format!("{:.2}-{:.2}", d.t0, d.t1))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What [`dwell::match_count`] dropped from `all`, the `noun`s (`dwell`) found in `file` with
/// times on `clock`, for the note on stderr; `None` when nothing was.
fn edge_note(
    file: &str,
    all: &[Dwell],
    (first, last): (bool, bool),
    noun: &str,
    clock: &str,
) -> Option<String> {
    let at = |d: &Dwell, end: &str| format!("{:.2}-{:.2} s ({end})", d.t0, d.t1);
    let parts: Vec<String> = [
        first.then(|| at(&all[0], "at the recording's start")),
        last.then(|| at(&all[all.len() - 1], "at its end")),
    ]
    .into_iter()
    .flatten()
    .collect();
    let plural = if parts.len() > 1 { "s" } else { "" };
    (!parts.is_empty()).then(|| {
        format!(
            "the {noun}{plural} at {} of {file} ({clock})",
            parts.join(" and ")
        )
    })
}

/// Where a series of dwells came from, for [`visits`]' note and errors: the file, the place in
/// it, what one dwell is called (`dwell`, `end-effector dwell`) and the clock of its times.
pub(crate) struct DwellSource<'a> {
    pub file: &'a str,
    pub place: &'a str,
    pub noun: &'a str,
    pub clock: &'a str,
}

/// The dwells of `all` that are visits when `expected` are ([`dwell::match_count`]), with the
/// note on the edge dwells dropped as the arm's rest; otherwise the error at `src`: that which
/// end is the rest cannot be told (`wanted` says what was expected), or `mismatch`.
pub(crate) fn visits<'d>(
    all: &'d [Dwell],
    expected: usize,
    src: &DwellSource,
    wanted: impl FnOnce() -> String,
    mismatch: impl FnOnce() -> String,
) -> Result<(&'d [Dwell], Option<String>)> {
    match dwell::match_count(all, expected) {
        Count::Match {
            keep,
            dropped_first,
            dropped_last,
        } => Ok((
            &all[keep],
            edge_note(src.file, all, (dropped_first, dropped_last), src.noun, src.clock),
        )),
        Count::Ambiguous => Err(ambiguous_edges(src.file, src.place, all, &wanted(), src.clock)),
        Count::Mismatch => Err(Error::input(src.file, src.place, mismatch())),
    }
}

/// Print the one line saying which edge dwells were dropped as the arm's rest before or after
/// the visits of `what` (`recording "normal"`), if any.
pub(crate) fn say_dropped(what: &str, joints: Option<String>, marker: Option<String>) {
    let parts: Vec<String> = [joints, marker].into_iter().flatten().collect();
    if !parts.is_empty() {
        eprintln!(
            "dhcal-extract: note: {what}: dropped {}: the arm's rest before or after the visits (a dwell touching \
             an end of the recording, one more than the visits), not a visit",
            parts.join(", and ")
        );
    }
}

/// One dwell too many of `dwells` (found in `file`, times on `clock`) with both the first and
/// the last at an end of the recording: which one is the rest cannot be told.
fn ambiguous_edges(file: &str, place: &str, dwells: &[Dwell], expected: &str, clock: &str) -> Error {
    let (a, b) = (&dwells[0], &dwells[dwells.len() - 1]);
    Error::input(
        file,
        place,
        format!(
            "found {} dwells (at {} s on the {clock}) but {expected}: one is extra, and both the first \
             ({:.2}-{:.2} s, at the recording's start) and the last ({:.2}-{:.2} s, at its end) may be the rest \
             before or after the visits, so which one is not a visit cannot be told; expected rest at one end only \
             or at both: cut the rest off the recording's start, or record until the arm has left its last visit",
            dwells.len(),
            list_dwells(dwells),
            a.t0,
            a.t1,
            b.t0,
            b.t1
        ),
    )
}

/// The median of `v` (the mean of the middle pair for an even count), 0 when it is empty.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Where the order check puts one dwell: the nearest cavity other than its own (an index into
/// the cavities) and the distances to both, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Nearest {
    pub(crate) other: usize,
    pub(crate) own_m: f64,
    pub(crate) other_m: f64,
}

/// The visiting-order check of a calibration recording. `nominal[k]` is the nominal model's
/// position of dwell `k`, `own[k]` the index in `cavities` (one board pose) of the cavity it is
/// paired with. The nominal model's error (position minus cavity) is systematic and smooth
/// over the board, and can exceed half the distance between cavities, so the component-wise
/// median of the pairs' errors is taken off every position first; a right pairing leaves each
/// dwell nearest its own cavity, while a swap shows as an error the others do not share.
/// Returns that median and, per dwell, the nearest other cavity (`other_m` is infinite when
/// there is none).
pub(crate) fn order_check(
    nominal: &[Vector3<f64>],
    own: &[usize],
    cavities: &[Vector3<f64>],
) -> (Vector3<f64>, Vec<Nearest>) {
    let errors: Vec<Vector3<f64>> = nominal.iter().zip(own).map(|(x, &i)| x - cavities[i]).collect();
    let median = Vector3::from_fn(|c, _| median(errors.iter().map(|e| e[c]).collect()));
    let nearest = nominal
        .iter()
        .zip(own)
        .map(|(x, &i)| {
            let p = x - median;
            let (other, other_m) = cavities
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(j, c)| (j, (p - c).norm()))
                .fold(
                    (usize::MAX, f64::INFINITY),
                    |best, c| if c.1 < best.1 { c } else { best },
                );
            Nearest {
                other,
                own_m: (p - cavities[i]).norm(),
                other_m,
            }
        })
        .collect();
    (median, nearest)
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
    let (times, qs, jfile) = (&log.times, &log.qs, &log.file);

    // What the dwells should be, in order.
    if rec.use_ == Use::Calibration && cav.board.is_none() {
        return Err(Error::input(
            &cfile,
            "field board",
            "a base-only registration (dhcal-table --base-only) has no cavities; a calibration recording \
             needs the board's: register it with --board",
        ));
    }
    let visit_field = |k: usize| format!("field recordings[{rec_idx}].visits[{k}]");
    // (id, position, sigma, index in the cavities of a calibration recording)
    let expected: Vec<(String, Vector3<f64>, Option<f64>, usize)> = match rec.use_ {
        Use::Calibration => rec
            .visits
            .iter()
            .enumerate()
            .map(|(k, id)| {
                let i = cav.cavities.iter().position(|c| &c.id == id).ok_or_else(|| {
                    Error::input(
                        &sfile,
                        visit_field(k),
                        format!("cavity {id:?} is not on the board of {cfile}"),
                    )
                })?;
                let c = &cav.cavities[i];
                Ok((id.clone(), Vector3::from(c.position_m), Some(c.sigma_m), i))
            })
            .collect::<Result<_>>()?,
        Use::Verification => rec
            .targets
            .iter()
            .map(|t| (t.name.clone(), Vector3::from(t.position_m), None, usize::MAX))
            .collect(),
    };
    let what = if rec.use_ == Use::Calibration {
        "cavities"
    } else {
        "targets"
    };
    let (dwells, joint_note) = visits(
        &log.dwells,
        expected.len(),
        &DwellSource {
            file: jfile,
            place: "dwells",
            noun: "dwell",
            clock: "encoder clock",
        },
        || format!("recording {:?} visits {} {what}", rec.name, expected.len()),
        || {
            format!(
                "found {} dwells (at {} s on the encoder clock) but recording {:?} visits {} {what}: a dwell \
                 is missing or extra (thresholds: {} rad/s for at least {} s)",
                log.dwells.len(),
                list_dwells(&log.dwells),
                rec.name,
                expected.len(),
                settings.max_joint_speed_rad_s,
                settings.min_dwell_s
            )
        },
    )?;

    // After the count (a visit too many is named as such), before any pairing.
    if rec.use_ == Use::Calibration {
        if let Some((j, k)) = dhcal_core::names::first_repeat(&rec.visits) {
            let id = &rec.visits[k];
            return Err(Error::input(
                &sfile,
                visit_field(k),
                format!(
                    "cavity {id:?} is visited twice, at visits[{j}] and visits[{k}]; expected each cavity once \
                     in the visiting order"
                ),
            ));
        }
    }

    // The end-effector marker, in the base frame, with the clock offset to the encoders.
    let marker = match inp.mocap {
        Some(p) => read_marker(p, &session, &cav, &cfile, settings, dwells, rec.use_),
        None if rec.use_ == Use::Verification => Err(Error::usage(
            "a verification recording needs --mocap (the end-effector marker)",
        )),
        None => Ok(None),
    };
    let marker_note = match &marker {
        Ok(Some(m)) => m.edge_note.clone(),
        _ => None,
    };
    say_dropped(&format!("recording {:?}", rec.name), joint_note, marker_note);
    let marker = marker?;

    // Every dwell's mean joints, each checked against its cavity or target under the nominal model.
    let mut means = Vec::with_capacity(dwells.len());
    for (k, (d, (id, pos, _, _))) in dwells.iter().zip(&expected).enumerate() {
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
        means.push((q, spread, samples, nominal));
    }
    // The tolerance cannot see two neighbouring cavities swapped (they are closer together than
    // the nominal model's error): every dwell must also be nearer its own cavity than any other
    // once that error, systematic over a recording, is taken off.
    if rec.use_ == Use::Calibration {
        let nominal: Vec<Vector3<f64>> = means.iter().map(|m| m.3).collect();
        let own: Vec<usize> = expected.iter().map(|e| e.3).collect();
        let board: Vec<Vector3<f64>> = cav.cavities.iter().map(|c| Vector3::from(c.position_m)).collect();
        let (median, nearest) = order_check(&nominal, &own, &board);
        let wrong = nearest.iter().filter(|n| n.other_m <= n.own_m).count();
        if let Some((k, n)) = nearest.iter().enumerate().find(|(_, n)| n.other_m <= n.own_m) {
            let (d, id) = (&dwells[k], &expected[k].0);
            return Err(Error::input(
                &sfile,
                visit_field(k),
                format!(
                    "dwell {} at {:.2}-{:.2} s (encoder clock) is paired with cavity {id:?} but is nearer cavity {:?}: \
                     {:.1} mm from it and {:.1} mm from {id:?} once the nominal model's median error over the \
                     recording's {} dwells ({:.1}, {:.1}, {:.1}) mm is taken off ({wrong} of the {} dwells are nearer \
                     another cavity than their own); check the visiting order in {sfile}",
                    k + 1,
                    d.t0,
                    d.t1,
                    cav.cavities[n.other].id,
                    n.other_m * 1e3,
                    n.own_m * 1e3,
                    dwells.len(),
                    median[0] * 1e3,
                    median[1] * 1e3,
                    median[2] * 1e3,
                    dwells.len()
                ),
            ));
        }
    }

    // The approach of every joint into every dwell: the sign of its last significant motion
    // up to the dwell's last averaged sample (approach.rs).
    let approaches = {
        let spreads: Vec<&[f64]> = means.iter().map(|m| m.1.as_slice()).collect();
        let at: Vec<usize> = dwells
            .iter()
            .map(|d| trimmed(times, d, settings.trim_s).1 - 1)
            .collect();
        approach::signs(qs, &at, &approach::thresholds(&spreads, &log.min_motion))
    };

    let mut points = Vec::new();
    for (k, (d, ((id, pos, sigma, _), ((q, spread, samples, _), approach)))) in dwells
        .iter()
        .zip(expected.iter().zip(means.into_iter().zip(approaches)))
        .enumerate()
    {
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
    /// The end-effector dwells dropped at the ends of the recording (its rest), for the note.
    pub(crate) edge_note: Option<String>,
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

/// How far one pair's midpoint difference may be from the median of them all, s: more is a
/// joint dwell paired with the wrong end-effector dwell (they are 1 s or more apart). Backlash
/// delays the tool behind the joints (the tip starts moving only once the play is taken up,
/// up to about 0.12 s later), and the marker's dwells are found with a wider speed window, so
/// the differences spread by a tenth of a second or two about the median.
pub(crate) const MAX_PAIR_SHIFT_S: f64 = 0.3;

/// The encoder-minus-Vicon clock offset from the joint dwells and the end-effector dwells
/// paired in order (equal counts): the median of the differences of their midpoints, s (0
/// with no dwells). A lag of the tool behind the joints common to every dwell is part of every
/// difference and so of the median, whatever its size (the dwells' frames are then taken where
/// the tool is still); a difference more than [`MAX_PAIR_SHIFT_S`] from the median is
/// `Err((median, that difference))`, the one farthest off.
pub(crate) fn clock_offset(joint: &[Dwell], marker: &[Dwell]) -> std::result::Result<f64, (f64, f64)> {
    let mut diffs: Vec<f64> = joint.iter().zip(marker).map(|(j, m)| j.mid() - m.mid()).collect();
    if diffs.is_empty() {
        return Ok(0.0); // no visits: nothing to align
    }
    diffs.sort_by(f64::total_cmp);
    // Of an even count, the upper of the middle pair (an offset of one pair's, as it always was).
    let offset_s = diffs[diffs.len() / 2];
    match diffs
        .iter()
        .copied()
        .max_by(|a, b| (a - offset_s).abs().total_cmp(&(b - offset_s).abs()))
    {
        Some(bad) if (bad - offset_s).abs() > MAX_PAIR_SHIFT_S => Err((offset_s, bad)),
        _ => Ok(offset_s),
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
    let thresholds = format!(
        "threshold {} m/s for at least {} s",
        settings.max_marker_speed_m_s, settings.min_dwell_s
    );
    let place = format!("marker {ee}");
    let (md, edge_note) = visits(
        &md,
        joint_dwells.len(),
        &DwellSource {
            file: &file,
            place: &place,
            noun: "end-effector dwell",
            clock: "Vicon clock",
        },
        || {
            format!(
                "there are {} joint dwells to align the Vicon and encoder clocks with ({thresholds})",
                joint_dwells.len()
            )
        },
        || {
            format!(
                "found {} end-effector dwells but {} joint dwells, so the Vicon and encoder clocks cannot be \
                 aligned ({thresholds})",
                md.len(),
                joint_dwells.len(),
            )
        },
    )?;
    let offset_s = clock_offset(joint_dwells, md).map_err(|(offset_s, bad)| {
        Error::input(
            &file,
            format!("marker {ee}"),
            format!(
                "the end-effector dwells do not line up with the joint dwells (clock offsets {offset_s:.2} and \
                 {bad:.2} s, more than {MAX_PAIR_SHIFT_S} s apart)"
            ),
        )
    })?;
    Ok(Some(MarkerTrack {
        times,
        pos,
        offset_s,
        edge_note,
    }))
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A 5 x 4 grid of cavities 20 mm apart and the nominal positions of dwells at them under a
    /// nominal model off by about 13 mm (more than half the spacing) with a smooth gradient.
    fn board() -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let cavities: Vec<Vector3<f64>> = (0..20)
            .map(|i| Vector3::new(0.40 + 0.02 * (i % 5) as f64, -0.28 + 0.02 * (i / 5) as f64, 0.03))
            .collect();
        let p0 = cavities[0];
        let nominal = cavities
            .iter()
            .map(|c| c + Vector3::new(0.006, 0.011, 0.002) + 0.04 * (c - p0))
            .collect();
        (cavities, nominal)
    }

    #[test]
    fn a_right_order_passes_though_the_nominal_error_exceeds_half_the_spacing() {
        let (cavities, nominal) = board();
        let own: Vec<usize> = (0..20).collect();
        // Without the correction, some dwells are nearer a neighbour than their own cavity.
        let raw_wrong = (0..20)
            .filter(|&k| {
                (0..20)
                    .any(|j| j != k && (nominal[k] - cavities[j]).norm() < (nominal[k] - cavities[k]).norm())
            })
            .count();
        assert!(raw_wrong > 0, "the test board must need the correction");
        let (median, nearest) = order_check(&nominal, &own, &cavities);
        assert!((median - Vector3::new(0.006 + 0.04 * 0.04, 0.011 + 0.04 * 0.03, 0.002)).norm() < 1e-3);
        for (k, n) in nearest.iter().enumerate() {
            assert!(n.other_m - n.own_m > 0.015, "dwell {k}: {n:?}");
            assert_ne!(n.other, k);
        }
    }

    #[test]
    fn two_swapped_pairs_are_nearer_each_other() {
        let (cavities, nominal) = board();
        let mut own: Vec<usize> = (0..20).collect();
        own.swap(0, 1);
        own.swap(12, 17);
        let (_, nearest) = order_check(&nominal, &own, &cavities);
        let wrong: Vec<usize> = (0..20)
            .filter(|&k| nearest[k].other_m <= nearest[k].own_m)
            .collect();
        assert_eq!(wrong, [0, 1, 12, 17]);
        // Dwell 0 sits at cavity 0 but is paired with cavity 1.
        assert_eq!(nearest[0].other, 0);
        assert!(
            nearest[0].own_m > 0.015 && nearest[0].other_m < 0.005,
            "{:?}",
            nearest[0]
        );
    }

    /// Dwells of 2 s every 3 s from `t0`, with `shift[k]` added to the end of dwell `k`.
    fn dwells_at(t0: f64, shift: &[f64]) -> Vec<Dwell> {
        shift
            .iter()
            .enumerate()
            .map(|(k, s)| Dwell {
                first: 0,
                last: 0,
                t0: t0 + 3.0 * k as f64,
                t1: t0 + 3.0 * k as f64 + 2.0 + s,
                at_start: false,
                at_end: false,
            })
            .collect()
    }

    #[test]
    fn a_systematic_tool_lag_with_jitter_still_aligns_the_clocks() {
        // Encoder clock = Vicon clock + 3.217 s; the tool's dwells lag the joints' by 0.12 s
        // (both ends) and by up to 0.15 s more at their end (backlash at a reversal).
        let jitter = [0.0, 0.15, 0.02, 0.0, 0.11, 0.15, 0.0, 0.07];
        let joints = dwells_at(10.0, &[0.0; 8]);
        let marker = dwells_at(10.0 - 3.217 + 0.12, &jitter);
        let offset = clock_offset(&joints, &marker).expect("aligned");
        assert!((offset - (3.217 - 0.12 - 0.5 * 0.02)).abs() < 1e-9, "{offset}");
        // The same with a lag of 0.15 s and the jitter at every other dwell.
        let marker = dwells_at(10.0 - 3.217 + 0.15, &[0.0, 0.15, 0.0, 0.15, 0.0, 0.15, 0.0]);
        let offset = clock_offset(&joints[..7], &marker).expect("aligned");
        assert!((offset - (3.217 - 0.15)).abs() < 1e-9, "{offset}");
        // A dwell paired with the wrong one (a second off) is refused, naming it.
        let mut wrong = dwells_at(10.0 - 3.217 + 0.12, &jitter);
        wrong[5].t0 += 1.0;
        wrong[5].t1 += 1.0;
        let (median, bad) = clock_offset(&joints, &wrong).unwrap_err();
        assert!(
            (median - (3.217 - 0.12 - 0.5 * 0.02)).abs() < 1e-9
                && (bad - (3.217 - 1.12 - 0.075)).abs() < 1e-9
        );
        assert_eq!(clock_offset(&[], &[]), Ok(0.0));
    }

    #[test]
    fn the_median_of_an_even_count_is_the_middle_pair_mean() {
        let cavities = [Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let nominal = [Vector3::new(0.1, 0.0, 0.0), Vector3::new(1.3, 0.0, 0.0)];
        let (median, nearest) = order_check(&nominal, &[0, 1], &cavities);
        assert!((median - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-12);
        assert!((nearest[0].own_m - 0.1).abs() < 1e-12 && (nearest[0].other_m - 1.1).abs() < 1e-12);
        // A board of one cavity has no other to be nearer.
        let (_, one) = order_check(&nominal[..1], &[0], &cavities[..1]);
        assert!(one[0].other_m.is_infinite());
    }
}
