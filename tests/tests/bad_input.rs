//! Bad input through make: a truncated CSV, a missing marker column, a missing dwell and an
//! unknown schema version each fail with exit code 2 from the stage, a message naming the file
//! and the line or field, and no artefact (nor temporary file) left behind. Also the runs'
//! base-only registration: made without the board, refused where cavities are needed; and bad
//! flag values and empty inputs given to dhcal-fit and dhcal-model directly.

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

/// Run stage `name` with `args`: its exit code, stdout and stderr.
fn run_stage(name: &str, args: &[String]) -> (Option<i32>, String, String) {
    let o = std::process::Command::new(bin_dir().join(name))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn arg(flag: &str, p: &Path) -> String {
    format!("{flag}={}", p.display())
}

/// One observation of the demo arm, fitted or not: what the flags are checked against.
const ONE_POINT: &str = r#"{"schema": "dhcal.observations/1", "frame": "base", "points": [{"id": "p", "joints_rad": [0.1, -0.5, 0.2], "position_m": [0.3, 0.0, 0.2]}]}"#;

#[test]
fn fit_refuses_a_target_or_threshold_that_is_not_a_positive_number() {
    let dir = scratch("bad-fit-flags");
    let obs = dir.join("obs.json");
    std::fs::write(&obs, ONE_POINT).unwrap();
    let out = dir.join("calibrated.robot.json");
    let report = dir.join("fit.json");
    for (flag, value) in [
        ("--target-mean-error-m", "nan"),
        ("--target-mean-error-m", "inf"),
        ("--target-mean-error-m", "0"),
        ("--target-mean-error-m", "-0.0005"),
        ("--huber-delta-m", "NaN"),
        ("--huber-delta-m", "-0.001"),
    ] {
        let (code, _, err) = run_stage(
            "dhcal-fit",
            &[
                arg("--robot", &repo_root().join("pipelines/demo/nominal.robot.json")),
                arg("--observations", &obs),
                arg("--output", &out),
                arg("--report", &report),
                format!("{flag}={value}"),
            ],
        );
        assert_eq!(code, Some(2), "{flag}={value}: {err}");
        assert!(
            // (The shared value parser of every numeric flag, core::cli::finite_positive.)
            err.contains(flag) && err.contains("expected a finite number > 0"),
            "{flag}={value}: {err}"
        );
        assert!(
            !out.exists() && !report.exists(),
            "{flag}={value} wrote an output"
        );
    }
}

#[test]
fn fit_refuses_observations_without_points() {
    let dir = scratch("bad-fit-no-points");
    let obs = dir.join("empty.observations.json");
    std::fs::write(
        &obs,
        r#"{"schema": "dhcal.observations/1", "frame": "base", "points": []}"#,
    )
    .unwrap();
    let out = dir.join("calibrated.robot.json");
    let (code, _, err) = run_stage(
        "dhcal-fit",
        &[
            arg("--robot", &repo_root().join("pipelines/demo/nominal.robot.json")),
            arg("--observations", &obs),
            arg("--output", &out),
        ],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "{}: field points: no observation points to fit (expected at least one)",
            obs.display()
        )),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn model_fk_refuses_non_finite_or_miscounted_joint_values() {
    let robot = repo_root().join("pipelines/demo/nominal.robot.json");
    for (joints, needles) in [
        (
            "--joints-rad=0.1,0.2,nan",
            &["--joints-rad: value 3 of 3 is NaN"][..],
        ),
        (
            "--joints-rad=-inf,0.2,0.3",
            &["--joints-rad: value 1 of 3 is -inf"],
        ),
        ("--joints-deg=10,inf,45", &["--joints-deg: value 2 of 3 is inf"]),
        (
            "--joints-deg=10,-30,45,5",
            &["--joints-deg: model ", "got 4 joint values"],
        ),
        (
            "--joints-rad=0.1,0.2",
            &["--joints-rad: model ", "got 2 joint values"],
        ),
    ] {
        let (code, out, err) = run_stage(
            "dhcal-model",
            &["fk".into(), arg("--robot", &robot), joints.into()],
        );
        assert_eq!(code, Some(2), "{joints}: {err}");
        for n in needles {
            assert!(
                err.contains(n),
                "{joints}: the message does not name {n:?}: {err}"
            );
        }
        assert!(out.is_empty(), "{joints} printed {out}");
    }
    // The good configuration still works.
    let (code, out, err) = run_stage(
        "dhcal-model",
        &[
            "fk".into(),
            arg("--robot", &robot),
            "--joints-deg=10,-30,45".into(),
        ],
    );
    assert_eq!(code, Some(0), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["position_m"][0].as_f64().unwrap().is_finite(), "{out}");
}

#[test]
fn fit_says_whether_the_target_was_met_and_notes_a_glob_over_two_groups() {
    // The demo arm's last link is named "tool": `tool.*` selects its DH fields and the tool point.
    let dir = scratch("fit-target-and-glob-note");
    let obs = dir.join("obs.json");
    std::fs::write(&obs, ONE_POINT).unwrap();
    let out = dir.join("calibrated.robot.json");
    let args = |extra: &[&str]| {
        let mut a = vec![
            arg("--robot", &repo_root().join("pipelines/demo/nominal.robot.json")),
            arg("--observations", &obs),
            arg("--output", &out),
            "--target-mean-error-m=1e-9".to_string(),
            "--fix=tool.*".to_string(),
            "--bound=tool.*=0.001".to_string(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let (code, _, err) = run_stage("dhcal-fit", &args(&[]));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains(
            "dhcal-fit: note: --fix \"tool.*\" matches both link \"tool\"'s parameters (tool.d_m, \
             tool.theta_deg, tool.a_m, tool.alpha_deg) and the tool point's (tool.x_m, tool.y_m, \
             tool.z_m)"
        ),
        "{err}"
    );
    // A bound's key is a glob too.
    assert!(
        err.contains("dhcal-fit: note: --bound \"tool.*\" matches both link \"tool\"'s parameters"),
        "{err}"
    );
    // One point 0.1 m or so from where the nominal model puts it: 1 nm is not reached.
    assert!(
        err.contains("dhcal-fit: target mean error not met: ") && err.contains(" > 0.000001000 mm"),
        "{err}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(doc["provenance"]["parameters"]["target_mean_error_m"], 1e-9);
    // --quiet: neither.
    let (code, _, err) = run_stage("dhcal-fit", &args(&["--quiet"]));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        !err.contains("note:") && !err.contains("target mean error"),
        "{err}"
    );
}

/// Eight plain observations of the demo arm, changed by `edit`, written to `dir/name`.
fn edited_observations(dir: &Path, name: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let mut doc = serde_json::json!({"schema": "dhcal.observations/1", "frame": "base", "points": []});
    let pts = doc["points"].as_array_mut().unwrap();
    for i in 0..8 {
        let q = [0.1 * i as f64, -0.3 + 0.05 * i as f64, 0.2 - 0.04 * i as f64];
        pts.push(serde_json::json!({"id": format!("c{i:02}"), "joints_rad": q,
            "position_m": [0.35 + 0.01 * i as f64, -0.27, 0.05], "sigma_m": 0.00028}));
    }
    edit(&mut doc);
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_vec_pretty(&doc).unwrap()).unwrap();
    path
}

#[test]
fn fit_and_verify_refuse_a_repeated_id_and_fit_an_overflowing_point() {
    let dir = scratch("bad-ids");
    let robot = repo_root().join("pipelines/demo/nominal.robot.json");
    let dup = edited_observations(&dir, "dup.observations.json", |d| {
        d["points"][5]["id"] = "c01".into()
    });
    let big = edited_observations(&dir, "big.observations.json", |d| {
        d["points"][3]["position_m"][1] = 1e308.into()
    });
    let out = dir.join("calibrated.robot.json");
    let report = dir.join("fit.json");
    for (obs, needle) in [
        (
            &dup,
            format!(
                "{}: field points[5].id: id \"c01\" is already that of points[1]",
                dup.display()
            ),
        ),
        (
            &big,
            format!(
                "{}: field points[3].position_m (id \"c03\"): its distance",
                big.display()
            ),
        ),
    ] {
        let (code, _, err) = run_stage(
            "dhcal-fit",
            &[
                arg("--robot", &robot),
                arg("--observations", obs),
                arg("--output", &out),
                arg("--report", &report),
            ],
        );
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains(&needle), "{err}\nexpected: {needle}");
        assert!(!out.exists() && !report.exists(), "an output was written");
    }
    let verification = dir.join("verification.json");
    let (code, _, err) = run_stage(
        "dhcal-verify",
        &[
            arg("--nominal", &robot),
            arg("--observations", &dup),
            arg("--output", &verification),
        ],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("field points[5].id: id \"c01\" is already that of points[1]"),
        "{err}"
    );
    assert!(!verification.exists());
}

#[test]
fn an_output_in_a_missing_folder_is_named_as_an_output() {
    let dir = scratch("bad-output-folder");
    let out = dir.join("no-such-folder").join("calibrated.robot.json");
    let (code, _, err) = run_stage(
        "dhcal-fit",
        &[
            arg("--robot", &repo_root().join("pipelines/demo/nominal.robot.json")),
            arg(
                "--observations",
                &edited_observations(&dir, "ok.observations.json", |_| {}),
            ),
            arg("--output", &out),
            "-q".into(),
        ],
    );
    // An output that cannot be written is a failure of the work (exit 1), not bad input.
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!("{}: cannot create this output here: ", out.display())),
        "{err}"
    );
}
