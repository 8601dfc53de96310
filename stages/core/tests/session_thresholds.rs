//! The numeric settings of a session (`extract` and `table`) are refused where session.json is
//! first read, naming session.json and the field path, not later as a fault of a recording: a
//! negative `pair_tolerance_m` or `max_residual_m` used to pass `dhcal-plan`.

use dhcal_core::session::Session;
use dhcal_testkit::Scratch;
use serde_json::{json, Value};

fn minimal() -> Value {
    let j = |name: &str, col: &str| json!({"joint": name, "column": col, "counts_per_rev": 16384.0});
    json!({
        "schema": "dhcal.session/1", "name": "s", "robot": "robot.json", "board": "board.json",
        "markers": {"base": [
            {"name": "B1", "position_m": [0.1, 0.1, 0.0]},
            {"name": "B2", "position_m": [-0.1, 0.1, 0.0]},
            {"name": "B3", "position_m": [0.0, -0.12, 0.02]}], "end_effector": "TCP"},
        "encoders": {"joints": [j("j1", "c1"), j("j2", "c2"), j("j3", "c3")]},
        "recordings": [{"name": "normal", "use": "calibration", "vicon": "v.csv",
            "encoders": "e.csv", "visits": ["c01", "c02"]}],
        "fits": [{"name": "all", "recordings": ["normal"]}]
    })
}

fn read(doc: &Value) -> dhcal_core::Result<Session> {
    let dir = Scratch::new("session-thresholds");
    let p = dir.join("session.json");
    std::fs::write(&p, serde_json::to_vec(doc).unwrap()).unwrap();
    Session::read(&p)
}

#[test]
fn every_threshold_out_of_range_is_refused_naming_session_json_and_the_field() {
    read(&minimal()).expect("the minimal session is valid");
    let mut zero_trim = minimal();
    zero_trim["extract"] = json!({"trim_s": 0.0});
    read(&zero_trim).expect("trim_s may be 0");
    for (section, field, bad) in [
        ("extract", "pair_tolerance_m", -0.06),
        ("extract", "pair_tolerance_m", 0.0),
        ("extract", "max_joint_speed_rad_s", -1.0),
        ("extract", "max_marker_speed_m_s", 0.0),
        ("extract", "min_dwell_s", -1.0),
        ("extract", "trim_s", -0.2),
        ("table", "max_residual_m", -0.001),
        ("table", "max_residual_m", 0.0),
    ] {
        let mut d = minimal();
        d[section] = json!({ field: bad });
        let e = read(&d).unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.exit_code(), 2, "{msg}");
        assert!(
            msg.contains("session.json: field ") && msg.contains(&format!("{section}.{field}")),
            "{section}.{field} = {bad}: {msg}"
        );
        assert!(msg.contains("expected a finite number"), "{msg}");
    }
}
