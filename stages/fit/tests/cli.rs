//! The `dhcal-fit` binary end to end: it writes a calibrated `dhcal.robot/1` and a `dhcal.fit/1`
//! report that validate against their schemas, byte-identical on a re-run; bad input exits 2
//! with a message naming the file and field and leaves no output behind; an unknown schema
//! version is refused by name; an output path equal to an input is refused.

use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_testkit::Scratch;
use serde_json::Value;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_dhcal-fit")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn validator(kind: &str) -> jsonschema::Validator {
    let dir = root().join("schemas");
    let load = |f: &str| -> Value { serde_json::from_slice(&std::fs::read(dir.join(f)).unwrap()).unwrap() };
    let prov = load("provenance.v1.schema.json");
    jsonschema::options()
        .with_resource(
            "https://dhcal.invalid/schemas/provenance.v1.schema.json",
            jsonschema::Resource::from_contents(prov),
        )
        .build(&load(&format!("{kind}.v1.schema.json")))
        .unwrap()
}

const ROBOT: &str = r#"{"schema":"dhcal.robot/1","name":"paper","convention":"dh","links":[
 {"name":"j1","joint":"revolute","d_m":0.076,"theta_deg":0,"a_m":0,"alpha_deg":90},
 {"name":"j2","joint":"revolute","d_m":0,"theta_deg":90,"a_m":0.4,"alpha_deg":0},
 {"name":"j3","joint":"revolute","d_m":-0.012,"theta_deg":0,"a_m":0,"alpha_deg":90},
 {"name":"tool","joint":"fixed","d_m":0.3543,"theta_deg":0,"a_m":0,"alpha_deg":90}]}"#;

/// Observations from a slightly perturbed arm, noise-free, deterministic.
fn observations(n: usize) -> String {
    let doc: dhcal_core::robot::RobotDoc = serde_json::from_str(ROBOT).unwrap();
    let mut truth = dhcal_core::Robot::from_doc(doc, "t").unwrap();
    truth.links[0].theta += 0.01;
    truth.links[1].alpha -= 0.015;
    truth.links[2].d -= 0.0004;
    let k = dhcal_core::Kinematics::new(&truth);
    let pts: Vec<Value> = (0..n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let q = [
                -1.0 + 1.2 * t,
                -1.2 + 0.9 * (7.0 * t).sin().abs(),
                0.4 + 1.1 * (3.0 * t).cos().abs(),
            ];
            let p = k.position(&q);
            serde_json::json!({"id": format!("c{i:02}"), "joints_rad": q, "position_m": [p.x, p.y, p.z]})
        })
        .collect();
    serde_json::json!({"schema": "dhcal.observations/1", "frame": "base", "points": pts}).to_string()
}

/// A scratch folder (the test kit's, removed on drop) and the files a test writes into it.
struct Dir(Scratch);
impl Dir {
    fn new(name: &str) -> Self {
        Dir(Scratch::new(&format!("fit-cli-{name}")))
    }
    fn file(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

fn run(dir: &Dir, robot: &Path, obs: &Path) -> std::process::Output {
    Command::new(bin())
        .current_dir(&dir.0)
        .args([
            "--robot",
            robot.to_str().unwrap(),
            "--observations",
            obs.to_str().unwrap(),
        ])
        .args(["--output", "cal.robot.json", "--report", "fit.json"])
        .output()
        .unwrap()
}

#[test]
fn writes_valid_reproducible_artefacts() {
    let d = Dir::new("ok");
    let robot = d.file("robot.json", ROBOT);
    let obs = d.file("obs.json", &observations(40));
    let out = run(&d, &robot, &obs);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let fit: Value = serde_json::from_slice(&std::fs::read(d.0.join("fit.json")).unwrap()).unwrap();
    let cal: Value = serde_json::from_slice(&std::fs::read(d.0.join("cal.robot.json")).unwrap()).unwrap();
    for (kind, doc) in [("fit", &fit), ("robot", &cal)] {
        let v = validator(kind);
        let errors: Vec<String> = v
            .iter_errors(doc)
            .map(|e| format!("{} at {}", e, e.instance_path()))
            .collect();
        assert!(errors.is_empty(), "{kind}: {errors:?}");
    }
    // Exact data: the optimum E is ~0, where "no step decreases E" is as good as it gets.
    let status = fit["status"].as_str().unwrap();
    assert!(
        matches!(status, "converged" | "trust-region-collapsed"),
        "{status}: {}",
        fit["message"]
    );
    // Noise-free data: the fit explains the points to far below a micrometre.
    assert!(
        fit["error_after"]["max_mm"].as_f64().unwrap() < 1e-3,
        "{}",
        fit["error_after"]
    );
    assert!(
        fit["provenance"]["inputs"]["robot"]["sha256"]
            .as_str()
            .unwrap()
            .len()
            == 64
    );
    let first = std::fs::read(d.0.join("fit.json")).unwrap();
    let first_robot = std::fs::read(d.0.join("cal.robot.json")).unwrap();
    let out = run(&d, &robot, &obs);
    assert!(out.status.success());
    assert_eq!(
        first,
        std::fs::read(d.0.join("fit.json")).unwrap(),
        "fit.json differs between runs"
    );
    assert_eq!(first_robot, std::fs::read(d.0.join("cal.robot.json")).unwrap());
    // The calibrated model is accepted in place of the nominal one.
    let out = Command::new(bin())
        .current_dir(&d.0)
        .args([
            "--robot",
            "cal.robot.json",
            "--observations",
            obs.to_str().unwrap(),
        ])
        .args(["--output", "again.robot.json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

fn assert_bad(name: &str, robot: &str, obs: &str, expect: &[&str]) {
    let d = Dir::new(name);
    let robot = d.file("robot.json", robot);
    let obs = d.file("obs.json", obs);
    let out = run(&d, &robot, &obs);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: {err}");
    for e in expect {
        assert!(err.contains(e), "{name}: {err:?} lacks {e:?}");
    }
    assert!(
        !d.0.join("fit.json").exists() && !d.0.join("cal.robot.json").exists(),
        "{name}: output left behind"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&d.0)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(leftovers.len(), 2, "{name}: stray files {leftovers:?}");
}

#[test]
fn bad_inputs_exit_2_naming_file_and_field() {
    let obs = observations(20);
    assert_bad(
        "version",
        &ROBOT.replace("dhcal.robot/1", "dhcal.robot/2"),
        &obs,
        &["robot.json", "field schema", "major version 2"],
    );
    assert_bad(
        "kind",
        ROBOT,
        &obs.replace("dhcal.observations/1", "dhcal.fit/1"),
        &["obs.json", "unknown artefact kind"],
    );
    assert_bad(
        "missing",
        &ROBOT.replacen("\"d_m\":0.076,", "", 1),
        &obs,
        &["robot.json", "links[0]", "d_m"],
    );
    let short = obs.replacen("\"joints_rad\":[", "\"joints_rad\":[0.5,", 1);
    assert_bad(
        "joints",
        ROBOT,
        &short,
        &["obs.json", "points[0].joints_rad", "expected 3 joint values"],
    );
    assert_bad("truncated", ROBOT, &obs[..obs.len() / 2], &["obs.json", "line 1"]);
    let d = Dir::new("pattern");
    let robot = d.file("robot.json", ROBOT);
    let o = d.file("obs.json", &obs);
    let out = Command::new(bin())
        .current_dir(&d.0)
        .args([
            "--robot",
            robot.to_str().unwrap(),
            "--observations",
            o.to_str().unwrap(),
        ])
        .args(["--output", "x.json", "--fix", "j9.*"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("matches no parameter"));
}

#[test]
fn refuses_to_overwrite_an_input() {
    let d = Dir::new("overwrite");
    let robot = d.file("robot.json", ROBOT);
    let obs = d.file("obs.json", &observations(20));
    let out = Command::new(bin())
        .args([
            "--robot",
            robot.to_str().unwrap(),
            "--observations",
            obs.to_str().unwrap(),
        ])
        .args(["--output", robot.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&robot).unwrap(), ROBOT);
}

#[test]
fn schemas_reject_malformed_documents_naming_the_field() {
    let robot = validator("robot");
    let good: Value = serde_json::from_str(ROBOT).unwrap();
    assert!(robot.is_valid(&good));
    let mut bad = good.clone();
    bad["links"][1].as_object_mut().unwrap().remove("a_m");
    let msgs: Vec<String> = robot
        .iter_errors(&bad)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(
        msgs.iter().any(|m| m.contains("a_m") && m.contains("/links/1")),
        "{msgs:?}"
    );
    let mut bad = good.clone();
    bad["convention"] = Value::from("craig");
    let msgs: Vec<String> = robot
        .iter_errors(&bad)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(msgs.iter().any(|m| m.contains("/convention")), "{msgs:?}");
    let mut bad = good;
    bad["schema"] = Value::from("dhcal.robot/2");
    assert!(!robot.is_valid(&bad));

    let fit = validator("fit");
    let doc = serde_json::json!({"schema": "dhcal.fit/1", "status": "finished"});
    let msgs: Vec<String> = fit
        .iter_errors(&doc)
        .map(|e| format!("{e} at {}", e.instance_path()))
        .collect();
    assert!(msgs.iter().any(|m| m.contains("/status")), "{msgs:?}");
    assert!(msgs.iter().any(|m| m.contains("identifiability")), "{msgs:?}");
}
