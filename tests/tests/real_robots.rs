//! End-to-end on real robots: the example sessions of `pipelines/examples/` (TALOS, TIAGo: a
//! URDF and a table of poses measured by motion capture in the tracker's own frame) run through
//! `make calibrate`, and what they claim is checked against references written here:
//! - the cross-validated held-out RMS of dhcal's default fit is better than registration alone
//!   (TIAGo: in mean and median; see its test) and at least as good (within 5 %) as an independent least-squares calibration, written
//!   below (Levenberg–Marquardt on numeric derivatives, every DH parameter, base and tool,
//!   unbounded, minimum-norm steps), on the same folds;
//! - TIAGo's known bad row is named as an outlier;
//! - a rotated and translated copy of a data set gives the same calibrated chain;
//! - the calibrated URDF, imported again, has the calibrated model's forward kinematics.
//!
//! The data are in the repository (Apache-2.0, with their SOURCE.md), so nothing here skips.

use std::path::{Path, PathBuf};
use std::process::Command;

use dhcal_core::registration::{register_chain, rigid_fit};
use dhcal_core::{Kinematics, Observations, Robot};
use dhcal_e2e::*;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
use serde_json::Value;

/// `make calibrate` on an example session into a scratch folder; its artefact folder.
fn calibrate(name: &str) -> PathBuf {
    let dir = scratch(&format!("real-{name}"));
    let out = dir.join("out");
    let session = repo_root().join("pipelines/examples").join(name);
    let o = make("calibrate", &session.display().to_string(), &out);
    assert!(
        o.status.success(),
        "make calibrate SESSION={name} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    out.join(name)
}

fn json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .expect("JSON")
}

fn robot(p: &Path) -> Robot {
    dhcal_core::artefact::read_robot(p).expect("a model")
}

fn observations(p: &Path) -> Observations {
    dhcal_core::artefact::read_observations(p, None).expect("observations")
}

/// A pooled held-out figure (mm) of `model` in crossval.json.
fn pooled(cv: &Value, model: &str, figure: &str) -> f64 {
    cv["models"]
        .as_array()
        .expect("models")
        .iter()
        .find(|m| m["name"] == model)
        .unwrap_or_else(|| panic!("no model {model}"))["pooled"][figure]
        .as_f64()
        .expect("figure")
}

/// The pooled held-out RMS (mm) of `model` in crossval.json.
fn pooled_rms(cv: &Value, model: &str) -> f64 {
    cv["models"]
        .as_array()
        .expect("models")
        .iter()
        .find(|m| m["name"] == model)
        .unwrap_or_else(|| panic!("no model {model}"))["pooled"]["rms_mm"]
        .as_f64()
        .expect("rms")
}

/// The parameters of the reference: every link's d, theta, a, alpha, the base pose and the tool.
fn get(r: &Robot) -> Vec<f64> {
    let mut p = Vec::new();
    for l in &r.links {
        p.extend([l.d, l.theta, l.a, l.alpha]);
    }
    p.extend(r.base_xyz.iter());
    p.extend(r.base_rpy.iter());
    p.extend(r.tool.iter());
    p
}

fn set(r: &Robot, p: &[f64]) -> Robot {
    let mut r = r.clone();
    for (l, v) in r.links.iter_mut().zip(p.chunks(4)) {
        (l.d, l.theta, l.a, l.alpha) = (v[0], v[1], v[2], v[3]);
    }
    let n = 4 * r.links.len();
    r.base_xyz = Vector3::new(p[n], p[n + 1], p[n + 2]);
    r.base_rpy = Vector3::new(p[n + 3], p[n + 4], p[n + 5]);
    r.tool = Vector3::new(p[n + 6], p[n + 7], p[n + 8]);
    r
}

fn residuals(r: &Robot, pts: &[(Vec<f64>, Vector3<f64>)]) -> DVector<f64> {
    let k = Kinematics::new(r);
    let mut out = DVector::zeros(3 * pts.len());
    for (i, (q, x)) in pts.iter().enumerate() {
        let e = k.position(q) - x;
        out.fixed_rows_mut::<3>(3 * i).copy_from(&e);
    }
    out
}

/// An independent least-squares calibration: the nominal chain placed by a closed-form
/// registration, then Levenberg–Marquardt over every parameter (central differences, steps of
/// least norm through the SVD so that the invisible directions stay where they are).
fn reference_fit(nominal: &Robot, pts: &[(Vec<f64>, Vector3<f64>)]) -> Robot {
    let mut bare = nominal.clone();
    bare.tool = Vector3::zeros();
    let kin = Kinematics::new(&bare);
    let frames: Vec<(Matrix3<f64>, Vector3<f64>)> = pts
        .iter()
        .map(|(q, _)| {
            let m = kin.transform(q);
            (
                m.fixed_view::<3, 3>(0, 0).into_owned(),
                m.fixed_view::<3, 1>(0, 3).into_owned(),
            )
        })
        .collect();
    let measured: Vec<Vector3<f64>> = pts.iter().map(|p| p.1).collect();
    let reg = register_chain(&frames, &measured, nominal.tool).expect("registration");
    let rot = reg.rotation * dhcal_core::robot::rpy_matrix(nominal.base_rpy);
    let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(rot).euler_angles();
    let mut start = nominal.clone();
    start.base_xyz = reg.rotation * nominal.base_xyz + reg.translation;
    start.base_rpy = Vector3::new(roll, pitch, yaw);
    start.tool = reg.tool;
    let mut p = get(&start);
    let mut lambda = 1e-3;
    let mut r = residuals(&set(&start, &p), pts);
    for _ in 0..200 {
        let mut j = DMatrix::zeros(r.len(), p.len());
        for c in 0..p.len() {
            let h = 1e-7;
            let (mut a, mut b) = (p.clone(), p.clone());
            a[c] += h;
            b[c] -= h;
            let col = (residuals(&set(&start, &a), pts) - residuals(&set(&start, &b), pts)) / (2.0 * h);
            j.set_column(c, &col);
        }
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut improved = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for d in 0..a.nrows() {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let svd = a.svd(true, true);
            let tol = 1e-10 * svd.singular_values.max();
            let step = svd.solve(&(-&g), tol).expect("solve");
            let trial: Vec<f64> = p.iter().zip(step.iter()).map(|(x, s)| x + s).collect();
            let rt = residuals(&set(&start, &trial), pts);
            if rt.norm_squared() < r.norm_squared() {
                let done = (r.norm_squared() - rt.norm_squared()) < 1e-14 * r.norm_squared();
                p = trial;
                r = rt;
                lambda = (lambda / 3.0).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    set(&start, &p)
}

/// The pooled held-out RMS (mm) of the reference on the session's folds.
fn reference_rms(art: &Path, nominal: &Robot) -> f64 {
    let folds = json(&art.join("folds/folds.json"));
    let mut sq = Vec::new();
    for f in folds["files"].as_array().expect("files") {
        let pts = |key: &str| -> Vec<(Vec<f64>, Vector3<f64>)> {
            observations(&art.join("folds").join(f[key].as_str().expect("name")))
                .points
                .into_iter()
                .map(|p| (p.joints_rad, Vector3::from(p.position_m)))
                .collect()
        };
        let model = reference_fit(nominal, &pts("train"));
        let k = Kinematics::new(&model);
        for (q, x) in pts("test") {
            sq.push((k.position(&q) - x).norm_squared());
        }
    }
    (sq.iter().sum::<f64>() / sq.len() as f64).sqrt() * 1e3
}

#[test]
fn talos_beats_registration_and_matches_a_least_squares_reference() {
    let art = calibrate("talos");
    let kinds = validate_artefacts(&art);
    for k in ["robot", "observations", "fit", "folds", "crossval"] {
        assert!(kinds.contains(&k.to_string()), "no {k} artefact among {kinds:?}");
    }
    let cv = json(&art.join("crossval.json"));
    let (reg, fit) = (pooled_rms(&cv, "registration"), pooled_rms(&cv, "default"));
    let reference = reference_rms(&art, &robot(&art.join("robot.json")));
    eprintln!("TALOS held-out RMS: registration {reg:.3} mm, dhcal {fit:.3} mm, reference {reference:.3} mm");
    assert!(
        fit < 0.5 * reg,
        "the fit ({fit:.3} mm) is not clearly better than registration ({reg:.3} mm)"
    );
    assert!(
        fit <= 1.05 * reference,
        "dhcal {fit:.3} mm vs the least-squares reference {reference:.3} mm"
    );
    assert_fits_converged(&art);
    let f = json(&art.join("fit-default/fit.json"));
    assert_eq!(f["frame"], "measurement");
    let report = std::fs::read_to_string(art.join("report.md")).expect("report");
    assert!(
        report.contains("## Held-out error (cross-validation)"),
        "{report}"
    );
    calibrated_urdf_has_the_fitted_kinematics(&art, "base_link", "gripper_left_base_link");
    // A second run does nothing; a deleted fold model is remade, and then nothing again.
    let session = repo_root().join("pipelines/examples/talos").display().to_string();
    let out = art.parent().expect("out").to_path_buf();
    let again = make("calibrate", &session, &out);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("Nothing to be done"),
        "{}",
        String::from_utf8_lossy(&again.stdout)
    );
    std::fs::remove_file(art.join("folds/fold-2/default/calibrated.robot.json")).expect("rm");
    let remade = make("calibrate", &session, &out);
    assert!(remade.status.success() && art.join("folds/fold-2/default/calibrated.robot.json").exists());
    let third = make("calibrate", &session, &out);
    assert!(
        String::from_utf8_lossy(&third.stdout).contains("Nothing to be done"),
        "{}",
        String::from_utf8_lossy(&third.stdout)
    );
}

#[test]
fn tiago_names_its_bad_row_and_without_it_beats_registration() {
    let art = calibrate("tiago");
    assert_fits_converged(&art);
    let f = json(&art.join("fit-default/fit.json"));
    let outliers: Vec<&str> = f["outliers"]
        .as_array()
        .expect("outliers")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        outliers.contains(&"row10"),
        "row 10 (66 mm off) not named: {outliers:?}"
    );
    let rejecting = json(&art.join("fit-rejecting/fit.json"));
    assert!(rejecting["rejected"]
        .as_array()
        .expect("rejected")
        .iter()
        .any(|v| v == "row10"));
    let clean = calibrate("tiago-clean");
    assert_fits_converged(&clean);
    let cv = json(&clean.join("crossval.json"));
    let (reg, fit) = (pooled_rms(&cv, "registration"), pooled_rms(&cv, "default"));
    let reference = reference_rms(&clean, &robot(&clean.join("robot.json")));
    eprintln!("TIAGo without row 10, held-out RMS: registration {reg:.3} mm, dhcal {fit:.3} mm, reference {reference:.3} mm");
    // TIAGo's rows were paired with joints without correcting a clock offset of a few seconds
    // (SOURCE.md): a few rows sampled while the arm moved dominate the RMS of every model, so
    // the calibration shows in the mean and the median, and the RMS only holds its own.
    let (reg_mean, fit_mean) = (
        pooled(&cv, "registration", "mean_mm"),
        pooled(&cv, "default", "mean_mm"),
    );
    let (reg_median, fit_median) = (
        pooled(&cv, "registration", "median_mm"),
        pooled(&cv, "default", "median_mm"),
    );
    assert!(
        fit_mean < 0.9 * reg_mean,
        "mean: the fit {fit_mean:.3} mm, registration {reg_mean:.3} mm"
    );
    assert!(
        fit_median < 0.75 * reg_median,
        "median: the fit {fit_median:.3} mm, registration {reg_median:.3} mm"
    );
    assert!(
        fit < 1.05 * reg,
        "RMS: the fit {fit:.3} mm, registration {reg:.3} mm"
    );
    assert!(
        fit <= 1.05 * reference,
        "dhcal {fit:.3} mm vs the least-squares reference {reference:.3} mm"
    );
    calibrated_urdf_has_the_fitted_kinematics(&art, "base_footprint", "wrist_ft_tool_link");
}

/// Import the calibrated URDF again (base link to the measured-point frame): its points are the
/// calibrated model's, up to the pose of the base link in the tracker's frame.
fn calibrated_urdf_has_the_fitted_kinematics(art: &Path, base: &str, tip: &str) {
    let reimported = art.join("reimported.robot.json");
    let o = Command::new(bin_dir().join("dhcal-model"))
        .args(["import-urdf", "--urdf"])
        .arg(art.join("calibrated.urdf"))
        .args([
            "--base",
            base,
            "--tip",
            &format!("{tip}_measured_point"),
            "--output",
        ])
        .arg(&reimported)
        .output()
        .expect("dhcal-model");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (
        robot(&art.join("fit-default/calibrated.robot.json")),
        robot(&reimported),
    );
    let obs = observations(&art.join("observations.json"));
    let (ka, kb) = (Kinematics::new(&a), Kinematics::new(&b));
    let pa: Vec<Vector3<f64>> = obs.points.iter().map(|p| ka.position(&p.joints_rad)).collect();
    let pb: Vec<Vector3<f64>> = obs.points.iter().map(|p| kb.position(&p.joints_rad)).collect();
    let (r, t) = rigid_fit(&pb, &pa).expect("a rigid fit");
    let worst = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (r * y + t - x).norm())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-9,
        "the calibrated URDF's FK is {worst:e} m off the calibrated model's"
    );
}

#[test]
fn a_turned_and_moved_data_set_gives_the_same_chain() {
    let dir = scratch("real-turned");
    let root = repo_root().join("pipelines/examples/talos");
    let robot_json = dir.join("robot.json");
    let obs_json = dir.join("observations.json");
    let run = |bin: &str, args: &[&str]| {
        let o = Command::new(bin_dir().join(bin)).args(args).output().expect(bin);
        assert!(
            o.status.success(),
            "{bin}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let s = |p: &Path| p.display().to_string();
    run(
        "dhcal-model",
        &[
            "import-urdf",
            "--urdf",
            &s(&root.join("talos_full_v2.urdf")),
            "--base",
            "base_link",
            "--tip",
            "gripper_left_base_link",
            "--output",
            &s(&robot_json),
        ],
    );
    run(
        "dhcal-ingest-poses",
        &[
            "--input",
            &s(&root.join("talos_left_arm_02_10_contact.csv")),
            "--robot",
            &s(&robot_json),
            "--position",
            "x1,y1,z1",
            "--output",
            &s(&obs_json),
        ],
    );
    let mut doc = json(&obs_json);
    let rot = *Rotation3::from_euler_angles(2.1, -0.7, 3.05).matrix();
    let t = Vector3::new(-3.2, 1.7, 0.9);
    for p in doc["points"].as_array_mut().expect("points") {
        let x: Vec<f64> = p["position_m"]
            .as_array()
            .expect("xyz")
            .iter()
            .map(|v| v.as_f64().expect("number"))
            .collect();
        let y = rot * Vector3::new(x[0], x[1], x[2]) + t;
        p["position_m"] = serde_json::json!([y[0], y[1], y[2]]);
    }
    let turned = dir.join("turned.observations.json");
    std::fs::write(&turned, serde_json::to_vec(&doc).expect("json")).expect("write");
    for (obs, out) in [(&obs_json, "a.robot.json"), (&turned, "b.robot.json")] {
        run(
            "dhcal-fit",
            &[
                "--robot",
                &s(&robot_json),
                "--observations",
                &s(obs),
                "--output",
                &s(&dir.join(out)),
                "--quiet",
            ],
        );
    }
    let (a, b) = (robot(&dir.join("a.robot.json")), robot(&dir.join("b.robot.json")));
    let (ka, kb) = (Kinematics::new(&a), Kinematics::new(&b));
    let obs = observations(&obs_json);
    let worst = obs
        .points
        .iter()
        .map(|p| (rot * ka.position(&p.joints_rad) + t - kb.position(&p.joints_rad)).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "the turned data set's chain differs by {worst:e} m");
    // The chain itself (not only its points): every link the same.
    for (la, lb) in a.links.iter().zip(&b.links) {
        for (x, y) in [
            (la.d, lb.d),
            (la.theta, lb.theta),
            (la.a, lb.a),
            (la.alpha, lb.alpha),
        ] {
            assert!((x - y).abs() < 1e-6, "link {}: {x} vs {y}", la.name);
        }
    }
}

#[test]
fn the_positioner_from_its_yaml_beats_registration() {
    let art = calibrate("positioner");
    let obs = observations(&art.join("observations.json"));
    assert_eq!(obs.points.len(), 205);
    assert_eq!(obs.frame, "measurement");
    let cv = json(&art.join("crossval.json"));
    let (reg, fit) = (pooled_rms(&cv, "registration"), pooled_rms(&cv, "default"));
    eprintln!("positioner held-out RMS: registration {reg:.3} mm, dhcal {fit:.3} mm");
    assert!(
        fit < 0.95 * reg,
        "the fit ({fit:.3} mm) is not better than registration ({reg:.3} mm)"
    );
    // A real sensor at a few tenths of a millimetre: the held-out error is at that floor.
    assert!(fit < 1.0, "held-out RMS {fit:.3} mm");
    assert_fits_converged(&art);
    calibrated_urdf_has_the_fitted_kinematics(&art, "positioner_mount", "link_2");
}
