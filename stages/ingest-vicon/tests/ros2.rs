//! ROS 2 bags into `mocap.mcap`: the real nav2 bag's `/tf` (read from ../shared, GPL-3.0, never
//! copied; the test skips with a message when it is absent) ingests with every body of the tree
//! as a marker and the first `odom -> base_link` transform of its SOURCE.md; `--list` names the
//! four topics; a bag without the asked-for topic is refused with exit 2.

use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_core::mcap_io::{MarkerMsg, Stream, StreamReader};

fn nav2() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/external/evo-nav2-mcap/nav2_turtlebot.mcap");
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "SKIP: {} is absent (GPL-3.0 test data, read from ../shared only)",
            p.display()
        );
        None
    }
}

#[test]
fn nav2_tf_ingests_as_rigid_bodies() {
    let Some(bag) = nav2() else { return };
    let out = std::env::temp_dir().join(format!("dhcal-nav2-{}.mcap", std::process::id()));
    let frames = dhcal_ingest_vicon::run_ros2(&bag, &out, &["/tf".to_string()], &[], true).unwrap();
    assert!(frames > 1000, "{frames} frames");
    let mut r: StreamReader<_, MarkerMsg> = StreamReader::open(&out, Stream::Markers).unwrap();
    let names = r.names("markers").unwrap();
    assert!(names.contains(&"base_link".to_string()), "{names:?}");
    let k = names.iter().position(|n| n == "base_link").unwrap();
    let (_, first) = r.next().unwrap().unwrap();
    let p = first.positions_m[k].expect("base_link in the first frame");
    assert!(
        (p[0] + 2.8019).abs() < 1e-4 && (p[1] - 1.0978).abs() < 1e-4 && p[2].abs() < 1e-9,
        "{p:?}"
    );
    let _ = std::fs::remove_file(&out);
}

#[test]
fn list_and_missing_topic() {
    let Some(bag) = nav2() else { return };
    let text = dhcal_ingest_vicon::list(&bag).unwrap();
    for t in ["/odom", "/tf", "/tf_static", "/amcl_pose"] {
        assert!(text.contains(t), "{text}");
    }
    let out = std::env::temp_dir().join(format!("dhcal-nav2-missing-{}.mcap", std::process::id()));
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
    assert_eq!(
        run.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(!out.exists());
}

/// The `dhcal.gaps` record counts the missing samples of every marker: the pyomeca Nexus
/// export (Apache-2.0 fixture) has 305 of them, as its SOURCE.md states.
#[test]
fn gaps_are_counted_per_marker() {
    let csv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../core/tests/fixtures/pyomeca-nexus/markers.csv");
    let out = std::env::temp_dir().join(format!("dhcal-gaps-{}.mcap", std::process::id()));
    let frames = dhcal_ingest_vicon::run(&csv, &out, true).unwrap();
    assert_eq!(frames, 580);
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
    let _ = std::fs::remove_file(&out);
}
