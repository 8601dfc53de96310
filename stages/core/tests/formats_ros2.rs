//! Tests of the ROS 2 MCAP readers (`dhcal_core::formats::ros2`): the nav2 TurtleBot bag of
//! evo (GPL-3.0, so read from shared/data/external and skipped when absent, never copied),
//! bags the test writes itself with every supported message type, a CDR message written byte
//! by byte, and the errors for wrong topics, truncated files and inconsistent messages.

mod formats_support;

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::PathBuf;

use dhcal_core::formats::ros2::{
    decode_cdr, encode_cdr, list_topics, list_topics_from, msg, JointStateReader, PoseReader, RigidPose,
    JOINT_STATE, TF_MESSAGE,
};
use dhcal_core::Error;
use formats_support::{header, transform, write_bag};

/// The nav2 bag (GPL-3.0 test data, kept outside the repository).
fn nav2() -> Option<PathBuf> {
    dhcal_testkit::external("data/external/evo-nav2-mcap/nav2_turtlebot.mcap")
}

#[test]
fn nav2_list() {
    let Some(p) = nav2() else { return };
    let topics = list_topics(&p).unwrap();
    let got: Vec<(&str, &str, &str, u64)> = topics
        .iter()
        .map(|t| {
            (
                t.topic.as_str(),
                t.schema_name.as_str(),
                t.message_encoding.as_str(),
                t.messages,
            )
        })
        .collect();
    assert_eq!(
        got,
        [
            ("/odom", "nav_msgs/msg/Odometry", "cdr", 2639),
            ("/tf", TF_MESSAGE, "cdr", 5422),
            ("/tf_static", TF_MESSAGE, "cdr", 1),
            (
                "/amcl_pose",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                "cdr",
                135
            ),
        ]
    );
    assert!(topics.iter().all(|t| t.schema_encoding == "ros2msg"));
    let (lo, hi) = topics[1].log_time_range_ns.unwrap();
    assert!(hi > lo);
}

#[test]
fn nav2_tf_poses() {
    let Some(p) = nav2() else { return };
    let poses: Vec<RigidPose> = PoseReader::open(&p, &["/tf"])
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(poses.len(), 7284);
    let first = &poses[0];
    assert_eq!(
        (first.frame_id.as_str(), first.body.as_str()),
        ("odom", "base_link")
    );
    assert!(
        (first.time_ns as f64 / 1e9 - 928.8).abs() < 0.05,
        "{}",
        first.time_ns
    );
    let t = first.translation_m;
    assert!(
        (t[0] + 2.8019).abs() < 1e-4 && (t[1] - 1.0978).abs() < 1e-4 && t[2].abs() < 1e-9,
        "{t:?}"
    );
    let q = first.rotation_xyzw;
    assert!(q[0].abs() < 1e-9 && q[1].abs() < 1e-9, "{q:?}");
    assert!(
        (q[2] - 0.0846).abs() < 1e-4 && (q[3] + 0.9964).abs() < 1e-4,
        "{q:?}"
    );
    assert!(poses.iter().all(|p| p.topic == "/tf"));
    // The default selection takes every TFMessage topic: /tf and /tf_static.
    let all: Vec<RigidPose> = PoseReader::open(&p, &[])
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let statics = all.iter().filter(|p| p.topic == "/tf_static").count();
    // One /tf_static message holding 29 transforms (as this reader decodes it).
    assert_eq!(statics, 29);
    eprintln!(
        "nav2: {} /tf and {statics} /tf_static transforms",
        all.len() - statics
    );
    assert_eq!(all.len(), 7284 + statics);
    // No JointState topic in this bag: the default selection gives nothing.
    assert_eq!(JointStateReader::open(&p, &[]).unwrap().count(), 0);
}

#[test]
fn nav2_odometry_and_amcl_pose() {
    let Some(p) = nav2() else { return };
    let poses: Vec<RigidPose> = PoseReader::open(&p, &["/odom", "/amcl_pose"])
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let odom: Vec<&RigidPose> = poses.iter().filter(|p| p.topic == "/odom").collect();
    let amcl: Vec<&RigidPose> = poses.iter().filter(|p| p.topic == "/amcl_pose").collect();
    assert_eq!((odom.len(), amcl.len()), (2639, 135));
    assert_eq!(
        (odom[0].frame_id.as_str(), odom[0].body.as_str()),
        ("odom", "base_link")
    );
    // The odometry and the odom -> base_link transforms on /tf come from the same plugin:
    // where their stamps are equal their poses must be too (a check of the covariance layout).
    let tf: Vec<RigidPose> = PoseReader::open(&p, &["/tf"])
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let by_stamp: std::collections::HashMap<i64, &RigidPose> = tf
        .iter()
        .filter(|t| t.body == "base_link")
        .map(|t| (t.time_ns, t))
        .collect();
    let mut matched = 0;
    for o in &odom {
        if let Some(t) = by_stamp.get(&o.time_ns) {
            assert_eq!(
                (o.translation_m, o.rotation_xyzw),
                (t.translation_m, t.rotation_xyzw)
            );
            matched += 1;
        }
    }
    eprintln!(
        "nav2: {matched} of {} /odom poses match a /tf transform of the same stamp",
        odom.len()
    );
    assert_eq!(matched, 2639);
    assert_eq!(
        (amcl[0].frame_id.as_str(), amcl[0].body.as_str()),
        ("map", "/amcl_pose")
    );
    for p in &poses {
        let n: f64 = p.rotation_xyzw.iter().map(|q| q * q).sum();
        assert!(
            (n - 1.0).abs() < 1e-6,
            "{} at {}: |q|^2 = {n}",
            p.topic,
            p.time_ns
        );
        assert!(
            p.translation_m.iter().all(|v| v.is_finite() && v.abs() < 100.0),
            "{p:?}"
        );
    }
}

#[test]
fn nav2_wrong_or_absent_topic() {
    let Some(p) = nav2() else { return };
    let e = JointStateReader::open(&p, &["/odom"])
        .unwrap()
        .find_map(|r| r.err())
        .unwrap();
    assert!(
        e.to_string()
            .contains("topic /odom has type \"nav_msgs/msg/Odometry\""),
        "{e}"
    );
    let e = JointStateReader::open(&p, &["/joint_states"])
        .unwrap()
        .find_map(|r| r.err())
        .unwrap();
    assert!(e.to_string().contains("/joint_states not in the file"), "{e}");
}

#[test]
fn own_bag_every_type() {
    for compression in [Some(mcap::Compression::Zstd), Some(mcap::Compression::Lz4), None] {
        let bag = write_bag(compression);
        let topics = list_topics_from("bag.mcap", Cursor::new(bag.clone())).unwrap();
        let got: Vec<(&str, u64)> = topics.iter().map(|t| (t.topic.as_str(), t.messages)).collect();
        assert_eq!(
            got,
            [
                ("/tf", 10),
                ("/vicon/EE/EE", 10),
                ("/table_pose", 10),
                ("/joint_states", 10),
                ("/chatter", 10)
            ]
        );
        let mut reader = PoseReader::from_reader("bag.mcap", Cursor::new(bag.clone()), &[]);
        let poses: Vec<RigidPose> = reader.by_ref().collect::<Result<_, _>>().unwrap();
        assert_eq!(reader.bytes_read(), bag.len() as u64, "the whole bag was read");
        assert_eq!(poses.len(), 40, "two per /tf message, one per pose topic");
        let tool: Vec<&RigidPose> = poses.iter().filter(|p| p.body == "tool").collect();
        assert_eq!(tool.len(), 10);
        assert_eq!(tool[3].frame_id, "base");
        assert_eq!(tool[3].time_ns, 3_000_000_500);
        assert_eq!(tool[3].log_time_ns, 1_030_000_000);
        assert_eq!(tool[3].translation_m, [0.1 * 3.0, -0.5, 0.25]);
        assert_eq!(tool[3].rotation_xyzw, [0.0, 0.6, 0.0, 0.8]);
        let ee: Vec<&RigidPose> = poses.iter().filter(|p| p.topic == "/vicon/EE/EE").collect();
        assert_eq!(
            (ee[2].body.as_str(), ee[2].translation_m),
            ("EE", [0.5, 0.5, 1.5])
        );
        let table: Vec<&RigidPose> = poses.iter().filter(|p| p.topic == "/table_pose").collect();
        assert_eq!(
            table[4].body, "/table_pose",
            "a PoseStamped names its body by the topic"
        );
        assert_eq!(table[4].translation_m, [-1.0, -2.0, 4.0]);
        assert_eq!(table[4].rotation_xyzw, [0.0, 0.0, 1.0, 0.0]);
        assert_eq!(table[4].time_ns, 4_000_000_007);
        // Only the topics asked for.
        let only: Vec<RigidPose> =
            PoseReader::from_reader("bag.mcap", Cursor::new(bag.clone()), &["/vicon/EE/EE"])
                .collect::<Result<_, _>>()
                .unwrap();
        assert_eq!(only.len(), 10);
        let joints: Vec<_> = JointStateReader::from_reader("bag.mcap", Cursor::new(bag.clone()), &[])
            .collect::<Result<Vec<_>, _>>()
            .unwrap();
        assert_eq!(joints.len(), 10);
        assert_eq!(joints[5].names, ["j1", "j2", "j3"]);
        assert_eq!(joints[5].positions, [0.5, -0.2, 0.3]);
        assert_eq!(joints[5].time_ns, 5_000_000_009);
        assert_eq!(joints[5].topic, "/joint_states");
        let e = JointStateReader::from_reader("bag.mcap", Cursor::new(bag), &["/tf"])
            .find_map(|r| r.err())
            .unwrap();
        assert!(
            e.to_string()
                .contains("expected one of sensor_msgs/msg/JointState"),
            "{e}"
        );
    }
}

#[test]
fn cdr_joint_state_byte_by_byte() {
    // JointState{stamp 7 s 9 ns, frame "base", names [j1, j2], positions [0.5, -1.25]}, CDR LE,
    // alignment counted from after the 4-byte encapsulation header.
    let mut b = vec![0u8, 1, 0, 0];
    b.extend(7i32.to_le_bytes());
    b.extend(9u32.to_le_bytes());
    b.extend(5u32.to_le_bytes());
    b.extend(b"base\0");
    b.extend([0; 3]); // to 4-byte alignment (body offset 17 -> 20)
    b.extend(2u32.to_le_bytes());
    b.extend(3u32.to_le_bytes());
    b.extend(b"j1\0");
    b.extend([0; 1]);
    b.extend(3u32.to_le_bytes());
    b.extend(b"j2\0");
    b.extend([0; 1]); // body offset 40
    b.extend(2u32.to_le_bytes());
    b.extend([0; 4]); // f64 to 8-byte alignment (44 -> 48)
    b.extend(0.5f64.to_le_bytes());
    b.extend((-1.25f64).to_le_bytes());
    b.extend(0u32.to_le_bytes());
    b.extend(0u32.to_le_bytes());
    let m: msg::JointState = decode_cdr(&b).unwrap();
    assert_eq!(m.header.stamp.ns(), 7_000_000_009);
    assert_eq!(m.header.frame_id, "base");
    assert_eq!(m.name, ["j1", "j2"]);
    assert_eq!(m.position, [0.5, -1.25]);
    assert!(m.velocity.is_empty() && m.effort.is_empty());
    assert_eq!(encode_cdr(&m).unwrap(), b, "the encoder writes the same bytes");
    // Big-endian encapsulation.
    let mut be = vec![0u8, 0, 0, 0];
    be.extend(1i32.to_be_bytes());
    be.extend(2u32.to_be_bytes());
    be.extend(1u32.to_be_bytes());
    be.extend(b"\0");
    let h: msg::Header = decode_cdr(&be).unwrap();
    assert_eq!((h.stamp.ns(), h.frame_id.as_str()), (1_000_000_002, ""));
    // Truncated and unknown encapsulations are errors, not panics.
    for n in 0..b.len() {
        assert!(decode_cdr::<msg::JointState>(&b[..n]).is_err(), "{n}");
    }
    assert!(decode_cdr::<msg::Header>(&[0, 9, 0, 0, 1, 2, 3, 4])
        .unwrap_err()
        .contains("encapsulation"));
}

#[test]
fn truncated_or_garbage_bag_is_an_input_error() {
    let bag = write_bag(Some(mcap::Compression::Zstd));
    for n in [0, 5, 8, 30, bag.len() / 2, bag.len() - 9, bag.len() - 1] {
        let r = list_topics_from("bag.mcap", Cursor::new(bag[..n].to_vec()));
        match r {
            Err(Error::Input { file, location, .. }) => {
                assert_eq!(file, "bag.mcap");
                assert!(location.starts_with("record "), "{location}");
            }
            other => panic!("{n} bytes: expected an input error, got {other:?}"),
        }
    }
    let e = PoseReader::from_reader("x.mcap", Cursor::new(b"Trajectories\n".repeat(50)), &[])
        .find_map(|r| r.err());
    assert!(matches!(e, Some(Error::Input { .. })), "{e:?}");
}

#[test]
fn joint_state_with_fewer_positions_than_names() {
    let mut out = Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new().create(&mut out).unwrap();
    let s = w.add_schema(JOINT_STATE, "ros2msg", b"").unwrap();
    let c = w
        .add_channel(s, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    let j = msg::JointState {
        header: header(1, 0, ""),
        name: vec!["a".into(), "b".into()],
        position: vec![1.0],
        velocity: vec![],
        effort: vec![],
    };
    let h = mcap::records::MessageHeader {
        channel_id: c,
        sequence: 1,
        log_time: 42,
        publish_time: 42,
    };
    w.write_to_known_channel(&h, &encode_cdr(&j).unwrap()).unwrap();
    w.finish().unwrap();
    drop(w);
    let e = JointStateReader::from_reader("j.mcap", Cursor::new(out.into_inner()), &[])
        .find_map(|r| r.err())
        .unwrap();
    let text = e.to_string();
    assert!(text.starts_with("j.mcap: record "), "{text}");
    assert!(
        text.contains("/joint_states at log time 42 ns: 2 joint names but 1 positions"),
        "{text}"
    );
}

/// Throughput of the pose reader on a generated zstd bag of TFMessages (`DHCAL_MCAP_BENCH_MB`
/// of CDR payload, default 100). Not a timed assertion: it prints MB/s of file and of payload.
/// Run with `cargo test --release -p dhcal-core --test formats_ros2 -- --ignored --nocapture throughput`.
#[test]
#[ignore]
fn throughput() {
    let mb: usize = std::env::var("DHCAL_MCAP_BENCH_MB")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let path = std::env::temp_dir().join(format!("dhcal-mcap-bench-{}.mcap", std::process::id()));
    let mut payload = 0usize;
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .create(f)
            .unwrap();
        let s = w.add_schema(TF_MESSAGE, "ros2msg", b"").unwrap();
        let c = w.add_channel(s, "/tf", "cdr", &BTreeMap::new()).unwrap();
        let mut i = 0u32;
        while payload < mb << 20 {
            let x = i as f64 * 1e-3;
            let m = msg::TFMessage {
                transforms: (0..4)
                    .map(|k| {
                        transform(
                            "world",
                            &format!("body{k}"),
                            i as i32,
                            [x.sin(), x.cos(), x * k as f64],
                            [0.0, 0.0, x.sin(), x.cos()],
                        )
                    })
                    .collect(),
            };
            let data = encode_cdr(&m).unwrap();
            payload += data.len();
            let h = mcap::records::MessageHeader {
                channel_id: c,
                sequence: i,
                log_time: i as u64 * 1_000_000,
                publish_time: 0,
            };
            w.write_to_known_channel(&h, &data).unwrap();
            i += 1;
        }
        w.finish().unwrap();
    }
    let bytes = std::fs::metadata(&path).unwrap().len() as f64;
    let cpu0 = formats_support::cpu_seconds();
    let t = std::time::Instant::now();
    let mut n = 0usize;
    for p in PoseReader::open(&path, &[]).unwrap() {
        p.unwrap();
        n += 1;
    }
    let secs = t.elapsed().as_secs_f64();
    let cpu = formats_support::cpu_seconds().zip(cpu0).map(|(b, a)| b - a);
    std::fs::remove_file(&path).ok();
    eprintln!(
        "ros2 poses: {n} poses, file {:.0} MB ({:.0} MB/s), CDR payload {:.0} MB ({:.0} MB/s wall, {}), {secs:.2} s",
        bytes / 1e6,
        bytes / 1e6 / secs,
        payload as f64 / 1e6,
        payload as f64 / 1e6 / secs,
        cpu.map_or("CPU time unknown".into(), |c| format!("{:.0} MB/s of CPU time", payload as f64 / 1e6 / c))
    );
}

/// Every pose and joint sample carries the MCAP record of its message, the number this
/// reader's errors use: the transforms of one TFMessage share it, consecutive messages count
/// up by one, and a message that fails to decode is the next record after the last sample.
#[test]
fn samples_name_their_record() {
    let bag = formats_support::write_bag(Some(mcap::Compression::Zstd));
    let poses: Vec<RigidPose> = PoseReader::from_reader("bag.mcap", Cursor::new(bag.clone()), &["/tf"])
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(poses.len(), 20);
    for pair in poses.chunks(2) {
        assert_eq!(pair[0].record, pair[1].record, "one TFMessage, one record");
    }
    assert!(poses.windows(3).all(|w| w[0].record < w[2].record));
    // JointStates: two good ones, then one with a position missing.
    let mut out = Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new().create(&mut out).unwrap();
    let s = w.add_schema(JOINT_STATE, "ros2msg", b"").unwrap();
    let c = w
        .add_channel(s, "/joint_states", "cdr", &BTreeMap::new())
        .unwrap();
    for (k, n) in [2usize, 2, 1].iter().enumerate() {
        let j = msg::JointState {
            header: header(k as i32, 0, ""),
            name: vec!["a".into(), "b".into()],
            position: vec![1.0; *n],
            velocity: vec![],
            effort: vec![],
        };
        let h = mcap::records::MessageHeader {
            channel_id: c,
            sequence: k as u32,
            log_time: k as u64,
            publish_time: k as u64,
        };
        w.write_to_known_channel(&h, &encode_cdr(&j).unwrap()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let got: Vec<_> = JointStateReader::from_reader("j.mcap", Cursor::new(out.into_inner()), &[]).collect();
    assert_eq!(got.len(), 3);
    let (a, b) = (got[0].as_ref().unwrap(), got[1].as_ref().unwrap());
    assert_eq!(b.record, a.record + 1);
    let e = got[2].as_ref().unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("j.mcap: record {}: ", b.record + 1)),
        "{e}"
    );
}

#[test]
fn static_tf_topics() {
    use dhcal_core::formats::ros2::is_static_tf_topic;
    for t in ["/tf_static", "tf_static", "/robot1/tf_static"] {
        assert!(is_static_tf_topic(t), "{t}");
    }
    for t in ["/tf", "/tf_static_not", "/tf_static/x", "/vicon/tf_statics"] {
        assert!(!is_static_tf_topic(t), "{t}");
    }
}
