//! `sensor_msgs/msg/JointState` from a ROS 2 bag into `joints.mcap`: joints found by the
//! session's `column` names (in any order in the message), values taken as published; a sample
//! missing one of the joints, a NaN or infinite position, a stamp not after the previous one
//! and a name the message has twice are refused (exit 2) naming the bag, the record, the topic
//! and the field, and nothing is written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dhcal_core::formats::ros2::{encode_cdr, msg};
use dhcal_core::mcap_io::{JointMsg, Stream, StreamReader};
use dhcal_testkit::{paper_arm_path, Arm, Scratch};

fn session(dir: &Path) -> PathBuf {
    // The paper's arm (the demo's nominal model).
    std::fs::copy(paper_arm_path(Arm::Nominal), dir.join("robot.json")).unwrap();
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

#[test]
fn joint_states_map_by_name() {
    let d = Scratch::new("enc-ros2-ok");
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
}

#[test]
fn missing_joint_names_the_record() {
    let d = Scratch::new("enc-ros2-missing");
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
        text.contains("bag.mcap: record ")
            && text.contains("(topic /joint_states, JointState sample 2), field name")
            && text.contains("arm_j2"),
        "{text}"
    );
    assert!(!d.join("joints.mcap").exists());
}

/// Ingest `samples` from a fresh bag; the error text, and that nothing was written.
fn refused(name: &str, samples: &[(i32, Vec<&str>, Vec<f64>)]) -> String {
    let d = Scratch::new(&format!("enc-ros2-{name}"));
    let s = session(&d);
    bag(&d.join("bag.mcap"), samples);
    let e =
        dhcal_ingest_encoders::run_ros2(&d.join("bag.mcap"), &s, &d.join("joints.mcap"), &[]).unwrap_err();
    assert_eq!(e.exit_code(), 2, "{e}");
    assert!(!d.join("joints.mcap").exists(), "nothing written");
    e.to_string()
}

const NAMES: [&str; 3] = ["arm_j1", "arm_j2", "arm_j3"];

/// The audit's NaN and inf became `null` in joints.mcap; now they are refused.
#[test]
fn non_finite_positions_are_refused() {
    for (k, bad) in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
        .into_iter()
        .enumerate()
    {
        let text = refused(
            &format!("nonfinite{k}"),
            &[
                (10, NAMES.to_vec(), vec![0.1, 0.2, 0.3]),
                (11, NAMES.to_vec(), vec![0.1, bad, 0.3]),
            ],
        );
        assert!(
            text.contains("bag.mcap: record ")
                && text.contains("(topic /joint_states, JointState sample 2), field position[1]")
                && text.contains("joint \"j2\" (name \"arm_j2\")")
                && text.contains("expected a finite joint value"),
            "{text}"
        );
    }
}

/// Stamps going back (the audit's time_s -1.0) or repeating are refused, like the CSV's time.
#[test]
fn stamps_must_increase() {
    for (name, second) in [("back", 9), ("same", 10)] {
        let text = refused(
            name,
            &[
                (10, NAMES.to_vec(), vec![0.1, 0.2, 0.3]),
                (second, NAMES.to_vec(), vec![0.1, 0.2, 0.3]),
            ],
        );
        assert!(
            text.contains("(topic /joint_states, JointState sample 2), field header.stamp")
                && text.contains("expected a non-negative time after 0 s")
                && text.contains(&format!("stamped {}000000000 ns", second)),
            "{text}"
        );
    }
}

/// A name twice in one message: which position is the joint's?
#[test]
fn a_name_twice_in_a_joint_state_is_refused() {
    let text = refused(
        "twice",
        &[(
            10,
            vec!["arm_j1", "arm_j2", "arm_j3", "arm_j2"],
            vec![0.1, 0.2, 0.3, 0.4],
        )],
    );
    assert!(
        text.contains("JointState sample 1), field name[3]") && text.contains("\"arm_j2\" appears twice"),
        "{text}"
    );
}
