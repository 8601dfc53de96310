//! Fuzz target: the pose-table readers (CSV pose table, industrial_calibration YAML) must turn
//! any bytes into a table or an input error, never a panic or a hang; a table read holds at least
//! one row, one joint value per joint field in every row, finite numbers, unit quaternions and
//! unique ids.
#![no_main]

use dhcal_core::formats::poses::{self, CsvColumns, PoseTable};
use libfuzzer_sys::fuzz_target;

fn check(t: &PoseTable) {
    assert!(!t.rows.is_empty());
    for (k, r) in t.rows.iter().enumerate() {
        assert_eq!(r.joints.len(), t.joint_fields.len());
        assert!(r.joints.iter().chain(&r.position).all(|v| v.is_finite()));
        if let Some(q) = r.orientation_wxyz {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((n - 1.0).abs() < 1e-9, "{q:?}");
        }
        assert!(t.rows[..k].iter().all(|o| o.id != r.id));
    }
}

fuzz_target!(|data: &[u8]| {
    let joints = ["q1".to_string(), "q2".to_string()];
    let position = ["x".to_string(), "y".to_string(), "z".to_string()];
    let orientation = ["qw".to_string(), "qx".to_string(), "qy".to_string(), "qz".to_string()];
    for (ori, id) in [(None, None), (Some(&orientation), Some("id"))] {
        let cols = CsvColumns {
            joints: &joints,
            joints_from: "--joints",
            position: &position,
            orientation: ori,
            id,
        };
        if let Ok(t) = poses::read_csv("fuzz.csv", data, &cols) {
            check(&t);
        }
    }
    if let Ok(t) = poses::read_ical_yaml("fuzz.yaml", data) {
        check(&t);
    }
});
