//! dhcal-compensate end to end: the real binary on fixture files (the paper's arm, nominal from
//! `pipelines/demo` and the paper's Table 5 "normal" calibration, Table 4 points and a circle), asserting exit codes,
//! the setpoints it writes and the MCAP (its messages and its provenance record), encoder scales
//! from a session file, the sample limit of long trajectories, and that a failure on either
//! output leaves neither; and the library on many random reachable targets.

use std::path::{Path, PathBuf};
use std::process::Output;

use dhcal_compensate::Compensator;
use dhcal_core::artefact::Provenance;
use dhcal_core::ik::IkSettings;
use dhcal_core::setpoints::{PointTarget, SetpointsDoc, TargetsDoc};
use dhcal_core::Kinematics;
use dhcal_testkit::{assert_exit, paper_arm_path, run_stage, Arm, Rng, Scratch};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn run(args: &[&str]) -> Output {
    run_stage(env!("CARGO_BIN_EXE_dhcal-compensate"), args)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Run on the paper's nominal arm with `targets`, writing `out`, plus `extra` flags.
fn run_paper(targets: &Path, out: &Path, extra: &[&str]) -> Output {
    let robot = paper_arm_path(Arm::Nominal);
    let mut args = vec!["--robot", s(&robot), "--targets", s(targets), "--output", s(out)];
    args.extend_from_slice(extra);
    run(&args)
}

#[test]
fn points_and_circle_are_compensated() {
    let d = Scratch::new("compensate");
    let (out, mcap) = (d.join("sp.json"), d.join("sp.mcap"));
    let (robot, nominal, targets) = (
        fixture("calibrated.robot.json"),
        paper_arm_path(Arm::Nominal),
        fixture("targets.json"),
    );
    let args = [
        "--robot",
        s(&robot),
        "--nominal",
        s(&nominal),
        "--targets",
        s(&targets),
        "--output",
        s(&out),
        "--output-mcap",
        s(&mcap),
        "--rate-hz",
        "10",
    ];
    let o = run(&args);
    assert_exit(&o, 0);
    let bytes = std::fs::read(&out).unwrap();
    let doc: SetpointsDoc = serde_json::from_slice(&bytes).unwrap();
    assert!(bytes.starts_with(b"{\n  \"schema\": \"dhcal.setpoints/1\""));
    assert_eq!(doc.joints, ["j1", "j2", "j3"]);
    assert_eq!(doc.points.len(), 6);
    // 4 s at 10 Hz: 41 samples, 0.0 to 4.0 s.
    assert_eq!(doc.trajectories[0].samples.len(), 41);
    assert_eq!(doc.summary.setpoints, 47);
    // FK of the calibrated model, computed here, puts every command on its target.
    let cal = Kinematics::new(&dhcal_core::artefact::read_robot(&robot).unwrap());
    let nom = Kinematics::new(&dhcal_core::artefact::read_robot(&nominal).unwrap());
    for sp in doc.points.iter().chain(&doc.trajectories[0].samples) {
        let x = nalgebra::Vector3::from(sp.target_m);
        assert!((cal.position(&sp.joints_rad) - x).norm() < 1e-6);
        // The uncompensated command reaches the target on the nominal model only; on the
        // calibrated one it misses by millimetres (what compensation removes).
        let nq = sp.nominal_joints_rad.as_ref().unwrap();
        assert!((nom.position(nq) - x).norm() < 1e-6);
        let miss = (cal.position(nq) - x).norm();
        assert!(miss > 1e-3 && miss < 0.05, "nominal command misses by {miss} m");
        assert_eq!(sp.encoder_counts.as_ref().unwrap().len(), 3);
    }
    // Encoder counts from the robot's per-link scales: j2 has sign -1, zero 1000, 4096 x 100.
    let p1 = &doc.points[0];
    let expect = (1000.0 - 4096.0 * 100.0 * p1.joints_rad[1] / std::f64::consts::TAU).round() as i64;
    assert_eq!(p1.encoder_counts.as_ref().unwrap()[1], expect);
    // Consecutive trajectory setpoints move little (no branch or 2π jumps).
    for w in doc.trajectories[0].samples.windows(2) {
        let jump = w[0]
            .joints_rad
            .iter()
            .zip(&w[1].joints_rad)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(jump < 0.1, "joint jump {jump} rad between samples");
    }
    // The MCAP: one /setpoints message per sample, log_time the sample time in ns.
    let data = std::fs::read(&mcap).unwrap();
    let msgs: Vec<_> = mcap::MessageStream::new(&data)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(msgs.len(), 41);
    assert_eq!(msgs[0].channel.topic, "/setpoints");
    assert_eq!(msgs[0].channel.message_encoding, "json");
    assert_eq!(msgs[0].channel.schema.as_ref().unwrap().encoding, "jsonschema");
    assert_eq!(msgs[5].log_time, 500_000_000);
    let m: serde_json::Value = serde_json::from_slice(&msgs[5].data).unwrap();
    assert_eq!(m["trajectory"], "circle");
    assert_eq!(m["time_s"], 0.5);
    // Same inputs, same bytes.
    let (out2, mcap2) = (d.join("sp2.json"), d.join("sp2.mcap"));
    let mut args2 = args;
    args2[7] = s(&out2);
    args2[9] = s(&mcap2);
    assert_exit(&run(&args2), 0);
    assert_eq!(std::fs::read(&out2).unwrap(), bytes);
    assert_eq!(std::fs::read(&mcap2).unwrap(), data);
}

#[test]
fn encoder_file_overrides_the_robot_scales() {
    let d = Scratch::new("compensate");
    let out = d.join("enc.json");
    let o = run(&[
        "--robot",
        s(&paper_arm_path(Arm::Nominal)),
        "--targets",
        s(&fixture("targets.json")),
        "--encoders",
        s(&fixture("encoders.json")),
        "--output",
        s(&out),
    ]);
    assert_exit(&o, 0);
    let doc: SetpointsDoc = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let p = &doc.points[2];
    // j3: 2048 counts/rev x 80, zero 500, sign +1.
    let expect = (500.0 + 2048.0 * 80.0 * p.joints_rad[2] / std::f64::consts::TAU).round() as i64;
    assert_eq!(p.encoder_counts.as_ref().unwrap()[2], expect);
    assert!(p.nominal_joints_rad.is_none());
}

#[test]
fn target_out_of_reach_exits_1_naming_it() {
    let d = Scratch::new("compensate");
    let targets = d.join("far.targets.json");
    std::fs::write(
        &targets,
        r#"{"schema": "dhcal.targets/1", "points": [
            {"id": "near", "position_m": [0.355, -0.275, 0.05]},
            {"id": "far-away", "position_m": [1.5, 0, 0]}]}"#,
    )
    .unwrap();
    let out = d.join("far.json");
    let _ = std::fs::remove_file(&out);
    let o = run_paper(&targets, &out, &[]);
    assert_exit(&o, 1);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("\"far-away\"") && !err.contains("\"near\""), "{err}");
    assert!(!out.exists(), "nothing is written when a target fails");
}

#[test]
fn bad_input_exits_2_naming_file_and_field() {
    let d = Scratch::new("compensate");
    let targets = d.join("bad.targets.json");
    std::fs::write(
        &targets,
        r#"{"schema": "dhcal.targets/1", "trajectories": [{"id": "t", "waypoints": [
            {"time_s": 1, "position_m": [0.3, 0, 0.2]}, {"time_s": 1, "position_m": [0.3, 0.1, 0.2]}]}]}"#,
    )
    .unwrap();
    let out = d.join("bad.json");
    let o = run_paper(&targets, &out, &[]);
    assert_exit(&o, 2);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.targets.json") && err.contains("trajectories[0].waypoints[1].time_s"),
        "{err}"
    );
    // A robot file given as targets: the schema tag is refused first.
    let o = run_paper(&paper_arm_path(Arm::Nominal), &out, &[]);
    assert_exit(&o, 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("dhcal.targets/1"));
    // Bad flag values are usage errors.
    let o = run_paper(&fixture("targets.json"), &out, &["--rate-hz", "0"]);
    assert_exit(&o, 2);
}

#[test]
fn fk_of_compensated_commands_hits_random_reachable_targets() {
    // Targets made by FK of random joint values of the calibrated model; the library solves
    // them seeded from the nominal model, and FK(IK(x)) = x within 1 µm for every one.
    let cal = dhcal_core::artefact::read_robot(&fixture("calibrated.robot.json")).unwrap();
    let nom = dhcal_core::artefact::read_robot(&paper_arm_path(Arm::Nominal)).unwrap();
    let kin = Kinematics::new(&cal);
    let mut rng = Rng(12345);
    let points: Vec<PointTarget> = (0..300)
        .map(|i| {
            let q: Vec<f64> = (0..3).map(|_| (rng.unit() * 2.0 - 1.0) * 3.1).collect();
            PointTarget {
                id: format!("r{i}"),
                position_m: kin.position(&q).into(),
                seed_joints_rad: None,
                extra: Default::default(),
            }
        })
        .collect();
    let targets = TargetsDoc {
        schema: "dhcal.targets/1".into(),
        points,
        trajectories: vec![],
        reference_joints_rad: None,
        extra: Default::default(),
    };
    let comp = Compensator::new(&cal, Some(&nom), None, IkSettings::default());
    let doc = comp.compensate(&targets, 100.0, Provenance::new("test")).unwrap();
    for sp in &doc.points {
        let err = (kin.position(&sp.joints_rad) - nalgebra::Vector3::from(sp.target_m)).norm();
        assert!(err < 1e-6, "{:?}: {err} m", sp.id);
    }
}

/// Validate `instance` against `schemas/<file>`, listing every violation.
fn assert_valid(file: &str, instance: &serde_json::Value) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../schemas")
        .join(file);
    let schema: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let errors: Vec<String> = validator.iter_errors(instance).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{file}: {errors:?}");
}

#[test]
fn artefacts_match_their_schemas() {
    let d = Scratch::new("compensate");
    let read =
        |p: &Path| -> serde_json::Value { serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap() };
    assert_valid("targets.v1.schema.json", &read(&fixture("targets.json")));
    assert_valid("encoders.v1.schema.json", &read(&fixture("encoders.json")));
    let (out, mcap) = (d.join("schema.json"), d.join("schema.mcap"));
    let o = run(&[
        "--robot",
        s(&fixture("calibrated.robot.json")),
        "--nominal",
        s(&paper_arm_path(Arm::Nominal)),
        "--targets",
        s(&fixture("targets.json")),
        "--output",
        s(&out),
        "--output-mcap",
        s(&mcap),
        "--rate-hz",
        "5",
    ]);
    assert_exit(&o, 0);
    assert_valid("setpoints.v1.schema.json", &read(&out));
    valid_mcap_messages(&mcap);
}

/// The messages of the MCAP file at `path`, each checked against its channel's schema.
fn valid_mcap_messages(path: &Path) -> Vec<serde_json::Value> {
    let data = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&data)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let schema: serde_json::Value =
                serde_json::from_slice(&m.channel.schema.as_ref().unwrap().data).unwrap();
            let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let validator = jsonschema::validator_for(&schema).unwrap();
            assert!(validator.is_valid(&msg), "{msg}");
            msg
        })
        .collect()
}

/// A minimal valid `dhcal.session/1` whose encoder scales are `encoders` (entries of
/// `encoders.joints`).
fn session_with(encoders: serde_json::Value) -> serde_json::Value {
    serde_json::json!({
        "schema": "dhcal.session/1",
        "name": "bench",
        "robot": "robot.json",
        "board": "board.json",
        "markers": {
            "base": [
                {"name": "B1", "position_m": [0.1, 0.1, 0.0]},
                {"name": "B2", "position_m": [-0.1, 0.1, 0.0]},
                {"name": "B3", "position_m": [0.0, -0.1, 0.0]}
            ],
            "end_effector": "TCP"
        },
        "encoders": {"joints": encoders},
        "recordings": [
            {"name": "normal", "use": "calibration", "vicon": "n.csv", "encoders": "n-enc.csv",
             "visits": ["c01"]}
        ],
        "fits": [{"name": "normal", "recordings": ["normal"]}]
    })
}

fn enc(joint: &str, cpr: f64, gear: f64, zero: f64, sign: i32) -> serde_json::Value {
    serde_json::json!({"joint": joint, "column": format!("{joint}_counts"), "counts_per_rev": cpr,
                       "gear_ratio": gear, "zero_counts": zero, "sign": sign})
}

#[test]
fn session_encoders_give_the_counts() {
    let d = Scratch::new("compensate");
    // The calibrated fixture declares per-link scales of its own (j2: 4096 x 100, zero 1000,
    // sign -1); --session takes the session's instead, matched by link name (listed here out
    // of link order), the scales dhcal-ingest-encoders reads the recorded counts with.
    let session = d.join("session.json");
    let scales = serde_json::json!([
        enc("j3", 16384.0, 50.0, 300000.0, 1),
        enc("j1", 16384.0, 50.0, 100000.0, 1),
        enc("j2", 16384.0, 50.0, 200000.0, -1)
    ]);
    std::fs::write(&session, serde_json::to_vec(&session_with(scales)).unwrap()).unwrap();
    let out = d.join("session.sp.json");
    let robot = fixture("calibrated.robot.json");
    let targets = fixture("targets.json");
    let args = [
        "--robot",
        s(&robot),
        "--targets",
        s(&targets),
        "--session",
        s(&session),
    ];
    let o = run(&[&args[..], &["--output", s(&out), "--rate-hz", "5"]].concat());
    assert_exit(&o, 0);
    let doc: SetpointsDoc = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let per_rad = 16384.0 * 50.0 / std::f64::consts::TAU;
    for sp in doc.points.iter().chain(&doc.trajectories[0].samples) {
        let q = &sp.joints_rad;
        let want = [
            (100000.0 + per_rad * q[0]).round() as i64,
            (200000.0 - per_rad * q[1]).round() as i64,
            (300000.0 + per_rad * q[2]).round() as i64,
        ];
        assert_eq!(sp.encoder_counts.as_deref(), Some(&want[..]));
    }
    // The session is an input of the setpoints.
    // (An absolute path is recorded by its file name.)
    assert_eq!(doc.provenance.inputs["session"].file, "session.json");
    assert_eq!(
        doc.provenance.inputs["session"].sha256,
        dhcal_core::artefact::sha256_file(&session).unwrap()
    );

    // Refused, exit 2 and nothing written: both --session and --encoders; a session missing a
    // joint; a session entry naming a link the model does not move; a joint given twice.
    let bad = |name: &str, extra: &[&str], scales: Option<serde_json::Value>, want: &[&str]| {
        let path = d.join(format!("{name}.session.json"));
        if let Some(v) = scales {
            std::fs::write(&path, serde_json::to_vec(&session_with(v)).unwrap()).unwrap();
        }
        let out = d.join(format!("{name}.sp.json"));
        let _ = std::fs::remove_file(&out);
        let session = if extra.is_empty() { s(&path) } else { extra[0] };
        let mut a = vec![
            "--robot",
            s(&robot),
            "--targets",
            s(&targets),
            "--session",
            session,
        ];
        a.extend_from_slice(&extra[extra.len().min(1)..]);
        a.extend_from_slice(&["--output", s(&out)]);
        let o = run(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        for w in want {
            assert!(err.contains(w), "{name}: {err:?} lacks {w:?}");
        }
        assert!(!out.exists(), "{name}: nothing is written");
    };
    let encoders = fixture("encoders.json");
    bad(
        "both",
        &[s(&session), "--encoders", s(&encoders)],
        None,
        &["--encoders", "--session"],
    );
    let two = serde_json::json!([enc("j1", 16384.0, 50.0, 0.0, 1), enc("j2", 16384.0, 50.0, 0.0, 1)]);
    bad(
        "missing",
        &[],
        Some(two),
        &["missing.session.json", "field encoders.joints", "\"j3\""],
    );
    let tool = serde_json::json!([
        enc("j1", 1.0, 1.0, 0.0, 1),
        enc("j2", 1.0, 1.0, 0.0, 1),
        enc("tool", 1.0, 1.0, 0.0, 1)
    ]);
    bad(
        "tool",
        &[],
        Some(tool),
        &["tool.session.json", "field encoders.joints[2].joint", "\"tool\""],
    );
    let twice = serde_json::json!([
        enc("j1", 1.0, 1.0, 0.0, 1),
        enc("j2", 1.0, 1.0, 0.0, 1),
        enc("j3", 1.0, 1.0, 0.0, 1),
        enc("j2", 1.0, 1.0, 0.0, 1)
    ]);
    bad(
        "twice",
        &[],
        Some(twice),
        &[
            "twice.session.json",
            "field encoders.joints[3].joint",
            "encoders.joints[1] and [3]",
        ],
    );
    // A session file that is not a session: the schema tag is refused first.
    bad("robot", &[s(&robot)], None, &["dhcal.session/1"]);
}

#[test]
fn mcap_carries_the_setpoints_provenance() {
    let d = Scratch::new("compensate");
    let (out, mcap) = (d.join("prov.json"), d.join("prov.mcap"));
    let o = run(&[
        "--robot",
        s(&fixture("calibrated.robot.json")),
        "--nominal",
        s(&paper_arm_path(Arm::Nominal)),
        "--targets",
        s(&fixture("targets.json")),
        "--output",
        s(&out),
        "--output-mcap",
        s(&mcap),
        "--rate-hz",
        "10",
    ]);
    assert_exit(&o, 0);
    let doc: SetpointsDoc = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    // The `dhcal` metadata record, as every dhcal MCAP has it: the schema tag (the channel's
    // schema name) and the provenance, here exactly setpoints.json's.
    let meta = dhcal_core::mcap_io::read_dhcal_metadata(&mcap).unwrap();
    assert_eq!(meta["schema"], "dhcal.setpoint/1");
    let prov: Provenance = serde_json::from_str(&meta["provenance"]).unwrap();
    assert_eq!(prov, doc.provenance);
    assert_eq!(prov.stage, "dhcal-compensate");
    assert!(prov.inputs.contains_key("robot") && prov.inputs.contains_key("targets"));
    assert_eq!(prov.parameters["rate_hz"], 10.0);
    let data = std::fs::read(&mcap).unwrap();
    let msgs: Vec<_> = mcap::MessageStream::new(&data)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(msgs.len(), doc.trajectories[0].samples.len());
    let channel = &msgs[0].channel;
    assert_eq!(channel.schema.as_ref().unwrap().name, meta["schema"]);
    assert_eq!(channel.metadata["joints"], r#"["j1","j2","j3"]"#);
    assert_eq!(channel.metadata["robot"], doc.robot);
    assert_eq!(channel.metadata["rate_hz"], "10");
}

#[test]
fn a_trajectory_beyond_the_sample_limit_is_refused() {
    let d = Scratch::new("compensate");
    // The audit's crash: waypoints at 0 s and 1e9 s at 100 Hz are 1e11 + 1 samples (the old
    // code aborted allocating 800 GB). Now exit 2 naming the file, the field, the duration, the
    // rate and the limit, and nothing written, JSON or MCAP.
    let targets = d.join("long.targets.json");
    std::fs::write(
        &targets,
        r#"{"schema": "dhcal.targets/1", "points": [{"id": "p", "position_m": [0.355, -0.275, 0.05]}],
            "trajectories": [{"id": "long", "waypoints": [
            {"time_s": 0, "position_m": [0.35, 0.0, 0.2]}, {"time_s": 1e9, "position_m": [0.3, 0.05, 0.2]}]}]}"#,
    )
    .unwrap();
    let (out, mcap) = (d.join("long.json"), d.join("long.mcap"));
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(&mcap);
    let o = run_paper(&targets, &out, &["--output-mcap", s(&mcap)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    for want in [
        "long.targets.json: field trajectories[0].waypoints[1].time_s:",
        "\"long\" lasts 1000000000 s",
        "--rate-hz 100 ",
        "100000000001 samples",
        "limit of 1000000 samples",
    ] {
        assert!(err.contains(want), "{err:?} lacks {want:?}");
    }
    assert!(!out.exists() && !mcap.exists(), "nothing is written");
    // Each under the limit but over it together: 6000 s at 100 Hz is 600 001 samples each.
    let targets = d.join("two.targets.json");
    std::fs::write(
        &targets,
        r#"{"schema": "dhcal.targets/1", "trajectories": [
            {"id": "a", "waypoints": [{"time_s": 0, "position_m": [0.35, 0.0, 0.2]}, {"time_s": 6000, "position_m": [0.3, 0.05, 0.2]}]},
            {"id": "b", "waypoints": [{"time_s": 0, "position_m": [0.35, 0.0, 0.2]}, {"time_s": 6000, "position_m": [0.3, 0.05, 0.2]}]}]}"#,
    )
    .unwrap();
    let o = run_paper(&targets, &out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("two.targets.json: field trajectories[1]:") && err.contains("1200002 samples together"),
        "{err}"
    );
    assert!(!out.exists());
    // A rate that puts a short trajectory over the limit is refused the same way.
    let o = run_paper(&fixture("targets.json"), &out, &["--rate-hz", "1e300"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("field trajectories[0].waypoints[") && err.contains("limit of 1000000"),
        "{err}"
    );
    // --help states the limit the code enforces.
    let help = String::from_utf8(run(&["--help"]).stdout).unwrap();
    let help = help.split_whitespace().collect::<Vec<_>>().join(" "); // (however it wraps)
    let limit = dhcal_core::trajectory::MAX_SAMPLES.to_string();
    assert!(help.contains(&format!("most {limit} samples")), "{help}");
    // The library refuses it too, before any IK.
    let doc: TargetsDoc =
        serde_json::from_slice(&std::fs::read(d.join("long.targets.json")).unwrap()).unwrap();
    let cal = dhcal_core::artefact::read_robot(&paper_arm_path(Arm::Nominal)).unwrap();
    let comp = Compensator::new(&cal, None, None, IkSettings::default());
    let e = comp
        .compensate(&doc, 100.0, Provenance::new("test"))
        .err()
        .unwrap();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("100000000001 samples"), "{e}");
}

#[test]
fn a_failure_on_either_output_leaves_neither() {
    let d = Scratch::new("compensate");
    let robot = fixture("calibrated.robot.json");
    let targets = fixture("targets.json");
    let missing = d.join("no-such-dir");
    let _ = std::fs::remove_dir_all(&missing);
    // The JSON's folder is missing: the MCAP, already written to its temporary file, is not
    // renamed into place (nor left as a temporary file).
    let mcap = d.join("alone.mcap");
    let _ = std::fs::remove_file(&mcap);
    let json = missing.join("sp.json");
    let o = run(&[
        "--robot",
        s(&robot),
        "--targets",
        s(&targets),
        "--output",
        s(&json),
        "--output-mcap",
        s(&mcap),
    ]);
    // (An output that cannot be written is a failure of the work: exit 1.)
    assert_exit(&o, 1);
    assert!(!mcap.exists(), "the MCAP must not be left without its JSON");
    let leftovers: Vec<_> = std::fs::read_dir(mcap.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".alone.mcap."))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    // The MCAP's folder is missing: no JSON either.
    let json = d.join("alone.json");
    let _ = std::fs::remove_file(&json);
    let o = run(&[
        "--robot",
        s(&robot),
        "--targets",
        s(&targets),
        "--output",
        s(&json),
        "--output-mcap",
        s(&missing.join("sp.mcap")),
    ]);
    assert_exit(&o, 1);
    assert!(!json.exists(), "the JSON must not be left without its MCAP");
}

/// A calibrated model with play: `--approach` reaches the setpoints (approach, pre-target,
/// link angles, the provenance), JSON and MCAP match their schemas, a bad `--approach` exits 2.
#[test]
fn a_model_with_play_gets_approach_and_pre_targets_through_the_flag() {
    let d = Scratch::new("compensate");
    let mut robot: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fixture("calibrated.robot.json")).unwrap()).unwrap();
    for (l, b) in robot["links"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip([0.2, 0.5, 0.5])
    {
        l["backlash_deg"] = serde_json::json!(b);
    }
    let model = d.join("play.robot.json");
    std::fs::write(&model, serde_json::to_vec(&robot).unwrap()).unwrap();
    let (out, mcap) = (d.join("play.json"), d.join("play.mcap"));
    let args = |approach: &str| {
        vec![
            "--robot".to_string(),
            s(&model).into(),
            "--targets".into(),
            s(&fixture("targets.json")).into(),
            "--output".into(),
            s(&out).into(),
            "--output-mcap".into(),
            s(&mcap).into(),
            "--rate-hz".into(),
            "5".into(),
            "--approach".into(),
            approach.into(),
        ]
    };
    let o = run(&args("+1,-1,+1").iter().map(String::as_str).collect::<Vec<_>>());
    assert_exit(&o, 0);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_valid("setpoints.v1.schema.json", &doc);
    assert_eq!(
        doc["provenance"]["parameters"]["approach"],
        serde_json::json!([1, -1, 1])
    );
    for p in doc["points"].as_array().unwrap() {
        assert_eq!(p["approach"], serde_json::json!([1, -1, 1]));
        let (q, pre) = (&p["joints_rad"], &p["pre_target_joints_rad"]);
        assert!(pre[0].as_f64() < q[0].as_f64() && pre[1].as_f64() > q[1].as_f64());
        assert!(p["link_joints_rad"].is_array());
    }
    for msg in valid_mcap_messages(&mcap) {
        assert!(msg["approach"].is_array(), "{msg}");
    }
    for bad in ["+1,0,+1", "+1,-1"] {
        let o = run(&args(bad).iter().map(String::as_str).collect::<Vec<_>>());
        assert_exit(&o, 2);
        assert!(String::from_utf8_lossy(&o.stderr).contains("--approach"), "{bad}");
    }
}
