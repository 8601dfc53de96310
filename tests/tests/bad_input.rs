//! Bad input through make: a truncated CSV, a missing marker column, a missing dwell and an
//! unknown schema version each fail with exit code 2 from the stage, a message naming the file
//! and the line or field, and no artefact (nor temporary file) left behind. Also the runs'
//! base-only registration: made without the board, refused where cavities are needed.

use std::path::{Path, PathBuf};

use dhcal_e2e::*;

/// A fresh small session in its own scratch folder.
fn session(name: &str) -> (PathBuf, PathBuf) {
    let dir = scratch(name);
    let s = simulate(&dir, &small_geometric());
    (dir, s)
}

/// Run make, expect the stage to fail with exit 2 and a message containing every `needle`,
/// and `artefact` (relative to the output folder) not to exist.
fn expect_exit2(dir: &Path, session: &Path, needles: &[&str], artefact: &str) {
    let out = dir.join("out");
    let o = make("calibrate", &session.display().to_string(), &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "make succeeded on bad input");
    assert!(err.contains("Error 2"), "the stage did not exit with 2:\n{err}");
    for n in needles {
        assert!(err.contains(n), "the message does not name {n:?}:\n{err}");
    }
    let a = out.join("session").join(artefact);
    assert!(!a.exists(), "{} was left behind", a.display());
    if out.exists() {
        for f in files(&out) {
            assert!(
                !f.display().to_string().ends_with(".tmp"),
                "temporary file {} left behind",
                f.display()
            );
        }
    }
}

fn truncate(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let cut = bytes.len() * 3 / 5;
    // Cut inside a row: step back to a byte that is not a line end.
    let cut = (1..cut)
        .rev()
        .find(|&i| bytes[i] != b'\n' && bytes[i - 1] != b'\n')
        .unwrap();
    std::fs::write(path, &bytes[..cut]).unwrap();
}

#[test]
fn truncated_vicon_csv() {
    let (dir, s) = session("bad-truncated-vicon");
    truncate(&s.join("normal/vicon.csv"));
    expect_exit2(&dir, &s, &["normal/vicon.csv", "line "], "normal/mocap.mcap");
}

#[test]
fn truncated_encoder_csv() {
    let (dir, s) = session("bad-truncated-encoders");
    truncate(&s.join("roll/encoders.csv"));
    expect_exit2(
        &dir,
        &s,
        &["roll/encoders.csv", "line ", "truncated"],
        "roll/joints.mcap",
    );
}

#[test]
fn missing_marker_column() {
    let (dir, s) = session("bad-missing-marker");
    let p = s.join("pitch/vicon.csv");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("Robot:B3", "Robot:Bx", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["pitch/mocap.mcap", "marker Robot:B3", "missing"],
        "pitch/cavities.json",
    );
}

#[test]
fn missing_dwell() {
    let (dir, s) = session("bad-missing-dwell");
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    // The session promises one more cavity visit than the recording holds.
    v["recordings"][0]["visits"]
        .as_array_mut()
        .unwrap()
        .push("c03".into());
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["normal/joints.mcap", "dwells", "missing"],
        "normal/observations.json",
    );
}

#[test]
fn unknown_session_schema_version() {
    let (dir, s) = session("bad-schema-session");
    let p = s.join("session.json");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("dhcal.session/1", "dhcal.session/2", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["session.json", "field schema", "major version 2"],
        "plan.mk",
    );
}

#[test]
fn unknown_board_schema_version() {
    let (dir, s) = session("bad-schema-board");
    let p = s.join("board.json");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("dhcal.board/1", "dhcal.board/7", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["board.json", "field schema", "major version 7"],
        "normal/cavities.json",
    );
}

#[test]
fn registration_residual_above_tolerance() {
    let (dir, s) = session("bad-registration");
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    // A base marker 5 mm from where the session says it is.
    let x = v["markers"]["base"][1]["position_m"][0].as_f64().unwrap();
    v["markers"]["base"][1]["position_m"][0] = (x + 0.005).into();
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["mocap.mcap", "marker Robot:B", "registration residual"],
        "normal/cavities.json",
    );
}

#[test]
fn dwell_far_from_its_cavity() {
    let (dir, s) = session("bad-visiting-order");
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    // Swap two distant cavities in the visiting order.
    let visits = v["recordings"][0]["visits"].as_array_mut().unwrap();
    visits.swap(0, 10);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["normal/joints.mcap", "dwell 1 at", "cavity \"c11\""],
        "normal/observations.json",
    );
}

#[test]
fn verification_without_end_effector_marker() {
    let (dir, s) = session("bad-no-tcp");
    let p = s.join("verify/vicon.csv");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("Robot:TCP", "Robot:Other", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &["verify/mocap.mcap", "marker Robot:TCP", "missing"],
        "verify/observations.json",
    );
}

#[test]
fn misspelt_encoder_field() {
    let (dir, s) = session("bad-encoder-field");
    let p = s.join("session.json");
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replacen("\"zero_counts\"", "\"zero_count\"", 1);
    std::fs::write(&p, text).unwrap();
    expect_exit2(
        &dir,
        &s,
        &[
            "session.json",
            "field encoders.joints[0].zero_count",
            "unknown field",
        ],
        "plan.mk",
    );
}

/// Edit the session.json of `s` as JSON.
fn edit_session(s: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = s.join("session.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

#[test]
fn closed_loop_run_with_an_unknown_model() {
    let (dir, s) = session("bad-closed-loop-model");
    edit_session(&s, |v| v["closed_loop"]["runs"][1]["model"] = "nope".into());
    expect_exit2(
        &dir,
        &s,
        &["session.json", "field closed_loop.runs[1].model", "\"nope\""],
        "plan.mk",
    );
}

#[test]
fn closed_loop_trajectory_run_once() {
    // One lap gives no path repeatability: extraction refuses the run, naming the field.
    let (dir, s) = session("bad-closed-loop-cycles");
    edit_session(&s, |v| v["closed_loop"]["path_cycles"] = 1.into());
    expect_exit2(
        &dir,
        &s,
        &["session.json", "field closed_loop.path_cycles", "at least 2"],
        "cl-nominal/run.json",
    );
}

#[test]
fn scenario_closed_loop_with_an_unknown_fit() {
    let dir = scratch("bad-scenario-closed-loop");
    let mut sc = small_geometric();
    sc["closed_loop"]["fits"] = serde_json::json!(["all", "sideways"]);
    let p = dir.join("scenario.json");
    std::fs::write(&p, serde_json::to_vec_pretty(&sc).unwrap()).unwrap();
    let o = std::process::Command::new(bin_dir().join("dhcal-simulate"))
        .arg("--truth")
        .arg(repo_root().join("pipelines/demo/truth.robot.json"))
        .arg("--scenario")
        .arg(&p)
        .arg("--output-dir")
        .arg(dir.join("session"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("scenario.json")
            && err.contains("field closed_loop.fits[1]")
            && err.contains("sideways"),
        "{err}"
    );
    assert!(!dir.join("session/session.json").exists());
}

#[test]
fn verify_refuses_a_run_with_one_cycle_or_of_another_kind() {
    let dir = scratch("bad-run-json");
    let obs = dir.join("obs.json");
    std::fs::write(
        &obs,
        r#"{"schema": "dhcal.observations/1", "frame": "base", "points": [{"id": "p", "joints_rad": [0.1, -0.5, 0.2], "position_m": [0.3, 0.0, 0.2]}]}"#,
    )
    .unwrap();
    let run = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let o = std::process::Command::new(bin_dir().join("dhcal-verify"))
            .arg("--nominal")
            .arg(repo_root().join("pipelines/demo/nominal.robot.json"))
            .arg("--observations")
            .arg(&obs)
            .arg("--run")
            .arg(&p)
            .arg("--output")
            .arg(dir.join("verification.json"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2));
        assert!(!dir.join("verification.json").exists());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let prov = r#""provenance": {"stage": "dhcal-extract", "version": "0", "inputs": {}, "parameters": {}}"#;
    let one = format!(
        r#"{{"schema": "dhcal.run/1", "run": "cl-x", "model": "all", "paths": [], {prov}, "poses": [
            {{"id": "P9", "cycle": 1, "commanded_m": [0.3, 0, 0.2], "attained_m": [0.3, 0, 0.2], "frames": 5,
              "joints_rad": [0, 0, 0], "dwell_s": [0, 1]}}]}}"#
    );
    let err = run("one.run.json", &one);
    assert!(
        err.contains("one.run.json") && err.contains("P9") && err.contains("at least 2"),
        "{err}"
    );
    let err = run("other.run.json", &one.replace("dhcal.run/1", "dhcal.run/2"));
    assert!(
        err.contains("other.run.json") && err.contains("field schema"),
        "{err}"
    );
    let err = run(
        "field.run.json",
        &one.replace("\"frames\": 5", "\"frames\": \"five\""),
    );
    assert!(err.contains("field.run.json") && err.contains("frames"), "{err}");
}

#[test]
fn runs_register_the_base_alone_and_calibration_refuses_that() {
    // The small session's runs are recorded with the board taken away.
    let (dir, s) = session("base-only");
    let out = dir.join("out");
    let art = out.join("session");
    for goal in ["cl-all/base.json", "normal/joints.mcap", "normal/mocap.mcap"] {
        let o = make(
            &art.join(goal).display().to_string(),
            &s.display().to_string(),
            &out,
        );
        assert!(
            o.status.success(),
            "make {goal} failed:\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let base: serde_json::Value =
        serde_json::from_slice(&std::fs::read(art.join("cl-all/base.json")).unwrap()).unwrap();
    assert!(base.get("board").is_none(), "{base}");
    let regs = base["registrations"].as_array().unwrap();
    assert_eq!(regs.len(), 1);
    assert_eq!(regs[0]["from"], "base");
    assert_eq!(base["cavities"].as_array().unwrap().len(), 0);
    assert!(validate_artefacts(&art.join("cl-all")).contains(&"cavities".to_string()));
    // One stage with `--flag value` pairs: its exit code and stderr.
    let stage = |name: &str, args: &[(&str, PathBuf)]| {
        let mut c = std::process::Command::new(bin_dir().join(name));
        for (flag, value) in args {
            c.arg(flag).arg(value);
        }
        let o = c.output().unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    // The board really is out of that recording: registering it fails, naming a board marker.
    let (code, err) = stage(
        "dhcal-table",
        &[
            ("--board", s.join("board.json")),
            ("--mocap", art.join("cl-all/mocap.mcap")),
            ("--session", s.join("session.json")),
            ("--output", dir.join("with-board.json")),
        ],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("missing: the recording has no marker"), "{err}");
    assert!(!dir.join("with-board.json").exists());
    // A calibration recording cannot use a base-only registration: there are no cavities.
    let (code, err) = stage(
        "dhcal-extract",
        &[
            ("--session", s.join("session.json")),
            ("--recording", PathBuf::from("normal")),
            ("--robot", s.join("robot.json")),
            ("--joints", art.join("normal/joints.mcap")),
            ("--cavities", art.join("cl-all/base.json")),
            ("--mocap", art.join("normal/mocap.mcap")),
            ("--output", dir.join("obs.json")),
        ],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("base.json") && err.contains("base-only registration"),
        "{err}"
    );
    assert!(!dir.join("obs.json").exists());
}
