//! dhcal-fit on data that is not what the model expects, as a user would hand it over: positions
//! in a tracker's frame (registered, fitted, placed back), positions in millimetres (refused with
//! the unit named), a base pose beyond its bounds in the base frame (exit 1, not `converged`), a
//! gross outlier (named by id), and `--fix '*'` alone (nothing to fit: refused).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dhcal_core::Kinematics;
use dhcal_testkit::{assert_exit, paper_arm, paper_arm_path, Arm, Scratch};
use nalgebra::{Rotation3, Vector3};

/// 120 poses of the paper's arm, measured on the demo's truth model, with a little deterministic
/// noise, each position put through `place` (m), in `frame`.
fn points(
    dir: &Path,
    frame: &str,
    place: impl Fn(Vector3<f64>) -> Vector3<f64>,
    odd: Option<usize>,
) -> PathBuf {
    let truth = Kinematics::new(&paper_arm(Arm::Truth));
    let pts: Vec<String> = (0..120)
        .map(|i| {
            let f = i as f64;
            let q = [
                0.9 * (0.37 * f).sin(),
                -0.6 + 0.5 * (0.23 * f).cos(),
                0.8 * (0.51 * f + 1.0).sin(),
            ];
            let noise = Vector3::new((1.7 * f).sin(), (2.3 * f).cos(), (3.1 * f).sin()) * 2e-4;
            let mut x = place(truth.position(&q) + noise);
            if odd == Some(i) {
                x += Vector3::new(0.05, 0.0, 0.0);
            }
            format!(
                r#"{{"id": "p{i:03}", "joints_rad": [{}, {}, {}], "position_m": [{}, {}, {}]}}"#,
                q[0], q[1], q[2], x[0], x[1], x[2]
            )
        })
        .collect();
    let p = dir.join(format!("{frame}.observations.json"));
    std::fs::write(
        &p,
        format!(
            r#"{{"schema": "dhcal.observations/1", "frame": "{frame}", "points": [{}]}}"#,
            pts.join(",\n")
        ),
    )
    .expect("write");
    p
}

fn fit(dir: &Path, obs: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dhcal-fit"))
        .arg("--robot")
        .arg(paper_arm_path(Arm::Nominal))
        .arg("--observations")
        .arg(obs)
        .arg("--output")
        .arg(dir.join("cal.json"))
        .arg("--report")
        .arg(dir.join("fit.json"))
        .args(extra)
        .output()
        .expect("dhcal-fit")
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("fit.json")).expect("fit.json")).expect("json")
}

#[test]
fn a_tracker_frame_is_found_and_the_model_placed_in_it() {
    let d = Scratch::new("fit-frame-tracker");
    let rot = *Rotation3::from_euler_angles(0.4, -2.9, 1.3).matrix();
    let t = Vector3::new(1.5, -2.0, 0.7);
    let obs = points(&d, "measurement", |x| rot * x + t, None);
    let o = fit(&d, &obs, &[]);
    assert_exit(&o, 0);
    let r = report(&d);
    assert_eq!(r["status"], "converged");
    assert_eq!(r["frame"], "measurement");
    let reg = r["registration"]["error"]["mean_mm"]
        .as_f64()
        .expect("registration");
    let after = r["error_after"]["mean_mm"].as_f64().expect("after");
    assert!(
        after < 0.5 && after < reg,
        "registration {reg} mm, fit {after} mm"
    );
    // The calibrated model predicts the tracker-frame positions directly.
    let cal = Kinematics::new(&dhcal_core::artefact::read_robot(&d.join("cal.json")).expect("model"));
    let doc = dhcal_core::artefact::read_observations(&obs, Some(3)).expect("obs");
    let worst = doc
        .points
        .iter()
        .map(|p| (cal.position(&p.joints_rad) - Vector3::from(p.position_m)).norm())
        .fold(0.0, f64::max);
    assert!(worst < 2e-3, "worst residual in the tracker frame {worst} m");
}

#[test]
fn millimetres_are_refused_naming_the_unit() {
    let d = Scratch::new("fit-frame-mm");
    let obs = points(&d, "measurement", |x| x * 1000.0, None);
    let o = fit(&d, &obs, &[]);
    assert_exit(&o, 2);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("millimetres") && err.contains("obs"), "{err}");
    assert!(!d.join("cal.json").exists() && !d.join("fit.json").exists());
    let base = points(&d, "base", |x| x * 1000.0, None);
    let o = fit(&d, &base, &[]);
    assert_exit(&o, 2);
}

#[test]
fn a_base_beyond_its_bounds_fails_instead_of_converging() {
    let d = Scratch::new("fit-frame-bounds");
    let obs = points(&d, "base", |x| x + Vector3::new(0.2, 0.0, 0.0), None);
    let o = fit(&d, &obs, &["--free", "base.*"]);
    assert_exit(&o, 1);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("base.x_m") && err.contains("measurement"), "{err}");
    // The outputs are there for inspection.
    assert!(d.join("fit.json").exists());
    // The solver itself converged: what fails is the result (the base piled on its bounds).
    assert_eq!(report(&d)["status"], "converged");
}

#[test]
fn a_gross_outlier_is_named_and_can_be_rejected() {
    let d = Scratch::new("fit-frame-outlier");
    let obs = points(&d, "measurement", |x| x, Some(17));
    let o = fit(&d, &obs, &[]);
    assert_exit(&o, 0);
    assert_eq!(report(&d)["status"], "converged");
    assert_eq!(report(&d)["outliers"], serde_json::json!(["p017"]));
    assert!(String::from_utf8_lossy(&o.stderr).contains("p017"));
    let o = fit(&d, &obs, &["--reject-outliers"]);
    assert_exit(&o, 0);
    let r = report(&d);
    assert_eq!(r["status"], "converged");
    assert_eq!(r["rejected"], serde_json::json!(["p017"]));
    assert_eq!(r["points"], 119);
}

#[test]
fn fixing_everything_leaves_nothing_to_fit() {
    let d = Scratch::new("fit-frame-nothing");
    let obs = points(&d, "base", |x| x, None);
    let o = fit(&d, &obs, &["--fix", "*"]);
    assert_exit(&o, 2);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no parameter to fit"));
    // --free beats the glob: the base alone.
    let o = fit(&d, &obs, &["--fix", "*", "--free", "base.*"]);
    assert_exit(&o, 0);
    assert_eq!(report(&d)["status"], "converged");
    let fitted: Vec<String> = report(&d)["parameters"]
        .as_array()
        .expect("parameters")
        .iter()
        .map(|p| p["name"].as_str().expect("name").to_string())
        .collect();
    assert!(fitted.iter().all(|n| n.starts_with("base.")), "{fitted:?}");
}

#[test]
fn joints_beyond_the_limits_are_named_in_a_warning() {
    let d = Scratch::new("fit-frame-limits");
    let obs = points(&d, "base", |x| x, None);
    // The nominal model with a tight limit on j1: the points' j1 swings +-0.9 rad.
    let mut doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(paper_arm_path(Arm::Nominal)).expect("model")).expect("json");
    doc["links"][0]["limits_deg"] = serde_json::json!([-30, 30]);
    let robot = d.join("limited.robot.json");
    std::fs::write(&robot, serde_json::to_vec(&doc).expect("json")).expect("write");
    let o = Command::new(env!("CARGO_BIN_EXE_dhcal-fit"))
        .arg("--robot")
        .arg(&robot)
        .arg("--observations")
        .arg(&obs)
        .arg("--output")
        .arg(d.join("cal.json"))
        .arg("--report")
        .arg(d.join("fit.json"))
        .output()
        .expect("dhcal-fit");
    assert_exit(&o, 0);
    assert_eq!(report(&d)["status"], "converged");
    let w = report(&d)["warnings"].to_string();
    assert!(
        w.contains("outside the model's limits") && w.contains("j1 = "),
        "{w}"
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("outside the model's limits"));
}
