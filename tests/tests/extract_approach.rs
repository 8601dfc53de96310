//! dhcal-extract's `approach` on the simulator's own output (an end-to-end test: it runs the
//! simulate, ingest and table stages as libraries, so it lives here and not in a stage): a small session of the demo arm
//! (its scenario with backlash of 5, 8 and 8 mrad, no placement scatter, no closed loop, the
//! `normal` calibration and the `verify` recordings) is simulated, ingested and registered by
//! the real stages (as libraries) and extracted by the binary. Every point's `approach` is
//! checked against a reference computed another way: the encoder log run through a gear play
//! of each joint's true backlash. Where that play is taken up (the encoder at a flank: at its
//! farthest in that direction since it last moved the play's width the other way), the flank
//! is the sign of the last significant motion and must be the point's approach; where it is
//! not the reference says nothing. The simulator's recordings are all motor-driven (the links
//! follow the motors through that play), so this is the simulator's own truth: `q_link =
//! q_encoder - s * backlash / 2`.
//!
//! In the calibration recording the tool (the links) is on the cavity path and each motor leads
//! its link by half the play in the direction of the link's last motion, the same contract
//! convention. With the true link angles (the truth model's inverse kinematics of the cavity the
//! tool sits in), nine in ten of the joints whose encoder sits half the play from the link must
//! have the approach of that side.
use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_core::ik::{IkSettings, IkSolver, IkStatus};
use dhcal_core::mcap_io::{JointMsg, Stream, StreamReader};
use dhcal_core::robot::rpy_matrix;
use dhcal_core::{artefact, session::Board};
use nalgebra::Vector3;
use serde_json::{json, Value};

const BACKLASH_RAD: [f64; 3] = [0.005, 0.008, 0.008];

fn demo() -> PathBuf {
    dhcal_e2e::repo_root().join("pipelines/demo")
}

/// Simulate the session into `dir/raw` and extract `rec` into `dir/<rec>/observations.json`.
fn simulate(dir: &Path) -> Value {
    let mut sc: Value =
        serde_json::from_slice(&std::fs::read(demo().join("scenario.json")).unwrap()).unwrap();
    sc["effects"]["backlash_rad"] = json!(BACKLASH_RAD);
    sc["motion"]["placement_sigma_m"] = json!(0.0);
    sc.as_object_mut().unwrap().remove("closed_loop");
    let recs = sc["recordings"].as_array().unwrap().clone();
    let keep: Vec<Value> = recs
        .into_iter()
        .filter(|r| r["name"] == "normal" || r["name"] == "verify")
        .collect();
    sc["recordings"] = json!(keep);
    sc["fits"] = json!([{"name": "normal", "recordings": ["normal"]}]);
    for f in ["nominal.robot.json", "truth.robot.json"] {
        std::fs::copy(demo().join(f), dir.join(f)).unwrap();
    }
    std::fs::write(dir.join("scenario.json"), serde_json::to_vec_pretty(&sc).unwrap()).unwrap();
    let raw = dir.join("raw");
    dhcal_simulate::run(&dir.join("truth.robot.json"), &dir.join("scenario.json"), &raw).unwrap();
    sc
}

fn extract(dir: &Path, rec: &str) -> Value {
    let (raw, out) = (dir.join("raw"), dir.join(rec));
    std::fs::create_dir_all(&out).unwrap();
    let session = raw.join("session.json");
    let (mocap, joints, cavities) = (
        out.join("mocap.mcap"),
        out.join("joints.mcap"),
        out.join("cavities.json"),
    );
    dhcal_ingest_vicon::run(&raw.join(rec).join("vicon.csv"), &mocap, false, true).unwrap();
    dhcal_ingest_encoders::run(&raw.join(rec).join("encoders.csv"), &session, &joints, true).unwrap();
    dhcal_table::run(Some(&raw.join("board.json")), &mocap, &session, &cavities).unwrap();
    let output = out.join("observations.json");
    let o = Command::new(dhcal_e2e::bin_dir().join("dhcal-extract"))
        .args(["--session".as_ref(), session.as_os_str()])
        .args(["--recording", rec])
        .args(["--robot".as_ref(), raw.join("robot.json").as_os_str()])
        .args(["--joints".as_ref(), joints.as_os_str()])
        .args(["--cavities".as_ref(), cavities.as_os_str()])
        .args(["--mocap".as_ref(), mocap.as_os_str()])
        .args(["--output".as_ref(), output.as_os_str()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&std::fs::read(output).unwrap()).unwrap()
}

/// The joint samples of `joints.mcap`: times, s, and joint values, rad.
fn read_joints(path: &Path) -> (Vec<f64>, Vec<Vec<f64>>) {
    let reader: StreamReader<_, JointMsg> = StreamReader::open(path, Stream::Joints).unwrap();
    reader
        .map(|m| {
            let (_, m) = m.unwrap();
            (m.time_s, m.joints_rad)
        })
        .unzip()
}

/// The reference: at each time of `at` (increasing), per joint, the flank of a gear play of
/// `BACKLASH_RAD` that the encoder log `qs` pushes (the driven side starting centred), or 0
/// where the encoder is not within a tenth of the half play of a flank.
fn play_reference(times: &[f64], qs: &[Vec<f64>], at: &[f64]) -> Vec<Vec<i32>> {
    let mut driven = qs[0].clone();
    let mut i = 0;
    at.iter()
        .map(|&t| {
            while i < times.len() && times[i] <= t {
                for j in 0..3 {
                    let h = 0.5 * BACKLASH_RAD[j];
                    driven[j] = driven[j].clamp(qs[i][j] - h, qs[i][j] + h);
                }
                i += 1;
            }
            (0..3)
                .map(|j| {
                    let off = qs[i - 1][j] - driven[j];
                    if off.abs() >= 0.9 * 0.5 * BACKLASH_RAD[j] {
                        off.signum() as i32
                    } else {
                        0
                    }
                })
                .collect()
        })
        .collect()
}

#[test]
fn approach_is_the_side_of_the_gear_play_on_a_simulated_session() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("extract-simulated");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sc = simulate(&dir);
    let truth = artefact::read_robot(&dir.join("truth.robot.json")).unwrap();
    let ik = IkSolver::new(
        &truth,
        IkSettings {
            tolerance_m: 1e-10,
            ..IkSettings::default()
        },
    );
    let board: Board =
        artefact::read_json(&dir.join("raw/board.json"), dhcal_core::session::BOARD_SCHEMA).unwrap();
    let trim = 0.2;
    for rec in ["normal", "verify"] {
        let obs = extract(&dir, rec);
        let points = obs["points"].as_array().unwrap();
        let (times, qs) = read_joints(&dir.join(rec).join("joints.mcap"));
        // The last sample averaged of each dwell.
        let at: Vec<f64> = points
            .iter()
            .map(|p| p["dwell_s"][1].as_f64().unwrap() - trim)
            .collect();
        let reference = play_reference(&times, &qs, &at);
        let (mut decided, mut zeros) = (0, 0);
        for (p, r) in points.iter().zip(&reference) {
            let approach: Vec<i32> = p["approach"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_i64().unwrap() as i32)
                .collect();
            for j in 0..3 {
                if r[j] != 0 {
                    decided += 1;
                    assert_eq!(
                        approach[j],
                        r[j],
                        "{rec}: {} joint {}: {approach:?} {r:?}",
                        p["id"],
                        j + 1
                    );
                } else if approach[j] == 0 {
                    zeros += 1;
                }
            }
        }
        let all = 3 * points.len();
        eprintln!("{rec}: {decided} of {all} joint-dwells with the play taken up; {zeros} zeros");
        assert!(
            decided * 10 >= all * 7,
            "{rec}: only {decided} of {all} decided by the reference"
        );
        assert!(zeros <= 3, "{rec}: {zeros} zeros");

        if rec != "normal" {
            continue;
        }
        // The true link angles: the truth model's IK of the cavity the tool sits in. The
        // encoder leads the link by half the backlash in the direction of the link's last
        // motion, q_link = q_encoder - s * backlash / 2.
        let pose = &sc["recordings"][0]["board_pose"];
        let rpy: [f64; 3] = serde_json::from_value(pose["rpy_deg"].clone()).unwrap();
        let xyz: [f64; 3] = serde_json::from_value(pose["xyz_m"].clone()).unwrap();
        let r_bb = rpy_matrix(Vector3::from(rpy).map(f64::to_radians));
        let (mut taken_up, mut agree) = (0, 0);
        for p in points {
            let id = p["id"].as_str().unwrap().trim_start_matches("normal/");
            let c = board.cavities.iter().find(|c| c.id == id).unwrap();
            let target = r_bb * Vector3::from(c.position_m) + Vector3::from(xyz);
            let q: Vec<f64> = serde_json::from_value(p["joints_rad"].clone()).unwrap();
            let sol = ik.solve_from(&target, &q);
            assert_eq!(sol.status, IkStatus::Converged, "{id}");
            for j in 0..3 {
                let s = p["approach"][j].as_i64().unwrap() as f64;
                let off = q[j] - sol.joints[j];
                if off.abs() > 0.9 * 0.5 * BACKLASH_RAD[j] {
                    taken_up += 1;
                    agree += usize::from(s == off.signum());
                }
            }
        }
        eprintln!("{rec}: of {taken_up} link offsets of half the play, {agree} on the approach's side");
        assert!(
            taken_up * 10 >= 3 * points.len() * 6,
            "only {taken_up} link offsets of half the play"
        );
        assert!(agree * 10 >= taken_up * 9, "{agree} of {taken_up}");
    }
}
