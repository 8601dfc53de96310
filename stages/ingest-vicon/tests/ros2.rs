//! ROS 2 bags into `mocap.mcap`: the real nav2 bag's `/tf` (read from ../shared, GPL-3.0, never
//! copied; the tests skip with a message when it is absent) is a tree of several parent frames,
//! refused unless `--tf-parent` picks one, `odom` giving the first `odom -> base_link`
//! transform of its SOURCE.md, with `/tf_static` left out with a note; `--list` names the four
//! topics; a bag without the asked-for topic is refused with exit 2. Bags written here: frames
//! in stamp order, one per stamp, whatever order the messages come in; a body with two poses at
//! one stamp refused; a non-finite translation a gap.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_core::formats::ros2::{encode_cdr, msg, TF_MESSAGE};
use dhcal_core::mcap_io::{MarkerMsg, Stream, StreamReader};
use dhcal_ingest_vicon::Ros2Options;
use dhcal_testkit::{assert_exit, Scratch};

/// The nav2 bag (GPL-3.0 test data, read from the shared folder only), or None after a SKIP
/// line when it is absent (a failure under DHCAL_REQUIRE_EXTERNAL=1).
fn nav2() -> Option<PathBuf> {
    dhcal_testkit::external("data/external/evo-nav2-mcap/nav2_turtlebot.mcap")
}

fn tf(topic: &str, parent: Option<&str>) -> Ros2Options {
    Ros2Options {
        topics: if topic.is_empty() {
            vec![]
        } else {
            vec![topic.to_string()]
        },
        bodies: vec![],
        tf_parent: parent.map(str::to_string),
    }
}

/// Channel metadata, marker names and frames of a mocap.mcap.
type Mocap = (BTreeMap<String, String>, Vec<String>, Vec<(u64, MarkerMsg)>);

fn read(out: &Path) -> Mocap {
    let r: StreamReader<_, MarkerMsg> = StreamReader::open(out, Stream::Markers).unwrap();
    let meta = r.metadata().clone();
    let names = r.names("markers").unwrap();
    let frames = r.collect::<dhcal_core::Result<Vec<_>>>().unwrap();
    (meta, names, frames)
}

/// `odom` of nav2's /tf: its 2639 `odom -> base_link` transforms, one frame each, in time order,
/// the first one SOURCE.md's.
#[test]
fn nav2_tf_ingests_one_parent_frame() {
    let Some(bag) = nav2() else { return };
    let d = Scratch::new("vicon-nav2");
    let out = d.join("mocap.mcap");
    let done = dhcal_ingest_vicon::run_ros2(&bag, &out, &tf("/tf", Some("odom")), true).unwrap();
    assert_eq!(done.frames, 2639);
    assert_eq!(done.notes.len(), 1, "{:?}", done.notes);
    assert!(
        done.notes[0].contains("skipped 4645")
            && done.notes[0].contains("\"base_link\" (3724 transforms)")
            && done.notes[0].contains("\"map\" (921 transforms)"),
        "{:?}",
        done.notes
    );
    let (meta, names, frames) = read(&out);
    assert_eq!(names, ["base_link"]);
    assert_eq!(meta["frame_id"], "odom");
    assert_eq!(frames.len(), 2639);
    assert!(frames.windows(2).all(|w| w[0].0 < w[1].0), "log times increase");
    assert_eq!(frames[0].1.time_s, 0.0);
    let p = frames[0].1.positions_m[0].expect("base_link in the first frame");
    assert!(
        (p[0] + 2.8019).abs() < 1e-4 && (p[1] - 1.0978).abs() < 1e-4 && p[2].abs() < 1e-9,
        "{p:?}"
    );
}

/// nav2's /tf has the parents odom, base_link and map: refused (exit 2), naming each with its
/// count and the flag; with every pose topic (the default) /tf_static is left out with a note.
#[test]
fn nav2_several_parents_are_refused_unless_one_is_picked() {
    let Some(bag) = nav2() else { return };
    let d = Scratch::new("vicon-nav2-parents");
    let out = d.join("mocap.mcap");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-vicon"))
            .args([
                "--input",
                bag.to_str().unwrap(),
                "--output",
                out.to_str().unwrap(),
            ])
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for want in [
        "nav2_turtlebot.mcap",
        "header.frame_id",
        "3 parent frames",
        "\"base_link\" (3724 transforms)",
        "\"map\" (921 transforms)",
        "\"odom\" (2639 transforms)",
        "--tf-parent",
    ] {
        assert!(err.contains(want), "{want:?} in {err}");
    }
    assert!(!out.exists());
    let o = run(&["--tf-parent", "base_link"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("note: left out 29 static transform(s) of /tf_static"),
        "{err}"
    );
    assert!(err.contains("skipped 3560 with other parents"), "{err}");
    let (meta, names, frames) = read(&out);
    assert_eq!(names, ["left_wheel", "right_wheel"], "no static child frame");
    assert_eq!(meta["frame_id"], "base_link");
    assert_eq!(frames.len(), 1862);
    assert!(frames.iter().all(|(_, m)| m.time_s >= 0.0));
    assert!(frames.windows(2).all(|w| w[0].0 < w[1].0));
    let o = run(&["--tf-parent", "world"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("\"world\"") && err.contains("\"odom\" (2639 transforms)"),
        "{err}"
    );
    let o = run(&["--topic", "/tf_static"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("static"), "{err}");
}

#[test]
fn list_and_missing_topic() {
    let Some(bag) = nav2() else { return };
    let text = dhcal_ingest_vicon::list(&bag).unwrap();
    for t in ["/odom", "/tf", "/tf_static", "/amcl_pose"] {
        assert!(text.contains(t), "{text}");
    }
    let d = Scratch::new("vicon-nav2-missing");
    let out = d.join("mocap.mcap");
    let run = Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-vicon"))
        .args([
            "--input",
            bag.to_str().unwrap(),
            "--topic",
            "/vicon/arm",
            "--output",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_exit(&run, 2);
    assert!(!out.exists());
}

/// The `dhcal.gaps` record counts the missing samples of every marker: the pyomeca Nexus
/// export (Apache-2.0 fixture) has 305 of them, as its SOURCE.md states.
#[test]
fn gaps_are_counted_per_marker() {
    let csv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../core/tests/fixtures/pyomeca-nexus/markers.csv");
    let d = Scratch::new("vicon-gaps");
    let out = d.join("mocap.mcap");
    let done = dhcal_ingest_vicon::run(&csv, &out, false, true).unwrap();
    assert_eq!(done.frames, 580);
    assert!(done.notes.is_empty());
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
    let idx = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "dhcal.gaps")
        .expect("a dhcal.gaps record");
    let meta = mcap::read::metadata(&bytes, idx).unwrap();
    assert_eq!(meta.metadata["frames"], "580");
    let per: std::collections::BTreeMap<String, u64> =
        serde_json::from_str(&meta.metadata["missing_samples"]).unwrap();
    assert_eq!(per.len(), 51);
    assert_eq!(per.values().sum::<u64>(), 305);
}

/// A frame as written: log time, time_s, positions.
type Frame = (u64, f64, Vec<Option<[f64; 3]>>);

/// A bag of `TFMessage`s: (topic, messages of (parent, child, stamp s, stamp ns, translation)).
type Tf<'a> = (&'a str, Vec<(&'a str, &'a str, i32, u32, [f64; 3])>);

fn write_tf_bag(path: &Path, messages: &[Tf<'_>]) {
    let mut out = std::io::Cursor::new(Vec::new());
    let mut w = mcap::WriteOptions::new().create(&mut out).unwrap();
    let schema = w.add_schema(TF_MESSAGE, "ros2msg", b"").unwrap();
    let mut channels = BTreeMap::new();
    for (k, (topic, transforms)) in messages.iter().enumerate() {
        let c = *channels
            .entry(topic.to_string())
            .or_insert_with(|| w.add_channel(schema, topic, "cdr", &BTreeMap::new()).unwrap());
        let m = msg::TFMessage {
            transforms: transforms
                .iter()
                .map(|(parent, child, sec, nanosec, t)| msg::TransformStamped {
                    header: msg::Header {
                        stamp: msg::Time {
                            sec: *sec,
                            nanosec: *nanosec,
                        },
                        frame_id: parent.to_string(),
                    },
                    child_frame_id: child.to_string(),
                    transform: msg::Transform {
                        translation: msg::Vector3 {
                            x: t[0],
                            y: t[1],
                            z: t[2],
                        },
                        rotation: msg::Quaternion {
                            x: 0.0,
                            y: 0.0,
                            z: 0.0,
                            w: 1.0,
                        },
                    },
                })
                .collect(),
        };
        let h = mcap::records::MessageHeader {
            channel_id: c,
            sequence: k as u32,
            log_time: k as u64,
            publish_time: k as u64,
        };
        w.write_to_known_channel(&h, &encode_cdr(&m).unwrap()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    std::fs::write(path, out.into_inner()).unwrap();
}

/// Stamps out of order and one stamp's bodies over two messages: one frame per stamp, in stamp
/// order, time from the first stamp; a /tf_static stamped 0 is left out (no frame at time 0,
/// no -1 s), with a note; a NaN translation is a gap.
#[test]
fn frames_are_stamps_in_order_and_static_transforms_are_left_out() {
    let d = Scratch::new("vicon-ros2-order");
    let bag = d.join("bag.mcap");
    write_tf_bag(
        &bag,
        &[
            ("/tf_static", vec![("world", "table", 0, 0, [9.0, 9.0, 9.0])]),
            ("/tf", vec![("world", "a", 10, 500_000_000, [1.0, 0.0, 0.0])]),
            ("/tf", vec![("world", "b", 10, 500_000_000, [2.0, 0.0, 0.0])]),
            ("/tf", vec![("world", "a", 10, 0, [3.0, 0.0, 0.0])]),
            (
                "/tf",
                vec![
                    ("world", "b", 10, 0, [4.0, 0.0, 0.0]),
                    ("world", "a", 11, 0, [f64::NAN, 0.0, 0.0]),
                ],
            ),
            ("/tf", vec![("world", "b", 11, 0, [6.0, 0.0, 0.0])]),
        ],
    );
    let out = d.join("mocap.mcap");
    let done = dhcal_ingest_vicon::run_ros2(&bag, &out, &tf("", None), true).unwrap();
    assert_eq!(done.frames, 3);
    assert!(
        done.notes
            .iter()
            .any(|n| n.contains("left out 1 static transform(s) of /tf_static")),
        "{:?}",
        done.notes
    );
    assert!(
        done.notes.iter().any(|n| n.contains("not in stamp order")),
        "{:?}",
        done.notes
    );
    let (meta, names, frames) = read(&out);
    assert_eq!(names, ["a", "b"], "the static child is no marker");
    assert_eq!(meta["frame_id"], "world");
    assert_eq!(meta["rate_hz"], "2", "3 stamps over 1 s");
    let got: Vec<Frame> = frames
        .into_iter()
        .map(|(t, m)| (t, m.time_s, m.positions_m))
        .collect();
    assert_eq!(
        got,
        [
            (0, 0.0, vec![Some([3.0, 0.0, 0.0]), Some([4.0, 0.0, 0.0])]),
            (
                500_000_000,
                0.5,
                vec![Some([1.0, 0.0, 0.0]), Some([2.0, 0.0, 0.0])]
            ),
            (1_000_000_000, 1.0, vec![None, Some([6.0, 0.0, 0.0])]),
        ]
    );
}

/// Two parents: refused naming both and their counts; `--tf-parent` takes one, says how many
/// it skipped; a parent no transform has is refused. A body with two different poses at one
/// stamp is refused naming the record; the same pose twice is one.
#[test]
fn parents_and_duplicate_poses() {
    let d = Scratch::new("vicon-ros2-parents");
    let bag = d.join("bag.mcap");
    write_tf_bag(
        &bag,
        &[
            (
                "/tf",
                vec![
                    ("map", "odom", 1, 0, [0.0, 0.0, 0.0]),
                    ("odom", "base", 1, 0, [1.0, 0.0, 0.0]),
                ],
            ),
            ("/tf", vec![("odom", "base", 2, 0, [2.0, 0.0, 0.0])]),
            ("/tf", vec![("odom", "base", 2, 0, [2.0, 0.0, 0.0])]),
        ],
    );
    let out = d.join("mocap.mcap");
    let e = dhcal_ingest_vicon::run_ros2(&bag, &out, &tf("", None), true).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    let text = e.to_string();
    assert!(
        text.contains("bag.mcap")
            && text.contains("2 parent frames")
            && text.contains("\"map\" (1 transforms)")
            && text.contains("\"odom\" (3 transforms)")
            && text.contains("--tf-parent"),
        "{text}"
    );
    assert!(!out.exists());
    let done = dhcal_ingest_vicon::run_ros2(&bag, &out, &tf("", Some("odom")), true).unwrap();
    assert_eq!(done.frames, 2, "the repeated identical pose is one");
    assert!(
        done.notes
            .iter()
            .any(|n| n.contains("skipped 1 with other parents: \"map\" (1 transforms)")),
        "{:?}",
        done.notes
    );
    let (_, names, frames) = read(&out);
    assert_eq!(names, ["base"]);
    assert_eq!(frames[1].1.positions_m, [Some([2.0, 0.0, 0.0])]);
    let e = dhcal_ingest_vicon::run_ros2(&bag, &d.join("x.mcap"), &tf("", Some("world")), true).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("\"world\""), "{e}");
    // The same body and stamp with two different translations.
    write_tf_bag(
        &bag,
        &[
            ("/tf", vec![("odom", "base", 1, 0, [1.0, 0.0, 0.0])]),
            ("/tf", vec![("odom", "base", 1, 0, [1.5, 0.0, 0.0])]),
        ],
    );
    let e = dhcal_ingest_vicon::run_ros2(&bag, &d.join("y.mcap"), &tf("", None), true).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    let text = e.to_string();
    assert!(
        text.contains("record ") && text.contains("\"base\"") && text.contains("two different poses"),
        "{text}"
    );
    assert!(!d.join("y.mcap").exists());
}

/// `--tf-parent` on a CSV is a usage error; `--keep-model-outputs` on a bag too.
#[test]
fn ros2_flags_elsewhere_are_usage_errors() {
    let csv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../core/tests/fixtures/pyomeca-nexus/markers.csv");
    let d = Scratch::new("vicon-ros2-flags");
    let o = Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-vicon"))
        .args([
            "--input",
            csv.to_str().unwrap(),
            "--tf-parent",
            "odom",
            "--output",
        ])
        .arg(d.join("m.mcap"))
        .output()
        .unwrap();
    assert_exit(&o, 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--tf-parent"));
    let bag = d.join("bag.mcap");
    write_tf_bag(&bag, &[("/tf", vec![("odom", "base", 1, 0, [1.0, 0.0, 0.0])])]);
    let o = Command::new(env!("CARGO_BIN_EXE_dhcal-ingest-vicon"))
        .args([
            "--input",
            bag.to_str().unwrap(),
            "--keep-model-outputs",
            "--output",
        ])
        .arg(d.join("m.mcap"))
        .output()
        .unwrap();
    assert_exit(&o, 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--keep-model-outputs"));
    assert!(!d.join("m.mcap").exists());
}
