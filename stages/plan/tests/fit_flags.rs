//! A recorded session's fit entries may carry `free` and `fix` lists (dhcal-fit's `--free` /
//! `--fix`): dhcal-plan writes them as `FITFLAGS_<fit>`, each pattern shell-quoted, and refuses
//! a pattern that matches no parameter of the nominal model or that make cannot carry, naming
//! the field.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

fn session(fits: Value) -> Value {
    let base: Vec<Value> = [
        ("B1", [0.1, 0.1, 0.0]),
        ("B2", [-0.1, 0.1, 0.0]),
        ("B3", [0.0, -0.12, 0.02]),
    ]
    .iter()
    .map(|(n, p)| json!({"name": n, "position_m": p}))
    .collect();
    let joints: Vec<Value> = (1..=3)
        .map(|k| json!({"joint": format!("j{k}"), "column": format!("c{k}"), "counts_per_rev": 16384.0}))
        .collect();
    let calibration = json!({"name": "normal", "use": "calibration", "vicon": "v.csv", "encoders": "e.csv",
        "visits": ["c01", "c02"]});
    let verification = json!({"name": "verify", "use": "verification", "vicon": "w.csv", "encoders": "f.csv",
        "targets": [{"name": "p1", "position_m": [0.3, 0.0, 0.1]}]});
    json!({
        "schema": "dhcal.session/1", "name": "s", "robot": "robot.json", "board": "board.json",
        "markers": {"base": base, "end_effector": "TCP"},
        "encoders": {"joints": joints},
        "recordings": [calibration, verification],
        "fits": fits
    })
}

fn plan(name: &str, fits: Value) -> dhcal_core::Result<String> {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("plan-fit-flags-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/demo/nominal.robot.json");
    std::fs::copy(demo, dir.join("robot.json")).unwrap();
    let p = dir.join("session.json");
    std::fs::write(&p, serde_json::to_vec(&session(fits)).unwrap()).unwrap();
    dhcal_plan::plan(&p)
}

#[test]
fn free_and_fix_lists_become_quoted_fit_flags() {
    let out = plan(
        "ok",
        json!([
            {"name": "all", "recordings": ["normal"]},
            {"name": "all-nongeom", "recordings": ["normal"],
             "free": ["*.backlash_deg", "*.compliance_deg_per_nm"], "fix": ["j1.d_m"]}
        ]),
    )
    .unwrap();
    assert!(out.lines().any(|l| l == "FITFLAGS_all := "), "{out}");
    assert!(
        out.lines().any(|l| l
            == "FITFLAGS_all-nongeom := --free '*.backlash_deg' --free '*.compliance_deg_per_nm' --fix 'j1.d_m'"),
        "{out}"
    );
}

#[test]
fn a_pattern_matching_no_parameter_or_unsafe_for_make_is_refused_naming_the_field() {
    for (name, fits, field) in [
        (
            "typo",
            json!([{"name": "a", "recordings": ["normal"], "free": ["*.backlash_deg", "*.backlash"]}]),
            "fits[0].free[1]",
        ),
        (
            "space",
            json!([{"name": "a", "recordings": ["normal"], "fix": ["j1 d_m"]}]),
            "fits[0].fix[0]",
        ),
        (
            "empty",
            json!([{"name": "a", "recordings": ["normal"], "free": [""]}]),
            "fits[0].free[0]",
        ),
    ] {
        let e = plan(name, fits).unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.exit_code(), 2, "{msg}");
        assert!(msg.contains(&format!("field {field}")), "{name}: {msg}");
    }
}
