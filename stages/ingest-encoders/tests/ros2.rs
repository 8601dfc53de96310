//! `sensor_msgs/msg/JointState` from a ROS 2 bag into `joints.mcap`: joints found by the
//! session's `column` names (in any order in the message), values taken as published; a sample
//! missing one of the joints is refused naming the record.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dhcal_core::formats::ros2::{encode_cdr, msg};
use dhcal_core::mcap_io::{JointMsg, Stream, StreamReader};

const ROBOT: &str = r#"{"schema":"dhcal.robot/1","name":"paper","convention":"dh","links":[
 {"name":"j1","joint":"revolute","d_m":0.076,"theta_deg":0,"a_m":0,"alpha_deg":90},
 {"name":"j2","joint":"revolute","d_m":0,"theta_deg":90,"a_m":0.4,"alpha_deg":0},
 {"name":"j3","joint":"revolute","d_m":-0.012,"theta_deg":0,"a_m":0,"alpha_deg":90},
 {"name":"tool","joint":"fixed","d_m":0.3543,"theta_deg":0,"a_m":0,"alpha_deg":90}]}"#;

fn session(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("robot.json"), ROBOT).unwrap();
    let joints: Vec<_> = ["j1", "j2", "j3"]
        .iter()
        .map(|j| serde_json::json!({"joint": j, "column": format!("arm_{j}"), "counts_per_rev": 4096, "gear_ratio": 1, "zero_counts": 0, "sign": 1}))
        .collect();
    let s = serde_json::json!({
        "schema": "dhcal.session/1", "name": "bag", "robot": "robot.json", "board": "board.json",
        "markers": {"base": [{"name": "B1", "position_m": [0, 0, 0]}, {"name": "B2", "position_m": [1, 0, 0]},
                             {"name": "B3", "position_m": [0, 1, 0]}], "end_effector": "TCP"},
        "encoders": {"time_column": "time_s", "joints": joints},
        "recordings": [{"name": "r", "use": "calibration", "orientation": "normal", "vicon": "v.csv",
                        "encoders": "bag.mcap", "visits": ["c01"]}],
        "fits": [{"name": "r", "recordings": ["r"]}]
    });
    let p = dir.join("session.json");
    std::fs::write(&p, serde_json::to_vec_pretty(&s).unwrap()).unwrap();
    p
}

fn bag(path: &Path, samples: &[(i32, Vec<&str>, Vec<f64>)]) {
    let mut out = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new().create(&mut out).unwrap();
    let s = w
        .add_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        .unwrap();
    let c = w
        .add_channel(s, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    for (k, (sec, names, pos)) in samples.iter().enumerate() {
        let j = msg::JointState {
            header: msg::Header {
                stamp: msg::Time {
                    sec: *sec,
                    nanosec: 0,
                },
                frame_id: String::new(),
            },
            name: names.iter().map(|n| n.to_string()).collect(),
            position: pos.clone(),
            velocity: vec![],
            effort: vec![],
        };
        let h = mcap::records::MessageHeader {
            channel_id: c,
            sequence: k as u32,
            log_time: *sec as u64 * 1_000_000_000,
            publish_time: *sec as u64 * 1_000_000_000,
        };
        w.write_to_known_channel(&h, &encode_cdr(&j).unwrap()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    std::fs::write(path, out.into_inner()).unwrap();
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dhcal-enc-ros2-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn joint_states_map_by_name() {
    let d = tmp("ok");
    let s = session(&d);
    bag(
        &d.join("bag.mcap"),
        &[
            (
                10,
                vec!["arm_j3", "arm_j1", "arm_j2", "gripper"],
                vec![0.3, 0.1, 0.2, 9.0],
            ),
            (11, vec!["arm_j1", "arm_j2", "arm_j3"], vec![0.4, 0.5, 0.6]),
        ],
    );
    let n = dhcal_ingest_encoders::run_ros2(&d.join("bag.mcap"), &s, &d.join("joints.mcap"), &[]).unwrap();
    assert_eq!(n, 2);
    let r: StreamReader<_, JointMsg> = StreamReader::open(&d.join("joints.mcap"), Stream::Joints).unwrap();
    let got: Vec<(u64, JointMsg)> = r.map(|m| m.unwrap()).collect();
    assert_eq!(got[0].1.joints_rad, vec![0.1, 0.2, 0.3]);
    assert_eq!(got[1].1.joints_rad, vec![0.4, 0.5, 0.6]);
    assert!((got[1].1.time_s - 1.0).abs() < 1e-12);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn missing_joint_names_the_record() {
    let d = tmp("missing");
    let s = session(&d);
    bag(
        &d.join("bag.mcap"),
        &[
            (10, vec!["arm_j1", "arm_j2", "arm_j3"], vec![0.1, 0.2, 0.3]),
            (11, vec!["arm_j1"], vec![0.4]),
        ],
    );
    let e =
        dhcal_ingest_encoders::run_ros2(&d.join("bag.mcap"), &s, &d.join("joints.mcap"), &[]).unwrap_err();
    let text = e.to_string();
    assert_eq!(e.exit_code(), 2);
    assert!(
        text.contains("bag.mcap") && text.contains("record 2") && text.contains("arm_j2"),
        "{text}"
    );
    assert!(!d.join("joints.mcap").exists());
    let _ = std::fs::remove_dir_all(&d);
}
