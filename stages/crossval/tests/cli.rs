//! dhcal-crossval as a user runs it: `split` deals a file into balanced, seeded folds whose test
//! parts are disjoint and cover every point, writes nothing on bad input, and `pool` judges each
//! fold's model on its own held-out points (a model that is exactly the truth scores zero).

use std::path::{Path, PathBuf};
use std::process::Output;

use dhcal_testkit::{assert_exit, run_stage, Scratch};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_dhcal-crossval")
}

fn run(args: &[&str]) -> Output {
    run_stage(bin(), args)
}

const ROBOT: &str = r#"{"schema": "dhcal.robot/1", "name": "two", "convention": "dh", "links": [
  {"name": "j1", "joint": "revolute", "d_m": 0.1, "theta_deg": 0, "a_m": 0.3, "alpha_deg": 0},
  {"name": "j2", "joint": "revolute", "d_m": 0, "theta_deg": 0, "a_m": 0.2, "alpha_deg": 0}]}"#;

/// Points of the two-link arm above, exact (no noise).
fn observations(dir: &Path, n: usize) -> PathBuf {
    let pts: Vec<String> = (0..n)
        .map(|i| {
            let (q1, q2) = (0.1 * i as f64, 0.5 - 0.07 * i as f64);
            let x = 0.3 * q1.cos() + 0.2 * (q1 + q2).cos();
            let y = 0.3 * q1.sin() + 0.2 * (q1 + q2).sin();
            format!(r#"{{"id": "p{i:02}", "joints_rad": [{q1}, {q2}], "position_m": [{x}, {y}, 0.1]}}"#)
        })
        .collect();
    let p = dir.join("obs.json");
    std::fs::write(
        &p,
        format!(
            r#"{{"schema": "dhcal.observations/1", "frame": "base", "points": [{}]}}"#,
            pts.join(",")
        ),
    )
    .expect("write");
    p
}

#[test]
fn folds_cover_every_point_once_and_pool_scores_the_truth_zero() {
    let d = Scratch::new("crossval-folds");
    let obs = observations(&d, 23);
    let folds = d.join("folds");
    std::fs::create_dir_all(&folds).expect("dir");
    let s = |p: &Path| p.display().to_string();
    let o = run(&[
        "split",
        "--observations",
        &s(&obs),
        "--folds",
        "4",
        "--seed",
        "7",
        "--output-dir",
        &s(&folds),
    ]);
    assert_exit(&o, 0);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(folds.join("folds.json")).expect("manifest")).expect("json");
    let mut seen = Vec::new();
    for f in manifest["files"].as_array().expect("files") {
        let test: serde_json::Value = serde_json::from_slice(
            &std::fs::read(folds.join(f["test"].as_str().expect("name"))).expect("test"),
        )
        .expect("json");
        let train: serde_json::Value = serde_json::from_slice(
            &std::fs::read(folds.join(f["train"].as_str().expect("name"))).expect("train"),
        )
        .expect("json");
        let ids = |v: &serde_json::Value| -> Vec<String> {
            v["points"]
                .as_array()
                .expect("points")
                .iter()
                .map(|p| p["id"].as_str().expect("id").to_string())
                .collect()
        };
        let (te, tr) = (ids(&test), ids(&train));
        assert!(te.len() == 5 || te.len() == 6, "fold size {}", te.len());
        assert_eq!(te.len() + tr.len(), 23);
        assert!(
            te.iter().all(|i| !tr.contains(i)),
            "a test point is also trained on"
        );
        seen.extend(te);
        // The truth model predicts every held-out point exactly.
        std::fs::create_dir_all(folds.join(format!("m{}", f["fold"]))).expect("dir");
        std::fs::write(folds.join(format!("m{}/robot.json", f["fold"])), ROBOT).expect("robot");
    }
    seen.sort();
    seen.dedup();
    assert_eq!(seen.len(), 23, "every point is held out exactly once");
    let again = d.join("again");
    std::fs::create_dir_all(&again).expect("dir");
    run(&[
        "split",
        "--observations",
        &s(&obs),
        "--folds",
        "4",
        "--seed",
        "7",
        "--output-dir",
        &s(&again),
    ]);
    assert_eq!(
        std::fs::read(folds.join("folds.json")).expect("a"),
        std::fs::read(again.join("folds.json")).expect("b"),
        "the same seed gives the same bytes"
    );
    let cv = d.join("cv.json");
    let template = format!("truth={}/m{{k}}/robot.json", folds.display());
    let o = run(&[
        "pool",
        "--folds",
        &s(&folds.join("folds.json")),
        "--model",
        &template,
        "--output",
        &s(&cv),
    ]);
    assert_exit(&o, 0);
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&cv).expect("cv")).expect("json");
    assert_eq!(v["schema"], "dhcal.crossval/1");
    let pooled = &v["models"][0]["pooled"];
    assert_eq!(pooled["n"], 23);
    assert!(pooled["max_mm"].as_f64().expect("max") < 1e-9, "{pooled}");
}

#[test]
fn bad_input_is_refused_and_nothing_is_written() {
    let d = Scratch::new("crossval-bad");
    let obs = observations(&d, 3);
    let out = d.join("out");
    std::fs::create_dir_all(&out).expect("dir");
    let s = |p: &Path| p.display().to_string();
    let (obs_s, out_s) = (s(&obs), s(&out));
    for (args, says) in [
        (vec!["--folds", "4"], "3 points cannot make 4 folds"),
        (vec!["--folds", "1"], "at least 2 folds"),
    ] {
        let mut a = vec!["split", "--observations", obs_s.as_str()];
        a.extend(args);
        a.extend(["--output-dir", out_s.as_str()]);
        let o = run(&a);
        assert_exit(&o, 2);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{err}");
        assert_eq!(
            std::fs::read_dir(&out).expect("dir").count(),
            0,
            "something was written"
        );
    }
    let o = run(&[
        "pool",
        "--folds",
        &s(&obs),
        "--model",
        "m=x",
        "--output",
        &s(&d.join("cv.json")),
    ]);
    assert_exit(&o, 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("{k}"));
}
