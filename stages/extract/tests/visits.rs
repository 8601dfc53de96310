//! dhcal-extract end to end on synthetic recordings of the paper's arm: a 5 x 4 board of
//! cavities 20 mm apart, dwells at joints the nominal model puts 13 mm or so from their cavity
//! (a smooth, systematic error, as a real arm's), written as joints.mcap (and mocap.mcap with
//! the end-effector marker) and run through the real binary. A right visiting order passes;
//! swapped visits and a cavity visited twice are refused, naming the visits; the arm's rest at
//! the start and end of a recording is dropped with one note on stderr, in calibration and in a
//! closed-loop run, while an extra dwell between visits, or rest that cannot be told from the
//! last visit, is still refused. A tool lagging the joints (backlash) still pairs its dwells
//! with theirs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_core::artefact::{self, Provenance};
use dhcal_core::cavities::{BaseCavity, Cavities, Registration, SCHEMA as CAVITIES_SCHEMA};
use dhcal_core::ik::{IkSettings, IkSolver, IkStatus};
use dhcal_core::mcap_io::{self, JointMsg, MarkerMsg, Stream};
use dhcal_core::setpoints::{Setpoint, SetpointsDoc, SetpointsSummary, SETPOINTS_SCHEMA};
use dhcal_core::Kinematics;
use dhcal_testkit::{paper_arm_path, Arm, Scratch};
use nalgebra::Vector3;
use serde_json::{json, Value};

/// Encoder samples per second, and the seconds a visit's dwell and a move last.
const RATE_HZ: f64 = 200.0;
const VICON_HZ: f64 = 100.0;
const HOLD_S: f64 = 2.0;
const MOVE_S: f64 = 1.0;
/// Rest at an end of a recording, s.
const REST_S: f64 = 3.0;
/// Vicon clock = encoder clock - this, s.
const CLOCK_OFFSET_S: f64 = 0.4;

/// The board: cavity ids, their positions in the base frame, and the joints of a dwell in each.
struct Rig {
    dir: Scratch,
    kin: Kinematics,
    ids: Vec<String>,
    cavities: Vec<Vector3<f64>>,
    joints: Vec<Vec<f64>>,
    home: Vec<f64>,
}

impl Rig {
    fn new(name: &str) -> Rig {
        let dir = Scratch::new(&format!("extract-visits-{name}"));
        // The paper's arm, Table 2 (the demo's nominal model).
        std::fs::copy(paper_arm_path(Arm::Nominal), dir.join("robot.json")).unwrap();
        let robot = artefact::read_robot(&dir.join("robot.json")).unwrap();
        let kin = Kinematics::new(&robot);
        let ik = IkSolver::new(&robot, IkSettings::default());
        let cavities: Vec<Vector3<f64>> = (0..20)
            .map(|i| Vector3::new(0.40 + 0.02 * (i % 5) as f64, -0.28 + 0.02 * (i / 5) as f64, 0.03))
            .collect();
        // The nominal model is off by about 13 mm, varying smoothly over the board.
        let nominal_error = |c: &Vector3<f64>| Vector3::new(0.006, 0.011, 0.002) + 0.04 * (c - cavities[0]);
        let mut start = vec![-0.55, -0.91, -0.04];
        let joints: Vec<Vec<f64>> = cavities
            .iter()
            .map(|c| {
                let sol = ik.solve_from(&(c + nominal_error(c)), &start);
                assert_eq!(sol.status, IkStatus::Converged, "{c}");
                start = sol.joints.clone();
                sol.joints
            })
            .collect();
        let home = vec![joints[7][0], joints[7][1] + 0.3, joints[7][2] - 0.2];
        let ids = (1..=20).map(|i| format!("c{i:02}")).collect();
        let rig = Rig {
            dir,
            kin,
            ids,
            cavities,
            joints,
            home,
        };
        rig.write_cavities(true);
        rig
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// cavities.json (identity registrations: the Vicon frame is the base frame), or with
    /// `board` false a base-only registration (a closed-loop run's base.json).
    fn write_cavities(&self, board: bool) {
        let identity = |from: &str| Registration {
            from: from.into(),
            to: "vicon".into(),
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            rpy_deg: [0.0; 3],
            translation_m: [0.0; 3],
            rms_residual_m: 0.0,
            residuals_m: BTreeMap::new(),
        };
        let doc = Cavities {
            schema: CAVITIES_SCHEMA.into(),
            frame: "base".into(),
            board: board.then(|| "synthetic-board".into()),
            registrations: if board {
                vec![identity("board"), identity("base")]
            } else {
                vec![identity("base")]
            },
            markers: BTreeMap::new(),
            cavities: if board {
                self.ids
                    .iter()
                    .zip(&self.cavities)
                    .map(|(id, c)| BaseCavity {
                        id: id.clone(),
                        position_m: (*c).into(),
                        sigma_m: 1e-4,
                    })
                    .collect()
            } else {
                Vec::new()
            },
            provenance: Provenance::new("test"),
        };
        let name = if board { "cavities.json" } else { "base.json" };
        std::fs::write(self.path(name), artefact::to_json_bytes(&doc).unwrap()).unwrap();
    }

    fn index(&self, id: &str) -> usize {
        self.ids.iter().position(|i| i == id).unwrap()
    }
}

/// How a synthetic recording begins and ends, and whether the arm pauses between two visits.
#[derive(Clone, Copy)]
struct Shape {
    /// Rest at home before the first move.
    lead_rest: bool,
    tail: Tail,
    /// Stop half-way between visit `k` and `k + 1` for a dwell's time.
    pause_after: Option<usize>,
}

#[derive(Clone, Copy, PartialEq)]
enum Tail {
    /// The recording stops while the arm moves home.
    Moving,
    /// The arm goes home and rests there.
    Rest,
    /// The recording stops during the last visit's dwell.
    AtLastVisit,
}

const PLAIN: Shape = Shape {
    lead_rest: false,
    tail: Tail::Moving,
    pause_after: None,
};
const RESTING: Shape = Shape {
    lead_rest: true,
    tail: Tail::Rest,
    pause_after: None,
};

/// A motion: pieces `(t0, t1, from, to)` (a hold when from == to), smooth moves.
struct Motion(Vec<(f64, f64, Vec<f64>, Vec<f64>)>);

impl Motion {
    /// Visit the joints `stops` in order, shaped by `shape`, from time 1 s.
    fn new(home: &[f64], stops: &[&[f64]], shape: Shape) -> Motion {
        let mut pieces = Vec::new();
        let mut t = 1.0;
        let mut at = home.to_vec();
        let piece = |pieces: &mut Vec<_>, t: &mut f64, from: &[f64], to: &[f64], s: f64| {
            pieces.push((*t, *t + s, from.to_vec(), to.to_vec()));
            *t += s;
        };
        if shape.lead_rest {
            piece(&mut pieces, &mut t, &at, &at, REST_S);
        }
        for (k, q) in stops.iter().enumerate() {
            if shape.pause_after.is_some_and(|p| p + 1 == k) {
                let mid: Vec<f64> = at.iter().zip(*q).map(|(a, b)| 0.5 * (a + b)).collect();
                piece(&mut pieces, &mut t, &at, &mid, 0.5 * MOVE_S);
                piece(&mut pieces, &mut t, &mid, &mid, HOLD_S);
                piece(&mut pieces, &mut t, &mid, q, 0.5 * MOVE_S);
            } else {
                piece(&mut pieces, &mut t, &at, q, MOVE_S);
            }
            piece(&mut pieces, &mut t, q, q, HOLD_S);
            at = q.to_vec();
        }
        match shape.tail {
            Tail::Moving => {
                // Cut 60 % of the way home, at speed.
                let part: Vec<f64> = at.iter().zip(home).map(|(a, h)| a + 0.5 * (h - a)).collect();
                piece(&mut pieces, &mut t, &at, &part, 0.5 * MOVE_S);
            }
            Tail::Rest => {
                piece(&mut pieces, &mut t, &at, home, MOVE_S);
                piece(&mut pieces, &mut t, home, home, REST_S);
            }
            Tail::AtLastVisit => {}
        }
        Motion(pieces)
    }

    /// The tool's motion when it lags the joints by `lag` s, and leaves the `k`th hold
    /// `extra(k)` s later still (backlash: at a reversal the tip starts only once the play is
    /// taken up), arriving with the joints (plus `lag`).
    fn lagging(&self, lag: f64, extra: impl Fn(usize) -> f64) -> Motion {
        let (mut holds, mut delay) = (0, 0.0);
        let pieces = self
            .0
            .iter()
            .map(|(t0, t1, a, b)| {
                let (mut s0, mut s1) = (t0 + lag, t1 + lag);
                if a == b {
                    delay = extra(holds);
                    s1 += delay;
                    holds += 1;
                } else {
                    s0 += delay;
                    delay = 0.0;
                }
                (s0, s1, a.clone(), b.clone())
            })
            .collect();
        Motion(pieces)
    }

    fn end(&self) -> f64 {
        self.0.last().unwrap().1
    }

    fn at(&self, t: f64) -> Vec<f64> {
        let i = self.0.partition_point(|p| p.1 < t).min(self.0.len() - 1);
        let (t0, t1, a, b) = &self.0[i];
        let u = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let s = 0.5 * (1.0 - (std::f64::consts::PI * u).cos());
        a.iter().zip(b).map(|(a, b)| a + s * (b - a)).collect()
    }

    fn write_joints(&self, path: &Path) {
        let meta = BTreeMap::from([("joints".to_string(), r#"["j1","j2","j3"]"#.to_string())]);
        let mut w = mcap_io::create_file(path, Stream::Joints, &meta, &Provenance::new("test")).unwrap();
        let n = ((self.end() - 1.0) * RATE_HZ).floor() as usize;
        for i in 0..=n {
            let t = 1.0 + i as f64 / RATE_HZ;
            let msg = JointMsg {
                time_s: t,
                joints_rad: self.at(t),
                counts: None,
            };
            w.write(mcap_io::time_ns(t), &msg).unwrap();
        }
        w.finish().unwrap().commit().unwrap();
    }

    /// The end-effector marker at the nominal model's position, on the Vicon clock.
    fn write_mocap(&self, kin: &Kinematics, path: &Path) {
        let meta = BTreeMap::from([("markers".to_string(), r#"["Robot:TCP"]"#.to_string())]);
        let mut w = mcap_io::create_file(path, Stream::Markers, &meta, &Provenance::new("test")).unwrap();
        let (t0, t1) = (1.0 - CLOCK_OFFSET_S, self.end() - CLOCK_OFFSET_S);
        let n = ((t1 - t0) * VICON_HZ).floor() as usize;
        for i in 0..=n {
            let t = t0 + i as f64 / VICON_HZ;
            let p = kin.position(&self.at(t + CLOCK_OFFSET_S));
            let msg = MarkerMsg {
                frame: i as i64 + 1,
                sub_frame: 0,
                time_s: t,
                positions_m: vec![Some(p.into())],
            };
            w.write(mcap_io::time_ns(t), &msg).unwrap();
        }
        w.finish().unwrap().commit().unwrap();
    }
}

/// A session with one calibration recording `rec` visiting `visits`, and `extra` merged in.
fn write_session(dir: &Path, name: &str, visits: &[&str], extra: Value) -> PathBuf {
    let enc = |j: &str, c: &str| json!({"joint": j, "column": c, "counts_per_rev": 16384.0});
    let mut s = json!({
        "schema": "dhcal.session/1",
        "name": "synthetic",
        "robot": "robot.json",
        "board": "board.json",
        "markers": {
            "base": [
                {"name": "Robot:B1", "position_m": [0.1, 0.1, 0.0]},
                {"name": "Robot:B2", "position_m": [-0.1, 0.1, 0.0]},
                {"name": "Robot:B3", "position_m": [0.0, -0.12, 0.02]}
            ],
            "end_effector": "Robot:TCP"
        },
        "encoders": {"joints": [enc("j1", "j1_counts"), enc("j2", "j2_counts"), enc("j3", "j3_counts")]},
        "recordings": [
            {"name": "rec", "use": "calibration", "vicon": "rec/vicon.csv", "encoders": "rec/encoders.csv",
             "visits": visits}
        ],
        "fits": [{"name": "f", "recordings": ["rec"]}]
    });
    if let Value::Object(m) = extra {
        s.as_object_mut().unwrap().extend(m);
    }
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_vec_pretty(&s).unwrap()).unwrap();
    path
}

struct Outcome {
    code: Option<i32>,
    stderr: String,
    output: Option<Value>,
}

fn run(args: &[(&str, &Path)], output: &Path) -> Outcome {
    let _ = std::fs::remove_file(output);
    let mut c = Command::new(env!("CARGO_BIN_EXE_dhcal-extract"));
    for (flag, value) in args {
        c.arg(flag).arg(value);
    }
    let o = c.arg("--output").arg(output).output().unwrap();
    Outcome {
        code: o.status.code(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        output: std::fs::read(output)
            .ok()
            .map(|b| serde_json::from_slice(&b).unwrap()),
    }
}

/// Extract recording `rec` of `session` from `joints` (and `mocap`).
fn extract(rig: &Rig, session: &Path, joints: &Path, mocap: Option<&Path>) -> Outcome {
    let (robot, cavities) = (rig.path("robot.json"), rig.path("cavities.json"));
    let mut args: Vec<(&str, &Path)> = vec![
        ("--session", session),
        ("--recording", Path::new("rec")),
        ("--robot", &robot),
        ("--joints", joints),
        ("--cavities", &cavities),
    ];
    args.extend(mocap.map(|m| ("--mocap", m)));
    run(&args, &rig.path("observations.json"))
}

/// The arm visiting `order` (cavity ids) shaped by `shape`.
fn motion(rig: &Rig, order: &[&str], shape: Shape) -> Motion {
    let stops: Vec<&[f64]> = order
        .iter()
        .map(|id| rig.joints[rig.index(id)].as_slice())
        .collect();
    Motion::new(&rig.home, &stops, shape)
}

/// Record the arm visiting `order` (cavity ids) shaped by `shape`: joints.mcap, and
/// mocap.mcap when `mocap`.
fn record(rig: &Rig, name: &str, order: &[&str], shape: Shape, mocap: bool) -> (PathBuf, Option<PathBuf>) {
    let motion = motion(rig, order, shape);
    let joints = rig.path(&format!("{name}.joints.mcap"));
    motion.write_joints(&joints);
    let m = mocap.then(|| {
        let p = rig.path(&format!("{name}.mocap.mcap"));
        motion.write_mocap(&rig.kin, &p);
        p
    });
    (joints, m)
}

fn ids(out: &Value) -> Vec<String> {
    out["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["id"].as_str().unwrap().to_string())
        .collect()
}

fn in_order(rig: &Rig) -> Vec<&str> {
    rig.ids.iter().map(String::as_str).collect()
}

#[test]
fn the_right_order_passes_and_swapped_visits_are_refused() {
    let rig = Rig::new("swapped");
    let order = in_order(&rig);
    let (joints, _) = record(&rig, "rec", &order, PLAIN, false);
    let right = write_session(&rig.dir, "session.json", &order, json!({}));
    let ok = extract(&rig, &right, &joints, None);
    assert_eq!(ok.code, Some(0), "{}", ok.stderr);
    assert_eq!(ok.stderr, "");
    let expected: Vec<String> = order.iter().map(|id| format!("rec/{id}")).collect();
    assert_eq!(ids(ok.output.as_ref().unwrap()), expected);

    // The arm went c01, c02, ... but the session says it went c02 first, then c01, and swaps
    // c13 and c18 (one row apart). Both pairs are within the pair tolerance (60 mm): only the
    // order check can see them.
    for (a, b) in [("c01", "c02"), ("c13", "c18")] {
        let (i, j) = (rig.index(a), rig.index(b));
        let off = (rig.kin.position(&rig.joints[i]) - rig.cavities[j]).norm();
        assert!(off < 0.06, "{a} is {off} m from {b}");
    }
    let mut swapped = order.clone();
    swapped.swap(0, 1);
    swapped.swap(12, 17);
    let session = write_session(&rig.dir, "swapped.json", &swapped, json!({}));
    let bad = extract(&rig, &session, &joints, None);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
    assert!(bad.output.is_none(), "nothing is written");
    let err = &bad.stderr;
    for part in [
        "swapped.json: field recordings[0].visits[0]: dwell 1 at ",
        "is paired with cavity \"c02\" but is nearer cavity \"c01\": ",
        " mm from \"c02\" once the nominal model's median error over the recording's 20 dwells (",
        "(4 of the 20 dwells are nearer another cavity than their own); check the visiting order in ",
    ] {
        assert!(err.contains(part), "{part:?} not in {err}");
    }
    // The distances: about 0 mm from the cavity it sits in, about 20 mm from the paired one.
    let mm: Vec<f64> = err
        .split(" mm ")
        .filter_map(|s| s.rsplit(' ').next()?.parse().ok())
        .collect();
    assert!(mm.len() >= 2 && mm[0] < 5.0 && mm[1] > 15.0, "{mm:?} in {err}");

    // One pair swapped further down the order only: its first visit is named.
    let mut late = order.clone();
    late.swap(12, 17);
    let session = write_session(&rig.dir, "late.json", &late, json!({}));
    let bad = extract(&rig, &session, &joints, None);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
    assert!(
        bad.stderr.contains("field recordings[0].visits[12]: dwell 13 ")
            && bad
                .stderr
                .contains("paired with cavity \"c18\" but is nearer cavity \"c13\""),
        "{}",
        bad.stderr
    );
}

#[test]
fn a_cavity_visited_twice_is_refused() {
    let rig = Rig::new("twice");
    let order = in_order(&rig);
    let (joints, _) = record(&rig, "rec", &order, PLAIN, false);
    let mut twice = order.clone();
    twice[7] = "c03";
    let session = write_session(&rig.dir, "session.json", &twice, json!({}));
    let bad = extract(&rig, &session, &joints, None);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
    assert!(bad.output.is_none());
    assert!(
        bad.stderr.contains(
            "session.json: field recordings[0].visits[7]: cavity \"c03\" is visited twice, at visits[2] and \
             visits[7]; expected each cavity once in the visiting order"
        ),
        "{}",
        bad.stderr
    );
}

#[test]
fn rest_at_both_ends_is_not_a_visit() {
    let rig = Rig::new("rest");
    let order = in_order(&rig);
    let session = write_session(&rig.dir, "session.json", &order, json!({}));
    let (plain_j, plain_m) = record(&rig, "plain", &order, PLAIN, true);
    let plain = extract(&rig, &session, &plain_j, plain_m.as_deref());
    assert_eq!(plain.code, Some(0), "{}", plain.stderr);
    assert_eq!(plain.stderr, "");
    let plain = plain.output.unwrap();

    // Rest at home for 3 s before the first move and after the last, in both recordings.
    let (joints, mocap) = record(&rig, "resting", &order, RESTING, true);
    let rest = extract(&rig, &session, &joints, mocap.as_deref());
    assert_eq!(rest.code, Some(0), "{}", rest.stderr);
    let lines: Vec<&str> = rest.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{}", rest.stderr);
    for part in [
        "dhcal-extract: note: recording \"rec\": dropped the dwells at ",
        " (at the recording's start) and ",
        " (at its end) of ",
        "resting.joints.mcap (encoder clock), and the end-effector dwells at ",
        "resting.mocap.mcap (Vicon clock): the arm's rest before or after the visits (a dwell touching an end of \
         the recording, one more than the visits), not a visit",
    ] {
        assert!(lines[0].contains(part), "{part:?} not in {}", lines[0]);
    }
    let rest = rest.output.unwrap();
    assert_eq!(ids(&rest), ids(&plain));
    // The same visits: the same joints and marker, the dwells 3 s later.
    for (a, b) in rest["points"]
        .as_array()
        .unwrap()
        .iter()
        .zip(plain["points"].as_array().unwrap())
    {
        assert_eq!(a["joints_rad"], b["joints_rad"]);
        assert_eq!(a["marker_m"], b["marker_m"]);
        let (ta, tb) = (
            a["dwell_s"][0].as_f64().unwrap(),
            b["dwell_s"][0].as_f64().unwrap(),
        );
        assert!((ta - tb - REST_S).abs() < 1e-6, "{ta} {tb}");
    }
    assert_eq!(
        rest["provenance"]["parameters"]["clock_offset_s"],
        plain["provenance"]["parameters"]["clock_offset_s"]
    );

    // Rest before the start only, without the marker: that one dwell goes.
    let shape = Shape {
        tail: Tail::Moving,
        ..RESTING
    };
    let (joints, _) = record(&rig, "lead", &order, shape, false);
    let lead = extract(&rig, &session, &joints, None);
    assert_eq!(lead.code, Some(0), "{}", lead.stderr);
    assert_eq!(lead.stderr.lines().count(), 1, "{}", lead.stderr);
    assert!(
        lead.stderr.contains("dropped the dwell at ")
            && lead.stderr.contains(" (at the recording's start) of "),
        "{}",
        lead.stderr
    );
    assert!(!lead.stderr.contains("at its end"), "{}", lead.stderr);
    assert_eq!(ids(&lead.output.unwrap()), ids(&plain));
}

#[test]
fn an_extra_dwell_between_visits_is_still_refused() {
    let rig = Rig::new("interior");
    let order = in_order(&rig);
    let session = write_session(&rig.dir, "session.json", &order, json!({}));
    // A pause between the 6th and 7th visits, with rest at both ends and without.
    for (name, lead_rest, tail, found) in [("both", true, Tail::Rest, 23), ("none", false, Tail::Moving, 21)]
    {
        let shape = Shape {
            lead_rest,
            tail,
            pause_after: Some(5),
        };
        let (joints, _) = record(&rig, name, &order, shape, false);
        let bad = extract(&rig, &session, &joints, None);
        assert_eq!(bad.code, Some(2), "{name}: {}", bad.stderr);
        assert!(bad.output.is_none());
        assert!(
            bad.stderr
                .contains(&format!("{name}.joints.mcap: dwells: found {found} dwells (at "))
                && bad
                    .stderr
                    .contains("but recording \"rec\" visits 20 cavities: a dwell is missing or extra"),
            "{name}: {}",
            bad.stderr
        );
        assert!(!bad.stderr.contains("note:"), "{name}: {}", bad.stderr);
    }
}

#[test]
fn rest_that_cannot_be_told_from_the_last_visit_is_refused() {
    // Rest before the first visit, and the recording stopped during the last one: one dwell too
    // many, at either end.
    let rig = Rig::new("ambiguous");
    let order = in_order(&rig);
    let session = write_session(&rig.dir, "session.json", &order, json!({}));
    let shape = Shape {
        tail: Tail::AtLastVisit,
        ..RESTING
    };
    let (joints, _) = record(&rig, "rec", &order, shape, false);
    let bad = extract(&rig, &session, &joints, None);
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
    assert!(bad.output.is_none());
    for part in [
        "rec.joints.mcap: dwells: found 21 dwells (at ",
        "but recording \"rec\" visits 20 cavities: one is extra, and both the first (",
        "so which one is not a visit cannot be told",
    ] {
        assert!(bad.stderr.contains(part), "{part:?} not in {}", bad.stderr);
    }
}

#[test]
fn a_closed_loop_run_may_rest_at_both_ends() {
    let rig = Rig::new("run");
    rig.write_cavities(false);
    let poses = ["c02", "c09", "c15", "c18"];
    let points: Vec<Setpoint> = poses
        .iter()
        .enumerate()
        .map(|(k, id)| {
            let q = &rig.joints[rig.index(id)];
            Setpoint {
                id: Some(format!("P{}", k + 1)),
                time_s: None,
                target_m: rig.kin.position(q).into(),
                velocity_m_s: None,
                joints_rad: q.clone(),
                fk_error_m: 0.0,
                iterations: 1,
                ..Default::default()
            }
        })
        .collect();
    let sp = SetpointsDoc {
        schema: SETPOINTS_SCHEMA.into(),
        robot: "paper-3dof-right-arm".into(),
        joints: vec!["j1".into(), "j2".into(), "j3".into()],
        summary: SetpointsSummary {
            setpoints: points.len(),
            max_fk_error_m: 0.0,
            ..Default::default()
        },
        points,
        trajectories: Vec::new(),
        provenance: Provenance::new("test"),
    };
    let setpoints = rig.path("setpoints.json");
    std::fs::write(&setpoints, artefact::to_json_bytes(&sp).unwrap()).unwrap();
    let cl = json!({"closed_loop": {
        "targets": "targets.json", "pose_cycles": 2,
        "runs": [{"name": "cl-x", "model": "nominal", "vicon": "cl-x/vicon.csv", "encoders": "cl-x/encoders.csv"}]
    }});
    let session = write_session(&rig.dir, "session.json", &in_order(&rig), cl);
    let twice: Vec<&str> = poses.iter().chain(&poses).copied().collect();
    let (robot, base) = (rig.path("robot.json"), rig.path("base.json"));
    let extract_run = |joints: &Path, mocap: &Path| {
        run(
            &[
                ("--session", &session),
                ("--run", Path::new("cl-x")),
                ("--robot", &robot),
                ("--setpoints", &setpoints),
                ("--joints", joints),
                ("--cavities", &base),
                ("--mocap", mocap),
            ],
            &rig.path("run.json"),
        )
    };
    let (pj, pm) = record(&rig, "plain", &twice, PLAIN, true);
    let plain = extract_run(&pj, &pm.unwrap());
    assert_eq!(plain.code, Some(0), "{}", plain.stderr);
    assert_eq!(plain.stderr, "");
    let (rj, rm) = record(&rig, "resting", &twice, RESTING, true);
    let rest = extract_run(&rj, &rm.unwrap());
    assert_eq!(rest.code, Some(0), "{}", rest.stderr);
    assert_eq!(rest.stderr.lines().count(), 1, "{}", rest.stderr);
    assert!(
        rest.stderr
            .starts_with("dhcal-extract: note: closed-loop run \"cl-x\": dropped the dwells at ")
            && rest.stderr.contains("and the end-effector dwells at "),
        "{}",
        rest.stderr
    );
    let (a, b) = (rest.output.unwrap(), plain.output.unwrap());
    let poses_of = |v: &Value| -> Vec<(Value, Value, Value)> {
        v["poses"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p["id"].clone(), p["joints_rad"].clone(), p["attained_m"].clone()))
            .collect()
    };
    assert_eq!(poses_of(&a).len(), 8);
    assert_eq!(poses_of(&a), poses_of(&b));
}

#[test]
fn the_tool_lagging_the_joints_still_pairs_the_dwells() {
    // The tool's dwells lag the joints' by 0.12 s, and every third one ends 0.15 s later
    // still, every third 0.05 s (backlash at a reversal): the clocks are still aligned, and
    // every dwell's marker frames are taken where the tool is still, as without the lag.
    let rig = Rig::new("lag");
    let order = in_order(&rig);
    let session = write_session(&rig.dir, "session.json", &order, json!({}));
    let arm = motion(&rig, &order, PLAIN);
    let joints = rig.path("rec.joints.mcap");
    arm.write_joints(&joints);
    let (plain_m, lag_m) = (rig.path("plain.mocap.mcap"), rig.path("lag.mocap.mcap"));
    arm.write_mocap(&rig.kin, &plain_m);
    arm.lagging(0.12, |k| [0.0, 0.15, 0.05][k % 3])
        .write_mocap(&rig.kin, &lag_m);
    let plain = extract(&rig, &session, &joints, Some(&plain_m));
    assert_eq!(plain.code, Some(0), "{}", plain.stderr);
    let lag = extract(&rig, &session, &joints, Some(&lag_m));
    assert_eq!(lag.code, Some(0), "{}", lag.stderr);
    assert_eq!(lag.stderr, "");
    let (plain, lag) = (plain.output.unwrap(), lag.output.unwrap());
    let offset = |v: &Value| v["provenance"]["parameters"]["clock_offset_s"].as_f64().unwrap();
    assert!(
        (offset(&plain) - CLOCK_OFFSET_S).abs() < 0.01,
        "{}",
        offset(&plain)
    );
    // The lag is taken in by the offset: 0.12 s, plus half a jitter at most.
    let taken = CLOCK_OFFSET_S - offset(&lag);
    assert!((0.12..=0.12 + 0.075 + 0.01).contains(&taken), "{taken}");
    let points = |v: &Value| v["points"].as_array().unwrap().clone();
    for (a, b) in points(&plain).iter().zip(&points(&lag)) {
        for c in 0..3 {
            let (x, y) = (
                a["marker_m"][c].as_f64().unwrap(),
                b["marker_m"][c].as_f64().unwrap(),
            );
            assert!((x - y).abs() < 1e-8, "{}: {x} {y}", a["id"]);
        }
        let frames = |v: &Value| v["marker_frames"].as_i64().unwrap();
        assert!((frames(a) - frames(b)).abs() <= 1, "{}", a["id"]);
    }
}
