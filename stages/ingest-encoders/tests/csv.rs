//! Encoder CSV logs into `joints.mcap`: a header naming a column twice (the audit's second
//! `j2_counts`), a session mapping two joints to one column (the audit's `column: j1_counts`
//! twice, which gave j2 the counts of j1) or a joint to the time column are refused with exit 2
//! naming the file, the header line or session field, and the names; a good log ingests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dhcal_core::mcap_io::{JointMsg, Stream, StreamReader};
use dhcal_testkit::{assert_exit, paper_arm_path, Arm, Scratch};

/// A session whose joints j1..j3 read `columns`.
fn session(dir: &Path, columns: [&str; 3]) -> PathBuf {
    // The paper's arm (the demo's nominal model).
    std::fs::copy(paper_arm_path(Arm::Nominal), dir.join("robot.json")).unwrap();
    let joints: Vec<_> = ["j1", "j2", "j3"]
        .iter()
        .zip(columns)
        .map(|(j, c)| serde_json::json!({"joint": j, "column": c, "counts_per_rev": 4096, "gear_ratio": 1, "zero_counts": 0, "sign": 1}))
        .collect();
    let s = serde_json::json!({
        "schema": "dhcal.session/1", "name": "csv", "robot": "robot.json", "board": "board.json",
        "markers": {"base": [{"name": "B1", "position_m": [0, 0, 0]}, {"name": "B2", "position_m": [1, 0, 0]},
                             {"name": "B3", "position_m": [0, 1, 0]}], "end_effector": "TCP"},
        "encoders": {"time_column": "time_s", "joints": joints},
        "recordings": [{"name": "r", "use": "calibration", "orientation": "normal", "vicon": "v.csv",
                        "encoders": "enc.csv", "visits": ["c01"]}],
        "fits": [{"name": "r", "recordings": ["r"]}]
    });
    let p = dir.join("session.json");
    std::fs::write(&p, serde_json::to_vec_pretty(&s).unwrap()).unwrap();
    p
}

fn ingest(dir: &Path, csv: &str, columns: [&str; 3]) -> Output {
    let s = session(dir, columns);
    std::fs::write(dir.join("enc.csv"), csv).unwrap();
    Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-encoders"))
        .arg("--input")
        .arg(dir.join("enc.csv"))
        .arg("--session")
        .arg(s)
        .arg("--output")
        .arg(dir.join("joints.mcap"))
        .output()
        .unwrap()
}

const COLUMNS: [&str; 3] = ["j1_counts", "j2_counts", "j3_counts"];
const GOOD: &str = "time_s,j1_counts,j2_counts,j3_counts\n0.0,0,1024,2048\n0.01,1,1025,2049\n";

#[test]
fn a_good_log_ingests() {
    let d = Scratch::new("enc-csv-good");
    let o = ingest(&d, GOOD, COLUMNS);
    assert_exit(&o, 0);
    let r: StreamReader<_, JointMsg> = StreamReader::open(&d.join("joints.mcap"), Stream::Joints).unwrap();
    let got: Vec<(u64, JointMsg)> = r.map(|m| m.unwrap()).collect();
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].1.counts, Some(vec![0, 1024, 2048]));
    assert_eq!(got[0].1.joints_rad[1], std::f64::consts::FRAC_PI_2);
}

#[test]
fn a_byte_order_mark_is_accepted_in_the_csv_and_in_the_json_inputs() {
    let d = Scratch::new("enc-csv-bom");
    let s = session(&d, COLUMNS);
    // Windows editors and spreadsheet exports start the text with U+FEFF.
    for p in [s.clone(), d.join("robot.json")] {
        let mut b = b"\xEF\xBB\xBF".to_vec();
        b.extend(std::fs::read(&p).unwrap());
        std::fs::write(&p, b).unwrap();
    }
    std::fs::write(d.join("enc.csv"), format!("\u{feff}{GOOD}")).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-encoders"))
        .arg("--input")
        .arg(d.join("enc.csv"))
        .arg("--session")
        .arg(&s)
        .arg("--output")
        .arg(d.join("joints.mcap"))
        .output()
        .unwrap();
    assert_exit(&o, 0);
    let r: StreamReader<_, JointMsg> = StreamReader::open(&d.join("joints.mcap"), Stream::Joints).unwrap();
    let got: Vec<(u64, JointMsg)> = r.map(|m| m.unwrap()).collect();
    assert_eq!(got.len(), 2);
    assert_eq!(got[1].1.counts, Some(vec![1, 1025, 2049]));
}

#[test]
fn a_header_column_twice_is_refused() {
    let d = Scratch::new("enc-csv-dupcol");
    let csv = "time_s,j1_counts,j2_counts,j3_counts,j2_counts\n0.0,0,1024,2048,0\n";
    let o = ingest(&d, csv, COLUMNS);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("enc.csv: line 1 (header): column \"j2_counts\" appears twice (columns 3 and 5)"),
        "{err}"
    );
    assert!(!d.join("joints.mcap").exists());
}

#[test]
fn two_joints_on_one_column_are_refused() {
    let d = Scratch::new("enc-csv-dupjoint");
    let o = ingest(&d, GOOD, ["j1_counts", "j1_counts", "j3_counts"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("session.json: field encoders.joints[1].column: joints \"j1\" (encoders.joints[0]) and \"j2\" (encoders.joints[1]) both read column \"j1_counts\""),
        "{err}"
    );
    assert!(!d.join("joints.mcap").exists());
}

#[test]
fn a_joint_on_the_time_column_is_refused() {
    let d = Scratch::new("enc-csv-timecol");
    let o = ingest(&d, GOOD, ["j1_counts", "time_s", "j3_counts"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("session.json: field encoders.joints[1].column: joint \"j2\" reads column \"time_s\", the time column"),
        "{err}"
    );
}
