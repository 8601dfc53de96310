//! dhcal-design's command line: outputs valid against their schemas and byte-identical on a
//! second run, and every bad input refused with exit 2 and a message naming the file and field.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dhcal_testkit::{assert_exit, paper_arm_path, repo, Arm, Scratch};
use serde_json::{json, Value};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_dhcal-design")
}

fn nominal() -> PathBuf {
    paper_arm_path(Arm::Nominal)
}

fn validator(kind: &str) -> jsonschema::Validator {
    let dir = repo("schemas");
    let load = |f: &str| -> Value { serde_json::from_slice(&std::fs::read(dir.join(f)).unwrap()).unwrap() };
    jsonschema::options()
        .with_resource(
            "https://dhcal.invalid/schemas/provenance.v1.schema.json",
            jsonschema::Resource::from_contents(load("provenance.v1.schema.json")),
        )
        .build(&load(&format!("{kind}.v1.schema.json")))
        .unwrap()
}

fn run(args: &[&str]) -> Output {
    Command::new(bin()).args(args).output().expect("run dhcal-design")
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn candidates(dir: &Path, n: usize, seed: u64) -> PathBuf {
    let out = dir.join(format!("c{n}-{seed}.json"));
    let o = run(&[
        "candidates",
        "--robot",
        p(&nominal()),
        "--count",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
        "--output",
        p(&out),
    ]);
    assert_exit(&o, 0);
    out
}

fn write(dir: &Path, name: &str, v: &Value) -> PathBuf {
    let f = dir.join(name);
    std::fs::write(&f, serde_json::to_vec(v).unwrap()).unwrap();
    f
}

/// Run a design expected to fail with exit 2; its stderr.
fn refused(cands: &Path, count: &str, extra: &[&str]) -> String {
    let out = cands.with_extension("design.json");
    let robot = nominal();
    let mut args = vec![
        "--robot",
        p(&robot),
        "--candidates",
        p(cands),
        "--count",
        count,
        "--output",
        p(&out),
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(2),
        "expected exit 2, got {:?}: {err}",
        o.status
    );
    assert!(!out.exists(), "no output on failure");
    err
}

#[test]
fn outputs_match_schemas_and_are_deterministic() {
    let dir = Scratch::new("design-cli-det");
    let c = candidates(&dir, 300, 3);
    let cv: Value = serde_json::from_slice(&std::fs::read(&c).unwrap()).unwrap();
    assert!(validator("candidates").is_valid(&cv));
    assert_eq!(cv["points"].as_array().unwrap().len(), 300);
    // Same seed, same bytes.
    let c2 = dir.join("again.json");
    let o = run(&[
        "candidates",
        "--robot",
        p(&nominal()),
        "--count",
        "300",
        "--seed",
        "3",
        "--output",
        p(&c2),
    ]);
    assert!(o.status.success());
    assert_eq!(std::fs::read(&c).unwrap(), std::fs::read(&c2).unwrap());
    for obj in ["d-optimal", "a-optimal"] {
        let a = dir.join(format!("{obj}.1.json"));
        let b = dir.join(format!("{obj}.2.json"));
        for out in [&a, &b] {
            let o = run(&[
                "--robot",
                p(&nominal()),
                "--candidates",
                p(&c),
                "--count",
                "12",
                "--objective",
                obj,
                "--output",
                p(out),
            ]);
            assert_exit(&o, 0);
        }
        assert_eq!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&b).unwrap(),
            "{obj}: not deterministic"
        );
        let d: Value = serde_json::from_slice(&std::fs::read(&a).unwrap()).unwrap();
        let errors: Vec<String> = validator("design")
            .iter_errors(&d)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(d["chosen"].as_array().unwrap().len(), 12);
        assert_eq!(d["objective"], obj);
        // The design is at least as good as the random subset on its own criterion.
        let (des, rnd) = (&d["design"], &d["random"]["figures"]);
        match obj {
            "d-optimal" => assert!(des["log_det"].as_f64().unwrap() >= rnd["log_det"].as_f64().unwrap()),
            _ => assert!(des["trace_inverse"].as_f64().unwrap() <= rnd["trace_inverse"].as_f64().unwrap()),
        }
    }
}

#[test]
fn free_fix_and_bound_flags_are_dhcal_fits() {
    let dir = Scratch::new("design-cli-flags");
    let c = candidates(&dir, 200, 4);
    let out = dir.join("d.json");
    let o = run(&[
        "--robot",
        p(&nominal()),
        "--candidates",
        p(&c),
        "--count",
        "10",
        "--fix",
        "*",
        "--free",
        "j1.*",
        "--bound",
        "theta_deg=1",
        "--sigma-m",
        "0.001",
        "--output",
        p(&out),
    ]);
    assert_exit(&o, 0);
    let d: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(
        d["free"],
        json!(["j1.d_m", "j1.theta_deg", "j1.a_m", "j1.alpha_deg"])
    );
    assert_eq!(d["sigma_m"], 0.001);
}

#[test]
fn further_point_fields_are_carried_into_the_design() {
    let dir = Scratch::new("design-cli-group");
    let points: Vec<Value> = (0..40)
        .map(|i| {
            let t = i as f64 * 0.37;
            json!({"id": format!("p{i}"), "joints_rad": [t.sin(), -0.5 + 0.3 * t.cos(), 0.8 + 0.4 * (2.0 * t).sin()],
                   "group": if i % 2 == 0 { "even" } else { "odd" }})
        })
        .collect();
    let c = write(
        &dir,
        "grouped.json",
        &json!({"schema": "dhcal.candidates/1", "points": points}),
    );
    let out = dir.join("d.json");
    let o = run(&[
        "--robot",
        p(&nominal()),
        "--candidates",
        p(&c),
        "--count",
        "8",
        "--output",
        p(&out),
    ]);
    assert_exit(&o, 0);
    let d: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert!(validator("design").is_valid(&d));
    let pts = d["points"].as_array().unwrap();
    assert_eq!(pts.len(), 8);
    for (pt, id) in pts.iter().zip(d["chosen"].as_array().unwrap()) {
        assert_eq!(&pt["id"], id);
        let i: usize = id.as_str().unwrap()[1..].parse().unwrap();
        assert_eq!(pt["group"], if i % 2 == 0 { "even" } else { "odd" });
    }
}

#[test]
fn bad_inputs_are_refused_naming_file_and_field() {
    let dir = Scratch::new("design-cli-bad");
    let c = candidates(&dir, 50, 5);
    // K larger than the candidates.
    let e = refused(&c, "51", &[]);
    assert!(
        e.contains("c50-5.json") && e.contains("more than the 50 candidates"),
        "{e}"
    );
    // K below a third of the identifiable rank (10 parameters need 4 points).
    let e = refused(&c, "3", &[]);
    assert!(
        e.contains("too few points") && e.contains("at least 4 points"),
        "{e}"
    );
    // A point of the wrong joint count, named.
    let bad = write(
        &dir,
        "short.json",
        &json!({"schema": "dhcal.candidates/1", "points": [
            {"id": "a", "joints_rad": [0.1, 0.2, 0.3]}, {"id": "b7", "joints_rad": [0.1, 0.2]}]}),
    );
    let e = refused(&bad, "1", &[]);
    assert!(
        e.contains("short.json") && e.contains("points[1].joints_rad") && e.contains("\"b7\""),
        "{e}"
    );
    // A repeated id.
    let bad = write(
        &dir,
        "dup.json",
        &json!({"schema": "dhcal.candidates/1", "points": [
            {"id": "a", "joints_rad": [0.1, 0.2, 0.3]}, {"id": "a", "joints_rad": [0.2, 0.2, 0.3]}]}),
    );
    let e = refused(&bad, "1", &[]);
    assert!(
        e.contains("dup.json") && e.contains("points[1].id") && e.contains("duplicate"),
        "{e}"
    );
    // All candidates the same pose.
    let same: Vec<Value> = (0..10)
        .map(|i| json!({"id": format!("p{i}"), "joints_rad": [0.1, 0.2, 0.3]}))
        .collect();
    let bad = write(
        &dir,
        "same.json",
        &json!({"schema": "dhcal.candidates/1", "points": same}),
    );
    let e = refused(&bad, "5", &[]);
    assert!(e.contains("same.json") && e.contains("same pose"), "{e}");
    // NaN (not JSON) and an overflowing number.
    let f = dir.join("nan.json");
    std::fs::write(
        &f,
        r#"{"schema": "dhcal.candidates/1", "points": [{"id": "a", "joints_rad": [NaN, 0, 0]}]}"#,
    )
    .unwrap();
    let e = refused(&f, "1", &[]);
    assert!(e.contains("nan.json") && e.contains("line 1"), "{e}");
    let f = dir.join("inf.json");
    std::fs::write(
        &f,
        r#"{"schema": "dhcal.candidates/1", "points": [{"id": "a", "joints_rad": [1e999, 0, 0]}]}"#,
    )
    .unwrap();
    let e = refused(&f, "1", &[]);
    assert!(e.contains("inf.json"), "{e}");
    // Unknown schema.
    let bad = write(
        &dir,
        "v2.json",
        &json!({"schema": "dhcal.candidates/2", "points": []}),
    );
    let e = refused(&bad, "1", &[]);
    assert!(
        e.contains("v2.json") && e.contains("field schema") && e.contains("major version 2"),
        "{e}"
    );
    let e = refused(&nominal(), "1", &[]);
    assert!(
        e.contains("nominal.robot.json") && e.contains("dhcal.candidates/1"),
        "{e}"
    );
    // A flag of the wrong unit range.
    let e = refused(&c, "10", &["--sigma-m", "0"]);
    assert!(e.contains("--sigma-m"), "{e}");
    // The generator refuses a prismatic joint without limits.
    let mut doc: Value = serde_json::from_slice(&std::fs::read(nominal()).unwrap()).unwrap();
    doc["links"][2]["joint"] = json!("prismatic");
    let r = write(&dir, "prismatic.robot.json", &doc);
    let o = run(&[
        "candidates",
        "--robot",
        p(&r),
        "--count",
        "5",
        "--output",
        p(&dir.join("x.json")),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("prismatic.robot.json") && e.contains("links[2].limits"),
        "{e}"
    );
}

#[test]
fn help_names_every_flag_with_its_unit() {
    let o = run(&["--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    for flag in [
        "--robot",
        "--candidates",
        "--count",
        "--output",
        "--objective",
        "--free",
        "--fix",
        "--bound",
        "--sigma-m",
        "--seed",
    ] {
        assert!(h.contains(flag), "--help lacks {flag}");
    }
    assert!(h.contains("(m)"), "{h}");
    let o = run(&["candidates", "--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    assert!(
        h.contains("--count") && h.contains("--seed") && h.contains("rad"),
        "{h}"
    );
}
